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
