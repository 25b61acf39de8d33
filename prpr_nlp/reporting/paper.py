"""The paper's printed Table 1, as printed (reference values, not results).

``fixed`` is the combination of held base actuators; ``start`` the printed
initial configuration ``rho_11, rho_21, rho_31`` (m). The "Original result [16]"
row has nothing held; the 3-RPR row has no start.
"""

TABLE1 = (
    # label, fixed, start, max force N, reduction %, energy J
    ("Original result [16]", (), (0.288, 0.288, 0.283), 387, 0.0, 572),
    ("None", (), (0.054, 0.202, 0.290), 315, 18.6, 583),
    ("11", ("11",), (0.010, 0.239, 0.280), 378, 2.3, 589),
    ("21", ("21",), (0.259, 0.290, 0.017), 360, 7.0, 311),
    ("31", ("31",), (0.019, 0.182, 0.290), 315, 18.6, 398),
    ("11 and 21", ("11", "21"), (0.290, 0.290, 0.290), 387, 0.0, 324),
    ("11 and 31", ("11", "31"), (0.290, 0.290, 0.290), 387, 0.0, 326),
    ("21 and 31", ("21", "31"), (0.074, 0.118, 0.255), 298, 23.0, 345),
    ("11, 21 and 31", ("11", "21", "31"), (0.290, 0.290, 0.290), 387, 0.0, 198),
    ("Non-redundant 3-RPR", None, None, 666, -72.1, 666),
)

#: The seed case study (Section 5.1) that Table 1 belongs to, as resolved scenario sections.
SEED_CASE_STUDY = {
    "manipulator": {"base_side_m": 0.3, "platform_side_m": 0.05, "leg_angles_deg": [90.0, 210.0, 330.0],
                    "stroke_m": [0.01, 0.29], "max_speed_m_s": 0.15},
    "trajectory": {"kind": "spiral", "center_m": [-0.05, 0.0], "a_m": 0.03, "psi_deg": 75.0, "beta_start_deg": 0.0,
                   "beta_end_deg": 360.0, "poses": 801, "speed_m_s": 0.005, "phi_deg": 30.0},
    "wrench": {"kind": "tangential", "force_N": 100.0, "force_sign": 1, "moment_Nm": 10.0},
}


def differences_from_seed(scenario: dict) -> list[str]:
    """Dotted keys of a resolved scenario whose values differ from the paper's seed case
    study: where there are any, Table 1's printed values are not comparable."""
    out = []
    for section, values in SEED_CASE_STUDY.items():
        mine = scenario.get(section, {})
        for key, ref in values.items():
            got = mine.get(key)
            same = (got is not None and len(_flat(got)) == len(_flat(ref))
                    and all(isinstance(a, (int, float)) and abs(a - b) <= 1e-12 if isinstance(b, float) else a == b
                            for a, b in zip(_flat(got), _flat(ref))))
            if not same:
                out.append(f"{section}.{key}")
        out += [f"{section}.{k}" for k in mine if k not in values]
    return out


def _flat(v):
    return list(v) if isinstance(v, (list, tuple)) else [v]
