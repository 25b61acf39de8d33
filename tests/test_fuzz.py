"""Seeded fuzzing of the scenario validation: random mutations of configs/spiral.yaml.

Every mutation must either load and validate or raise ScenarioError (one line naming
the dotted path), never another exception, never a NaN in the resolved scenario,
never a hang. Most mutations go through ``from_dict`` in-process; a sample goes
through the command line (``--methods evaluate --quiet``), whose contract is: status
0 or 2, no traceback, one stderr line and nothing under ``--out`` on status 2, no
NaN/Infinity in ``summary.json`` on status 0.
"""

import copy
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings

import pytest
import yaml

from conftest import ROOT, run_cli, spiral_dict, write_yaml
from prpr_nlp.exceptions import ScenarioError
from prpr_nlp.io.scenario import from_dict, load

SEED = 6  # the number; change it to explore, keep it fixed in CI
N_MUTATIONS = 1500
N_CLI = 20  # command-line runs of the sample (30 took 21 s of CI's 15 minutes; the in-process 1,500 stay)
BUDGET_S = 30  # per in-process mutation; a valid 200,000-pose spiral validates in ~4 s
CLI_TIMEOUT_S = 120

NAN, INF = float("nan"), float("inf")
HUGE = [1e300, -1e300, 1.7976931348623157e308, 10**400, -(10**400), 2**63, 5e-324, 1e-300]
ODD = ["abc", "", "0.3", "1e3", "nan", True, False, None, [], {}, [1, 2], [[0.1]], {"x": 1}, {"kind": "spiral"},
       0, 1, -1, 2.5, 0.0, -0.0, NAN, INF, -INF, "all-combinations", "3-RPR", "evaluate", "11", 11, [11, 11]]
EXTRA_KEYS = ["extra", "kind", "Base_side_m", "poses", "method", "", "name", 1, None, True, "cases", "solver"]


# --- the mutator --------------------------------------------------------------------

def _nodes(tree, path=()):
    """(path, value) of every node below the root (mappings, lists and leaves)."""
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for k, v in items:
        yield path + (k,), v
        yield from _nodes(v, path + (k,))


def _get(tree, path):
    for k in path:
        tree = tree[k]
    return tree


def _numbers(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _mutate_once(rng: random.Random, d):
    """One random mutation of ``d`` (in place, or a replaced root). Returns (label, d)."""
    if not isinstance(d, dict) or not d:
        return "root stays", d
    if rng.random() < 0.02:
        root = rng.choice([None, [], "spiral", 1, [d], list(d.values())])
        return f"root -> {type(root).__name__}", root
    # pick a section first (uniformly), then a node in it, so the 15 cases do not crowd out the rest
    section = rng.choice(list(d))
    nodes = [((section,), d[section])] + list(_nodes(d[section], (section,)))
    path, value = rng.choice(nodes)
    parent, key = _get(d, path[:-1]), path[-1]
    op = rng.choice(["type", "sign", "delete", "extra", "huge", "nonfinite", "nesting", "string", "empty",
                     "sibling", "scale", "swap"])
    lab = f"{op} {'.'.join(map(str, path))}"
    if op == "type":
        parent[key] = copy.deepcopy(rng.choice(ODD))
    elif op == "sign":
        if _numbers(value):
            parent[key] = -value
        elif isinstance(value, list) and value and any(_numbers(x) for x in value):
            i = rng.choice([i for i, x in enumerate(value) if _numbers(x)])
            value[i] = -value[i]
        else:
            parent[key] = -1
    elif op == "delete":
        if isinstance(value, (dict, list)) and value and rng.random() < 0.5:
            k = rng.choice(list(value) if isinstance(value, dict) else range(len(value)))
            del value[k]
        else:
            del parent[key]
    elif op == "extra":
        if isinstance(value, dict):
            value[rng.choice(EXTRA_KEYS)] = copy.deepcopy(rng.choice(ODD))
        elif isinstance(value, list):
            value.append(copy.deepcopy(rng.choice(ODD + (value[:1] if value else []))))
        else:
            parent_is_map = isinstance(parent, dict)
            if parent_is_map:
                parent[rng.choice(EXTRA_KEYS)] = copy.deepcopy(rng.choice(ODD))
            else:
                parent.append(copy.deepcopy(value))
    elif op == "huge":
        if isinstance(value, list) and value:
            value[rng.randrange(len(value))] = rng.choice(HUGE)
        else:
            parent[key] = rng.choice(HUGE)
    elif op == "nonfinite":
        if isinstance(value, list) and value:
            value[rng.randrange(len(value))] = rng.choice([NAN, INF, -INF])
        else:
            parent[key] = rng.choice([NAN, INF, -INF])
    elif op == "nesting":
        if isinstance(value, dict):
            parent[key] = rng.choice([list(value.values()), [value], list(value)])
        elif isinstance(value, list):
            parent[key] = rng.choice([{str(i): x for i, x in enumerate(value)}, value[0] if value else None,
                                      [value], {"value": value}])
        else:
            parent[key] = rng.choice([[value], {"value": value}, {key: value}])
    elif op == "string":
        if isinstance(value, list) and value:
            i = rng.randrange(len(value))
            value[i] = str(value[i])
        else:
            parent[key] = str(value)
    elif op == "empty":
        parent[key] = rng.choice([{}, None, [], ""])
    elif op == "sibling":
        # a value copied from a neighbour: equal list items, a key's value under another key
        if isinstance(value, list) and len(value) > 1:
            i, j = rng.sample(range(len(value)), 2)
            value[i] = copy.deepcopy(value[j])
        else:
            others = list(parent) if isinstance(parent, dict) else list(range(len(parent)))
            parent[key] = copy.deepcopy(parent[rng.choice(others)])
    elif op == "scale":
        # a plausible number that may or may not stay valid (and may be heavy: see _tame)
        f = rng.choice([0.0, 0.5, 2.0, 10.0, 1e3, 1e-3, -1.0, 1.0 + 1e-12])
        if _numbers(value):
            parent[key] = value * f
        elif isinstance(value, list) and value and all(_numbers(x) for x in value):
            value[rng.randrange(len(value))] *= f
        else:
            parent[key] = f
    elif op == "swap":
        _, other = rng.choice(nodes)
        parent[key] = copy.deepcopy(other)
    return lab, d


def mutations(seed=SEED, n=N_MUTATIONS):
    """``n`` deterministic mutations (1 to 3 operations each) of the seed scenario."""
    rng = random.Random(seed)
    seed_dict, out = spiral_dict(), []
    for j in range(n):
        d, labels = copy.deepcopy(seed_dict), []
        for _ in range(rng.choice([1, 1, 1, 2, 3])):
            lab, d = _mutate_once(rng, d)
            labels.append(lab)
        out.append((f"{j}: {'; '.join(labels)}", d))
    return out


# --- checking one outcome ---------------------------------------------------------

class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def validate(d):
    """from_dict under a time budget and with warnings recorded. Returns
    (scenario or None, ScenarioError or None, warnings)."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(BUDGET_S)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                return from_dict(copy.deepcopy(d)), None, caught
            except ScenarioError as exc:
                return None, exc, caught
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def check(label, d):
    try:
        sc, err, caught = validate(d)
    except _Hang:
        pytest.fail(f"{label}: from_dict took more than {BUDGET_S} s")
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{label}: {type(exc).__name__} escaped from_dict: {exc}")
    # numpy warnings would be extra stderr lines on the command line
    assert not caught, f"{label}: warnings during validation: {[str(w.message) for w in caught]}"
    if err is not None:
        text = str(err)
        assert "\n" not in text, f"{label}: multi-line error {text!r}"
        assert text.startswith(f"{err.path}: {err.problem}"), f"{label}: {text!r}"
        return "error", text
    # a valid scenario resolves to finite JSON: no NaN/inf slipped through
    json.dumps(sc.to_dict(), allow_nan=False)
    return "valid", None


@pytest.fixture(scope="module")
def fuzzed():
    return mutations()


def test_every_mutation_validates_or_raises_scenario_error(fuzzed):
    assert len(fuzzed) >= 300
    outcomes = {"valid": 0, "error": 0}
    for label, d in fuzzed:
        kind, _ = check(label, d)
        outcomes[kind] += 1
    # the fuzzer exercises both outcomes
    assert outcomes["valid"] >= 20 and outcomes["error"] >= 200, outcomes


def test_mutations_are_deterministic():
    a, b = mutations(n=50), mutations(n=50)
    assert [x[0] for x in a] == [x[0] for x in b]
    assert yaml.safe_dump(a[-1][1]) == yaml.safe_dump(b[-1][1])


# --- the command line on a sample ---------------------------------------------------

def _tame(d):
    """Keep a valid mutation light: at most 101 poses, only the evaluate cases."""
    d = copy.deepcopy(d)
    tr = d.get("trajectory") if isinstance(d, dict) else None
    if isinstance(tr, dict) and tr.get("kind", "spiral") in ("spiral", "circle", "line"):
        n = tr.get("poses", 801)
        if not _numbers(n) or n > 101:
            tr["poses"] = 101
    cases = d.get("cases") if isinstance(d, dict) else None
    if isinstance(cases, list):
        keep = [c for c in cases if isinstance(c, dict) and c.get("method") == "evaluate"]
        if keep:
            d["cases"] = keep
    return d


def _no_constant(name):
    raise AssertionError(f"summary.json holds {name}")


def cli_sample(fuzzed, n=N_CLI):
    """Half valid (tamed), half invalid mutations, in order; the YAML round trip included."""
    valid, invalid = [], []
    for label, d in fuzzed:
        sc, err, _ = validate(d)
        if err is None:
            t = _tame(d)
            valid.append((label + " [tamed]", t))
        else:
            invalid.append((label, d))  # invalid stays invalid: nothing is tamed
    k = min(len(valid), n // 2)
    return valid[:k] + invalid[: n - k]


def test_command_line_on_a_sample(fuzzed, tmp_path):
    sample = cli_sample(fuzzed)
    assert len(sample) >= 20
    statuses = []
    for j, (label, d) in enumerate(sample):
        f = tmp_path / f"m{j}.yaml"
        write_yaml(f, d)
        # what the command line must say: from_dict of exactly what it reads
        try:
            load(f)
            expect = None
        except ScenarioError as exc:
            expect = f"error: {exc}"
        out = tmp_path / f"out{j}"
        p = run_cli("run", f, "--out", out, "--methods", "evaluate", "--quiet", timeout=CLI_TIMEOUT_S)
        statuses.append(p.returncode)
        assert p.returncode in (0, 2), f"{label}: status {p.returncode}\n{p.stderr}"
        assert "Traceback" not in p.stderr, f"{label}:\n{p.stderr}"
        if p.returncode == 2:
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: "), f"{label}: {p.stderr!r}"
            if expect is not None:
                assert lines[0] == expect, label
            assert not out.exists(), f"{label}: {out} created on status 2"
        else:
            assert expect is None, f"{label}: the command line ran an invalid scenario ({expect})"
            assert p.stderr == "", f"{label}: --quiet run wrote {p.stderr!r}"
            doc = json.loads((out / "summary.json").read_text(), parse_constant=_no_constant)
            assert doc["cases"], label
    assert 0 in statuses and 2 in statuses, statuses


# --- regressions: mutations that exposed validation bugs ------------------------------

def _set(path, value):
    def f(d):
        node = _get(d, path[:-1])
        node[path[-1]] = value
        return d
    return f


REGRESSIONS = [
    # an int beyond the float range raised OverflowError in _num
    # (the value is quoted cut to 80 characters: a message stays one short line)
    ("huge int", _set(("manipulator", "base_side_m"), 10**400),
     f"manipulator.base_side_m: must be finite, got {str(10**400)[:76]} ..."),
    ("huge int poses", _set(("trajectory", "poses"), -(10**400)),
     f"trajectory.poses: must be finite, got {str(-(10**400))[:76]} ..."),
    # true == 1 passed as a force sign
    ("bool force sign", _set(("wrench", "force_sign"), True),
     "wrench.force_sign: must be one of 1, -1, got True"),
    # two base vertices on one point: n_i1 = 0/0 (NaN) and a numpy warning
    ("equal leg angles", _set(("manipulator", "leg_angles_deg"), [90, 90, 330]),
     "manipulator.leg_angles_deg: must be three distinct angles (mod 360), got [90, 90, 330]"),
    ("leg angles equal mod 360", _set(("manipulator", "leg_angles_deg"), [90, 450, 330]),
     "manipulator.leg_angles_deg: must be three distinct angles (mod 360), got [90, 450, 330]"),
    # numpy overflow/invalid warnings (extra stderr lines) before the trajectory error
    ("spiral overflows", lambda d: (d["trajectory"].update(psi_deg=1, beta_end_deg=3600), d)[1],
     "trajectory: must have at least 2 distinct, finite, successive poses, got 'spiral'"),
    ("time overflows", _set(("trajectory", "speed_m_s"), 5e-324),
     "trajectory.speed_m_s: gives times that are not finite (the path's length over the speed overflows), got 5e-324"),
    ("zero-length line", _set(("trajectory",), {"kind": "line", "start_m": [0, 0], "end_m": [0, 0]}),
     "trajectory: must have at least 2 distinct, finite, successive poses, got 'line'"),
]


@pytest.mark.parametrize("label,change,message", REGRESSIONS, ids=[r[0] for r in REGRESSIONS])
def test_regressions(label, change, message):
    d = change(spiral_dict())
    kind, text = check(label, d)
    assert (kind, text) == ("error", message)


def test_regression_yaml_integer_too_long_for_python(tmp_path):
    """A 5,000-digit integer: PyYAML's int() raised ValueError (not YAMLError) through load."""
    f = tmp_path / "long.yaml"
    f.write_text(yaml.safe_dump(spiral_dict()).replace("base_side_m: 0.3", "base_side_m: 1" + "0" * 5000))
    with pytest.raises(ScenarioError, match=r"^scenario: invalid YAML: .*digits"):
        load(f)
    p = run_cli("run", f, "--out", tmp_path / "out", "--quiet", timeout=CLI_TIMEOUT_S)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_regression_overflowing_trajectory_is_one_line_on_the_command_line(tmp_path):
    """numpy printed RuntimeWarnings on stderr before the one error line."""
    d = spiral_dict()
    d["trajectory"]["a_m"] = 1.7976931348623157e308  # r = a exp(beta cot psi) overflows
    f = write_yaml(tmp_path / "huge.yaml", d)
    p = run_cli("run", f, "--out", tmp_path / "out", "--quiet", timeout=CLI_TIMEOUT_S)
    assert (p.returncode, p.stderr) == (
        2, "error: trajectory: must have at least 2 distinct, finite, successive poses, got 'spiral'\n")
    assert not (tmp_path / "out").exists()


# --- issue 15: hostile use, seeded -----------------------------------------------------
# Each class asserts no traceback, the documented exit status (docs/results.md) and that
# every summary entry matches its CSV (tests/test_hostile.py: assert_folder_matches_summary).

from test_hostile import EVALUATE, GIVEN, assert_folder_matches_summary  # noqa: E402


def _interrupt_scenario(tmp_path, step2="newton"):
    d = spiral_dict(61)
    d["solver"]["step2"] = step2
    d["cases"] = (EVALUATE + [dict(GIVEN, id=f"given{j}", initial_rho1_m=[0.054 + 0.01 * j, 0.202, 0.29])
                              for j in range(3)] + [{"method": "global", "fixed": ["11", "21"]}])
    return write_yaml(tmp_path / f"interrupt_{step2}.yaml", d)


class TestInterruptsAtRandomTimes:
    """SIGINT or SIGTERM at a seeded random time: in the DP, inside IPOPT, in a PPMP pass,
    while a case is written, or after the last case. Exit 0 (everything had finished) or 130."""

    @pytest.mark.parametrize("trial", range(4))
    def test_signal_at_a_random_time(self, tmp_path, trial):
        rng = random.Random(SEED * 100 + trial)
        step2 = rng.choice(["newton", "ipopt"])
        sig = rng.choice([signal.SIGINT, signal.SIGTERM])
        jobs = rng.choice(["1", "2"])
        delay = rng.uniform(0.5, 12.0)
        scenario, out = _interrupt_scenario(tmp_path, step2), tmp_path / "out"
        proc = subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out),
                                 "--jobs", jobs], stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                env=dict(os.environ, MPLBACKEND="Agg"))
        time.sleep(delay)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        label = f"trial {trial}: {sig!r} at {delay:.1f} s, step2 {step2}, --jobs {jobs}"
        assert proc.returncode in (0, 130), f"{label}: {proc.returncode}\n{err}"
        assert "Traceback" not in err, f"{label}:\n{err}"
        if (out / "summary.json").exists():
            doc = assert_folder_matches_summary(out)
            statuses = [c["status"] for c in doc["cases"]]
            assert not any("NonIpopt" in s for s in statuses), label
            assert ("interrupted" in statuses) == (proc.returncode == 130), (label, statuses)
            if proc.returncode == 130:  # and the run resumes to the end
                p = run_cli("run", scenario, "--resume", out, "--quiet", "--jobs", "1")
                assert p.returncode == 0, p.stderr
                assert "interrupted" not in [c["status"] for c in assert_folder_matches_summary(out)["cases"]]
        else:
            assert proc.returncode == 130, label


def _mutations_of_a_folder():
    """(label, function of (out, csv_input)) that damage a results folder."""
    def csv_lines(out, f):
        return (out / "cases" / f).read_text().splitlines(keepends=True)

    def truncate(out, rng):
        f = rng.choice(sorted(p.name for p in (out / "cases").iterdir()))
        lines = csv_lines(out, f)
        (out / "cases" / f).write_text("".join(lines[: rng.randrange(1, len(lines))]))

    def edit_cell(out, rng):
        f = rng.choice(sorted(p.name for p in (out / "cases").iterdir()))
        lines = csv_lines(out, f)
        i = rng.randrange(1, len(lines))
        cells = lines[i].rstrip("\n").split(",")
        j = rng.randrange(1, len(cells))
        cells[j] = rng.choice(["", "nan", "x", "1e300", repr(float(cells[j] or 0) * 1.001 + 1e-6)])
        lines[i] = ",".join(cells) + "\n"
        (out / "cases" / f).write_text("".join(lines))

    def edit_summary(out, rng):
        doc = json.loads((out / "summary.json").read_text())
        c = rng.choice(doc["cases"])
        key = rng.choice(["max_force_N", "energy_J", "status", "steps_csv", "case", "singularity_crossings",
                          "wall_s", "fixed"])
        action = rng.choice(["delete", "string", "null", "number", "list"])
        if action == "delete":
            c.pop(key, None)
        else:
            c[key] = {"string": "abc", "null": None, "number": 1.5, "list": [1]}[action]
        (out / "summary.json").write_text(json.dumps(doc))

    def truncate_summary(out, rng):
        text = (out / "summary.json").read_text()
        (out / "summary.json").write_text(text[: rng.randrange(0, len(text))])

    def replace_summary(out, rng):
        (out / "summary.json").write_text(rng.choice(["[]", "{}", "null", '{"cases": 1, "scenario": 2}', "\xe9"]))

    def delete_csv(out, rng):
        f = rng.choice(sorted(p.name for p in (out / "cases").iterdir()))
        (out / "cases" / f).unlink()

    def change_input(out, rng):
        csv = out.parent / "w.csv"
        rows = csv.read_text().splitlines()
        i = rng.randrange(2, len(rows))
        x, y = rows[i].split(",")
        rows[i] = f"{x},{float(y) + 1e-4}"
        csv.write_text("\n".join(rows) + "\n")

    def stray_case(out, rng):  # cases/ is the run's own: a resume removes what its summary does not list
        (out / "cases" / "stray.csv").write_text("k\n")

    def stray_file(out, rng):  # anything else is the user's: refused
        (out / "notes.txt").write_text("mine\n")

    return [truncate, edit_cell, edit_summary, truncate_summary, replace_summary, delete_csv, change_input,
            stray_case, stray_file]


class TestResumesOnMutatedFolders:
    """A finished folder, damaged at random, then --resume: exit 0 with every entry matching
    its CSV (the damaged cases run again), or one line and exit 2 (nothing changed)."""

    @pytest.fixture(scope="class")
    @classmethod
    def base(cls, tmp_path_factory):
        tmp = tmp_path_factory.mktemp("resume_base")
        (tmp / "w.csv").write_text("x_m,y_m\n" + "".join(f"{-0.02 + 0.001 * i!r},{0.0005 * i!r}\n"
                                                         for i in range(41)))
        d = spiral_dict(cases=EVALUATE + [dict(GIVEN, id="given")])
        d["trajectory"] = {"kind": "csv", "path": "w.csv", "speed_m_s": 0.005, "phi_deg": 30}
        scenario = write_yaml(tmp / "s.yaml", d)
        out = tmp / "out"
        p = run_cli("run", scenario, "--out", out, "--quiet")
        assert p.returncode == 0, p.stderr
        return tmp

    @pytest.mark.parametrize("trial", range(12))
    def test_resume_after_a_random_mutation(self, base, tmp_path, trial):
        import shutil

        rng = random.Random(SEED * 1000 + trial)
        work = tmp_path / "w"
        shutil.copytree(base, work)
        out = work / "out"
        mutations = _mutations_of_a_folder()
        mutate = mutations[trial] if trial < len(mutations) else rng.choice(mutations)
        mutate(out, rng)
        before = (out / "summary.json").read_bytes()
        p = run_cli("run", work / "s.yaml", "--resume", out, "--jobs", "1")
        label = f"trial {trial}: {mutate.__name__}"
        assert "Traceback" not in p.stderr, f"{label}:\n{p.stderr}"
        assert p.returncode in (0, 2), f"{label}: {p.returncode}\n{p.stderr}"
        if p.returncode == 2:
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: --resume: "), f"{label}: {p.stderr!r}"
            assert (out / "summary.json").read_bytes() == before, label
        else:
            assert mutate.__name__ not in ("change_input", "replace_summary", "stray_file"), label
            doc = assert_folder_matches_summary(out)
            assert [c["status"] for c in doc["cases"]] == ["ok", "ok"], label


class TestConcurrentRunsIntoOneFolder:
    """Runs started together into one folder: each exits 0 or refuses (one line, exit 2,
    'in use'), and the folder left behind is one run's, whole."""

    @pytest.mark.parametrize("trial", range(2))
    def test_runs_at_once(self, tmp_path, trial):
        rng = random.Random(SEED * 10_000 + trial)
        d = spiral_dict(41, cases=EVALUATE + [dict(GIVEN, id=f"g{j}") for j in range(3)])
        scenario = write_yaml(tmp_path / "s.yaml", d)
        out = tmp_path / "out"
        env = dict(os.environ, MPLBACKEND="Agg")
        procs = []
        for _ in range(3):
            procs.append(subprocess.Popen([sys.executable, "-m", "prpr_nlp", "run", str(scenario), "--out", str(out),
                                           "--quiet", "--jobs", "1"], stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                          env=env))
            time.sleep(rng.uniform(0.0, 1.5))
        results = [(q.wait(timeout=300), q.stderr.read()) for q in procs]
        assert any(code == 0 for code, _ in results), results
        for code, err in results:
            assert "Traceback" not in err and code in (0, 2), results
            if code == 2:
                assert err.startswith("error: --out: is in use by another run") and err.count("\n") == 1, err
        doc = assert_folder_matches_summary(out)
        assert [c["status"] for c in doc["cases"]] == ["ok"] * 4


class TestOversizedOrSelfReferencingYaml:
    """Alias bombs, recursive aliases, deep nesting, long values and big files: a one-line
    ScenarioError, quickly, in bounded memory; through the command line, exit 2."""

    @staticmethod
    def _document(rng):
        kind = rng.choice(["bomb", "recursive", "deep", "long", "big", "many-keys"])
        if kind == "bomb":
            width, depth = rng.randint(5, 12), rng.randint(5, 10)
            lines = [f"l0: &l0 [{', '.join(['1'] * width)}]"]
            lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * width)}]" for i in range(1, depth)]
            where = rng.choice(["name", "cases", "trajectory"])
            kind = "bomb" if width ** depth > 200_000 else "small bomb"  # the small ones fail validation
            return kind, "\n".join(lines) + f"\n{where}: *l{depth - 1}\n"
        if kind == "recursive":
            return kind, rng.choice(["a: &a [*a]\n", "a: &a {b: *a}\n", "name: &n [1, [2, *n]]\n",
                                     "cases: &c [{method: evaluate, fixed: *c}]\n"])
        if kind == "deep":
            n = rng.randint(2_000, 5_000)
            return kind, "name: " + "[" * n + "]" * n + "\n"
        if kind == "long":
            return kind, "name: " + "x" * rng.randint(100_000, 900_000) + "\n"
        if kind == "big":
            return kind, "name: big\n" + "#" * (1024 * 1024 + rng.randint(1, 1000)) + "\n"
        return kind, "".join(f"k{i}: {i}\n" for i in range(rng.randint(10_000, 20_000)))

    def test_random_documents_in_process(self, tmp_path):
        from prpr_nlp.io.scenario import read_yaml

        rng = random.Random(SEED)
        for j in range(16):
            kind, text = self._document(rng)
            f = tmp_path / f"d{j}.yaml"
            f.write_text(text)
            t0 = time.monotonic()
            try:
                load(f)
            except ScenarioError as exc:
                msg = str(exc)
            else:
                pytest.fail(f"{j} {kind}: accepted")
            assert time.monotonic() - t0 < BUDGET_S, (j, kind)
            assert "\n" not in msg and len(msg) < 400, (j, kind, msg[:500])
            if kind in ("bomb", "recursive"):
                with pytest.raises(ScenarioError, match="through aliases"):
                    read_yaml(f)

    def test_on_the_command_line(self, tmp_path):
        rng = random.Random(SEED + 1)
        for j in range(4):
            kind, text = self._document(rng)
            f = tmp_path / f"d{j}.yaml"
            f.write_text(text)
            p = run_cli("run", f, "--out", tmp_path / f"out{j}", timeout=CLI_TIMEOUT_S)
            assert p.returncode == 2 and "Traceback" not in p.stderr, (kind, p.stderr[-500:])
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and len(lines[0]) < 400, (kind, p.stderr[:500])
            assert not (tmp_path / f"out{j}").exists()
