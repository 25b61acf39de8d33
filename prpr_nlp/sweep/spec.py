"""Sweep files: the schema, strict validation and the points of a sweep.

A sweep file holds::

    name: platform                    # optional (default: the file's stem, else "sweep")
    base: spiral.yaml                 # a scenario file (relative to the sweep file) or an inline scenario
    set:                              # optional: dotted keys set at every point (not part of the point ids)
      trajectory.poses: 101
    vary:                             # dotted scenario keys, each with a list of values
      manipulator.platform_side_m: [0.04, 0.05, 0.06, 0.08]
      trajectory: [{kind: circle}, {kind: spiral}]   # a whole section: each value replaces it
    mode: product                     # product (default) or zip (the lists taken side by side)
    methods: [ppmp, global]           # optional: keep only the base's cases of these methods
    cases: [...]                      # optional: replace the base's cases (as in a scenario)

Every point is a scenario of its own, validated before anything runs; a bad point
raises a one-line :class:`~prpr_nlp.exceptions.ScenarioError` naming its index, the
key and the varied values (``points[2].manipulator.platform_side_m: ...``). A point's
id is made of the varied values alone (``platform_side_m=0.04``), so it is stable when
other values are added to a list.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
import hashlib
import itertools
import json
from pathlib import Path
import re

from ..exceptions import ScenarioError
from ..io import scenario as scenario_io
from ..io import yaml_file
from ..io.scenario import Scenario
from ..io.schema import TOP_KEYS
from ..methods.registry import METHODS

SWEEP_KEYS = ("name", "base", "set", "vary", "mode", "methods", "cases")
MODES = ("product", "zip")
#: Scenario sections a sweep may vary (the cases are replaced with ``cases:`` instead).
VARIABLE = tuple(k for k in TOP_KEYS if k != "cases")
#: A product larger than this is refused: a typo, most likely, rather than a plan.
MAX_POINTS = 10_000
_ID_CHARS = re.compile(r"[^A-Za-z0-9_.+=-]")
_ID_KEPT = "_ . + = -"  # the other characters an id keeps (_ID_CHARS)


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its index, its id, the varied values and its scenario."""
    index: int
    id: str
    values: dict
    scenario: Scenario

    def label(self) -> str:
        """The varied values in words: ``platform_side_m=0.04, moment_Nm=5``."""
        return _label(self.values)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the varied keys, the mode and every point, resolved."""
    name: str
    keys: tuple
    mode: str
    points: tuple
    hash: str

    def point(self, point_id: str) -> Point:
        for p in self.points:
            if p.id == point_id:
                return p
        raise KeyError(f"no point {point_id!r} in sweep {self.name!r}")

    def manifest(self) -> dict:
        """``DIR/sweep.json``: what the folder holds, and the hash a resume checks."""
        return {"name": self.name, "hash": self.hash, "mode": self.mode, "keys": list(self.keys),
                "points": [{"index": p.index, "id": p.id, "values": p.values} for p in self.points]}


def _short(v) -> str:
    if isinstance(v, dict):
        return v.get("kind", "{...}") if isinstance(v.get("kind"), str) else "{...}"
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, bool) or v is None else str(v)


def _label(values: dict) -> str:
    return ", ".join(f"{k}={_short(v)}" for k, v in values.items())


def _digest(obj, n: int = 64) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


def _id_part(v) -> str:
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, (int, float, str)):
        return _ID_CHARS.sub("_", str(v)) or "_"
    kind = v.get("kind") if isinstance(v, dict) else None
    head = f"{_ID_CHARS.sub('_', kind)}-" if isinstance(kind, str) else ""
    return head + _digest(v, 8)


def point_id(values: dict) -> str:
    """The stable id of a point, from its varied values only."""
    leaves = [k.rsplit(".", 1)[-1] for k in values]
    names = [leaf if leaves.count(leaf) == 1 else k for leaf, k in zip(leaves, values)]
    pid = "_".join(f"{n}={_id_part(v)}" for n, v in zip(names, values.values()))
    return pid if len(pid) <= 96 else f"{pid[:80]}-{_digest(values, 12)}"


def _read(source):
    """(content, folder the relative paths resolve from, default name)."""
    if isinstance(source, dict):
        return copy.deepcopy(source), Path("."), "sweep"
    try:
        raw = yaml_file.read_yaml(source)
    except ScenarioError as exc:
        raise ScenarioError("sweep", exc.problem, exc.value) from None
    return raw, Path(source).parent, Path(source).stem


def _base(raw, sweep_dir: Path):
    if "base" not in raw:
        raise ScenarioError("base", "is required: a scenario file (relative to the sweep file) or a scenario",
                            None, show_value=False)
    base = raw["base"]
    if isinstance(base, str) and base:
        path = sweep_dir / base
        try:
            content = yaml_file.read_yaml(path)
        except ScenarioError as exc:
            raise ScenarioError("base", exc.problem, exc.value) from None
        if not isinstance(content, dict):
            raise ScenarioError("base", "the scenario file must hold a mapping of sections", str(path))
        return content, path.parent
    if isinstance(base, dict):
        return copy.deepcopy(base), sweep_dir
    raise ScenarioError("base", "must be a scenario file name or a scenario mapping", base)


def _dotted_key(path: str, key) -> list:
    parts = key.split(".") if isinstance(key, str) else [None]
    if not all(parts) or parts[0] not in VARIABLE:
        hint = " (vary the cases with cases:)" if parts[0] == "cases" else ""
        raise ScenarioError(path, f"must be a dotted key under {', '.join(VARIABLE)}{hint}", key, show_value=False)
    return parts


def _fixed_values(raw) -> dict:
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise ScenarioError("set", "must be a mapping of dotted scenario keys to values", fixed)
    for key in fixed:
        _dotted_key(f"set.{key}", key)
    return fixed


def _vary(raw) -> dict:
    vary = raw.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise ScenarioError("vary", "must be a mapping of dotted scenario keys to lists of values", vary)
    for key, values in vary.items():
        _dotted_key(f"vary.{key}", key)
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"vary.{key}", "must be a non-empty list of values", values)
        for other in vary:
            if other != key and isinstance(other, str) and other.startswith(key + "."):
                raise ScenarioError(f"vary.{other}", f"overlaps vary.{key} (which sets the whole of it)", other,
                                    show_value=False)
    return vary


def _combine(vary: dict, mode: str) -> list[dict]:
    keys, lists = list(vary), list(vary.values())
    if mode == "zip":
        lengths = [len(v) for v in lists]
        if len(set(lengths)) > 1:
            raise ScenarioError("vary", "mode zip needs lists of one length",
                                ", ".join(f"{k}: {n}" for k, n in zip(keys, lengths)))
        combos = list(zip(*lists))
    else:
        total = 1
        for v in lists:
            total *= len(v)
        if total > MAX_POINTS:
            raise ScenarioError("vary", f"makes {total} points, more than {MAX_POINTS}", total)
        combos = list(itertools.product(*lists))
    return [dict(zip(keys, copy.deepcopy(c))) for c in combos]


def _set(raw: dict, key: str, value, where: str) -> None:
    parts = key.split(".")
    node = raw
    for j, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ScenarioError(f"{where}.{key}", f"cannot be set: {'.'.join(parts[:j + 1])} is not a section",
                                child)
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def _methods(raw):
    methods = raw.get("methods")
    if methods is None:
        return None
    if isinstance(methods, str):
        methods = [methods]
    if not isinstance(methods, list) or not methods:
        raise ScenarioError("methods", f"must be a list of methods (of {', '.join(METHODS)})", methods)
    for i, m in enumerate(methods):
        if m not in METHODS:
            raise ScenarioError(f"methods[{i}]", f"unknown method (one of {', '.join(METHODS)})", m)
    return methods


def load_sweep(source) -> SweepSpec:
    """Read and validate a sweep file (or its content as a dict); every point is validated.

    Raises
    ------
    ScenarioError
        One line naming the key, or the point's index and key, and the bad value.
    """
    raw, sweep_dir, default_name = _read(source)
    if not isinstance(raw, dict):
        raise ScenarioError("sweep", "must be a mapping with base: and vary:", raw)
    for k in raw:
        if k not in SWEEP_KEYS:
            raise ScenarioError(str(k), f"unknown key of a sweep (allowed: {', '.join(SWEEP_KEYS)})", raw[k])
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ScenarioError("name", "must be a non-empty string", name)
    mode = raw.get("mode", "product")
    if mode not in MODES:
        raise ScenarioError("mode", f"must be one of {', '.join(MODES)}", mode)
    base, base_dir = _base(raw, sweep_dir)
    fixed_values = _fixed_values(raw)
    for key, value in fixed_values.items():
        _set(base, key, value, "set")
    vary = _vary(raw)
    for key in fixed_values:  # a key both set and varied: vary won, and set was silently lost
        both = [v for v in vary if v == key or v.startswith(key + ".") or key.startswith(v + ".")]
        if both:
            raise ScenarioError(f"set.{key}", f"is varied too (vary.{both[0]}): set it in one place", None,
                                show_value=False)
    methods = _methods(raw)
    if "cases" in raw:
        if not isinstance(raw["cases"], list) or not raw["cases"]:
            raise ScenarioError("cases", "must be a non-empty list of cases", raw["cases"])
        base["cases"] = copy.deepcopy(raw["cases"])
    points, seen, same, resolved_dicts = [], {}, {}, []
    for i, values in enumerate(_combine(vary, mode)):
        where = f"points[{i}]"
        scenario_raw = copy.deepcopy(base)
        for key, value in values.items():
            _set(scenario_raw, key, value, where)
        label = _label(values)
        try:
            sc = scenario_io.from_dict(scenario_raw, base_dir=base_dir)
        except ScenarioError as exc:
            rest = str(exc)[len(exc.path) + 2:]
            raise ScenarioError(f"{where}.{exc.path}", f"{rest} (at {label})", show_value=False) from None
        if methods is not None:
            kept = tuple(c for c in sc.cases if c.method in methods)
            if not kept:
                raise ScenarioError("methods", f"no case of the scenario uses these methods (at {where}: {label})",
                                    ",".join(methods))
            sc = replace(sc, cases=kept)
        pid = point_id(values)
        if pid in seen:
            j, other = seen[pid]
            problem = (f"has the same values as points[{j}] ({label})" if other == values else
                       f"has the id {pid!r} of points[{j}] ({label}, there {_label(other)}): an id keeps letters, "
                       f"digits and {_ID_KEPT} of the values alone, so they must differ there")
            raise ScenarioError(where, problem, None, show_value=False)
        seen[pid] = (i, values)
        resolved_dict = sc.to_dict()
        resolved = json.dumps(resolved_dict, sort_keys=True, default=str)
        if resolved in same:  # values that differ but resolve alike ([1, 1.0] of an integer key): one run twice
            raise ScenarioError(where, f"resolves to the scenario of points[{same[resolved]}] ({label})", None,
                                show_value=False)
        same[resolved] = i
        points.append(Point(i, pid, values, sc))
        resolved_dicts.append(resolved_dict)
    digest = _digest({"mode": mode, "points": [[p.id, d] for p, d in zip(points, resolved_dicts)]})
    return SweepSpec(name=name, keys=tuple(vary), mode=mode, points=tuple(points), hash=digest)
