"""Shared helpers: short scenarios (41 to 101 poses) and the command line in a subprocess."""

import copy
import os
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SPIRAL = ROOT / "configs" / "spiral.yaml"


def spiral_dict(poses=None, **sections):
    """configs/spiral.yaml as a dict, with optional section overrides."""
    d = yaml.safe_load(SPIRAL.read_text())
    if poses is not None:
        d["trajectory"]["poses"] = poses
    for k, v in sections.items():
        d[k] = copy.deepcopy(v)
    return d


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


@pytest.fixture
def spiral():
    return spiral_dict
