"""Every example runs as a user would run it, and every scenario in configs/ runs.

The long scenarios run through the API with fewer poses; the quick start runs as it is.
"""

from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, recheck_case
import prpr_nlp
from prpr_nlp import Status

EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
CONFIGS = sorted(p for p in (ROOT / "configs").glob("*.yaml") if not p.name.startswith("sweep"))


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    p = subprocess.run([sys.executable, str(script), str(tmp_path / "out")], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    pngs = list((tmp_path / "out").glob("*.png"))
    assert pngs and all(f.stat().st_size > 10_000 for f in pngs)


def test_the_examples_are_the_three_concepts():
    assert [p.stem for p in EXAMPLES] == ["own_figure", "ppmp_vs_global", "solve_one_case"]


@pytest.mark.parametrize("config", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_config_runs(config, tmp_path):
    """At 41 poses (the quick start at its own 101), every case of the file, into a folder, read back."""
    poses = {} if config.name == "quickstart.yaml" else {"trajectory": {"poses": 41}}
    # without the lower bound (the grid search and the certificate, a quarter of these runs' time):
    # tests/test_certificate.py and tests/test_global.py run them; the seed's files at 41 poses without the
    # refinement too (the quick start, spiral_path and the examples run it as their files say;
    # tests/test_global.py tests it)
    solver = {"lower_bound": False}
    if config.name in ("spiral.yaml", "spiral_opposite.yaml"):
        solver["segment_refine"] = 0
    sc = prpr_nlp.load_scenario(config, **poses, solver=solver)
    run = prpr_nlp.run(sc, out=tmp_path / "out", jobs=2)
    assert len(run) == len(sc.cases)
    # 41 poses 9 degrees apart are a coarser problem than the file's: an iteration budget may run out, or a
    # guarded PPMP miss its margin, which the status says; nothing fails, and every result kept meets its limits
    assert all(c.kind in (Status.OK, Status.BUDGET, Status.INFEASIBLE) for c in run), run.table()
    assert sum(c.ok for c in run) >= len(run) - 5, run.table()
    for c in run:
        recheck_case(c.summary(), tmp_path / "out", run.scenario)
    back = prpr_nlp.load_results(tmp_path / "out")
    for a, b in zip(run, back):
        assert (a.case, a.status, a.max_force_N, a.energy_J) == (b.case, b.status, b.max_force_N, b.energy_J)
        np.testing.assert_array_equal(a.tau, b.tau)


def test_configs_are_found_from_the_package():
    assert (prpr_nlp.configs_dir() / "spiral.yaml").is_file()
    assert (prpr_nlp.configs_dir() / "quickstart.yaml").is_file()
    # from elsewhere (the installed package, where pip put it): the same files as the checkout's configs/
    p = subprocess.run([sys.executable, "-m", "prpr_nlp", "configs"], capture_output=True, text=True, cwd="/")
    assert p.returncode == 0, p.stderr
    found = Path(p.stdout.strip())
    for f in (ROOT / "configs").glob("*.yaml"):
        assert (found / f.name).read_bytes() == f.read_bytes(), f.name
