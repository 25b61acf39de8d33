"""Shared helpers: short scenarios (41 to 101 poses) and the command line in a subprocess."""

import copy
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SPIRAL = ROOT / "configs" / "spiral.yaml"


@pytest.fixture(autouse=True)
def _bound_in_the_case(monkeypatch):
    """In this test process, method global's lower bound runs in the case, at its end, not in a child
    process beside it (prpr_nlp.methods.bound_process): the tests that patch the bound's code patch this
    process's, and a child would add its start to every short case. tests/test_bound_process.py runs the
    child; the command line's tests run it as a user does."""
    from prpr_nlp.methods import bound_process
    monkeypatch.setattr(bound_process, "ENABLED", False)


def spiral_dict(poses=None, certify=False, refine=False, **sections):
    """configs/spiral.yaml as a dict, with optional section overrides; without the certified bound
    unless ``certify`` (seconds to a minute a case with held lengths: tests/test_certificate.py and the
    tests of the bound ask for it), and without the refinement at the segments' peaks unless
    ``refine`` (the poses-only problem, the paper's; the refinement's tests ask for it)."""
    d = yaml.safe_load(SPIRAL.read_text())
    d["solver"]["certify_bound"] = certify
    if not refine:
        d["solver"]["segment_refine"] = 0
    if poses is not None:
        d["trajectory"]["poses"] = poses
    for k, v in sections.items():
        d[k] = copy.deepcopy(v)
    return d



def model_costs(model, tr, F, j, points, stroke=(0.01, 0.29)):
    """The model's own largest |tau| (+inf off the distal stroke) and det(J2) at pose ``j`` for base
    lengths ``points`` (3, M): the reference the relaxation's tables and the certificate are checked against."""
    from prpr_nlp.methods.dp_initialiser import cost_function
    m = points.shape[1]
    f = cost_function(model, stroke).map(m)
    c, d = f(points, np.repeat(tr.P[j][:, None], m, 1), tr.phi[j], np.repeat(F[j][:, None], m, 1))
    return np.asarray(c).ravel(), np.asarray(d).ravel()

def write_yaml(path, d):
    Path(path).write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def run_cli(*args, cwd=None, timeout=600):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "prpr_nlp", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def seed_geometry():
    """The geometry of configs/spiral.yaml, through the package's own loader."""
    from prpr_nlp import load_scenario

    return load_scenario(SPIRAL).manipulator.geometry




def recheck_case(entry: dict, out, scenario: dict, consistent: bool = False):
    """A summary entry against its CSV, from the CSV alone (numpy, not the package's code).

    The max force and energy recompute by the paper's definitions; every stroke and speed
    limit of the resolved ``scenario`` holds within 1e-6; held base lengths never move; with
    ``consistent``, det(J2) keeps one sign. Returns the CSV's columns.
    """
    from prpr_nlp.io.files import read_steps_csv

    s = read_steps_csv(Path(out) / entry["steps_csv"])
    rho = np.column_stack([s[f"rho{i}{j}_m"] for j in (1, 2) for i in (1, 2, 3)])
    tau = np.column_stack([s[f"tau{i}{j}_N"] for j in (1, 2) for i in (1, 2, 3)])
    assert entry["max_force_N"] == pytest.approx(np.abs(tau).max(), rel=1e-12)
    assert entry["energy_J"] == pytest.approx(np.abs(tau[:-1] * np.diff(rho, axis=0)).sum(), rel=1e-12)
    lo, hi = scenario["manipulator"]["stroke_m"]
    vmax = scenario["manipulator"]["max_speed_m_s"]
    cols = slice(3, 6) if entry["manipulator"] == "3-RPR" else slice(0, 6)
    assert rho[:, cols].min() >= lo - 1e-6 and rho[:, cols].max() <= hi + 1e-6
    v = np.diff(rho, axis=0) / np.diff(s["t_s"])[:, None]
    assert np.abs(v).max(initial=0.0) <= vmax + 1e-6
    held = [int(f[0]) - 1 for f in entry["fixed"]]
    assert np.ptp(rho[:, held], axis=0).max(initial=0) == 0.0
    if consistent:
        assert len(set(np.sign(s["det_J2"]))) == 1
    return s


# The command line (``python -c SIGNAL_WHILE_SPAWNING SIGTERM run ...``), with a signal to itself right after
# the first worker process is launched and before it is written its start: the window where a signal used to
# leave a worker's traceback (run --jobs) or a half-started cluster (sweep). ``SIGINT:group`` sends it to the
# whole process group instead, as Ctrl-C in a terminal: the worker just launched gets it too
SIGNAL_WHILE_SPAWNING = """
import os, signal, sys
from multiprocessing import util
from prpr_nlp.cli import main
launch, sent = util.spawnv_passfds, []
name, _, to = sys.argv[1].partition(":")
def spawnv_passfds(path, args, passfds):
    pid = launch(path, args, passfds)
    if "--multiprocessing-fork" in args and not sent:
        sent.append(pid)
        if to == "group":
            os.killpg(0, getattr(signal, name))
        else:
            os.kill(os.getpid(), getattr(signal, name))
    return pid
util.spawnv_passfds = spawnv_passfds
sys.exit(main(sys.argv[2:], process=True))
"""
