"""A result solves its case's own problem: the held base actuators keep their length and a given start is pose
0, checked when the result is built and again when ``--resume`` keeps it (a wrong library in the compiled cache
once moved a held actuator, and the case said ``ok``: the hostile review of 2026-12-22)."""

import json

import numpy as np
import pytest

from conftest import run_cli, spiral_dict, write_yaml
from prpr_nlp.evaluation.case_result import Solution, build_case_result, case_constraints
from prpr_nlp.evaluation.feasibility import feasibility_violation
from prpr_nlp.evaluation.metrics import energy, max_force, max_force_between_steps, pose_table
from prpr_nlp.io import scenario as S
from prpr_nlp.io.files import read_steps_csv, steps_csv_text
from prpr_nlp.methods import ppmp
from prpr_nlp.methods.ppmp_step import Step2
from prpr_nlp.model import Model

GIVEN_21 = {"method": "ppmp", "fixed": ["21"], "initial": "given", "initial_rho1_m": [0.259, 0.29, 0.017]}


def _setup(case=GIVEN_21, poses=41):
    sc = S.from_dict(spiral_dict(poses, cases=[case]))
    tr = sc.build_trajectory()
    return sc, tr, sc.build_wrench(tr), Model(sc.manipulator.geometry)


def _pass(sc, tr, F, model):
    """The PPMP's pass from the given start, 21 held: within every limit."""
    return Step2(model, ("21",), ppmp.step_settings(sc)).run(tr, F, GIVEN_21["initial_rho1_m"])[0]


def _held_21_moving(sc, tr, F, model, k=7, by=1e-4):
    rho1 = _pass(sc, tr, F, model)
    rho1[k:, 1] += by
    return rho1


@pytest.mark.parametrize("held,start,rho_edit,expected", [
    ([1], None, (7, 1, 1e-4), (7, "rho21 is held, but 0.290100 m at pose 7 against 0.290000 m at pose 0")),
    ([1], None, (7, 1, 1e-7), None),  # within FEASIBILITY_TOL
    ([1], None, (7, 2, None), None),  # a free one moves
    ([], [0.259, 0.29, 0.0171], None, (0, "rho31 = 0.017000 m at pose 0, not the given initial 0.0171 m")),
    ([0, 1, 2], [0.259, 0.29, 0.017], None, (1, "rho11 is held, but")),  # 11 and 31 move in the pass
])
def test_feasibility_checks_held_lengths_and_the_given_start(held, start, rho_edit, expected):
    sc, tr, F, model = _setup()
    rho1 = _pass(sc, tr, F, model)
    if rho_edit:
        k, j, by = rho_edit
        rho1[k:, j] += by if by is not None else 1e-3 * (0.15 - rho1[k:, j])  # toward the middle: within the stroke
    got = feasibility_violation(pose_table(model, tr, F, rho1), tr, (0.01, 0.29), 0.15, "3-PRPR", held, start)
    if expected is None:
        assert got is None
    else:
        assert got[0] == expected[0] and got[1].startswith(expected[1]), got


def test_a_result_that_moves_a_held_actuator_is_not_ok():
    sc, tr, F, model = _setup()
    (case,) = sc.cases
    assert case_constraints(case) == {"held": [1], "start": [0.259, 0.29, 0.017]}
    res = build_case_result(case, model, tr, F, Solution(rho1=_held_21_moving(sc, tr, F, model)), sc, 0.0)
    assert res.status == "infeasible at pose 7" and "rho21 is held" in res.message, (res.status, res.message)
    assert not res.success


def test_resume_reruns_an_ok_case_whose_held_actuator_moves(tmp_path):
    """Every figure of the edited case recomputed, so only the held length tells it: the case runs again."""
    scenario = write_yaml(tmp_path / "s.yaml", spiral_dict(41, cases=[GIVEN_21]))
    out = tmp_path / "out"
    assert run_cli("run", scenario, "--out", out, "--quiet").returncode == 0
    doc = json.loads((out / "summary.json").read_text())
    (entry,) = doc["cases"]
    sc, tr, F, model = _setup()
    steps = read_steps_csv(out / entry["steps_csv"])
    rho1 = np.column_stack([steps["rho11_m"], steps["rho21_m"], steps["rho31_m"]])
    rho1[20:, 1] += 2e-4
    table = pose_table(model, tr, F, rho1)
    for c in ("solver_converged", "solver_iterations"):
        table[c] = steps[c]
    (out / entry["steps_csv"]).write_text(steps_csv_text(table))
    entry.update(max_force_N=max_force(table), energy_J=energy(table),
                 max_force_between_steps_N=max_force_between_steps(model, tr, F, rho1, 16))
    (out / "summary.json").write_text(json.dumps(doc, indent=2))
    p = run_cli("run", scenario, "--resume", out)
    assert p.returncode == 0 and "already done" not in p.stderr, p.stderr
    again = read_steps_csv(out / entry["steps_csv"])
    assert np.ptp(again["rho21_m"]) == 0.0
