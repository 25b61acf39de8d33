"""The per-pose functions compiled to C (prpr_nlp.model.native): the same numbers as CasADi's virtual
machine, bit for bit, and the virtual machine whenever compiling is off, impossible or fails."""

import os
import shutil
import stat
import time

import casadi as ca
import numpy as np
import pytest

from conftest import spiral_dict
from prpr_nlp.io import scenario as S
from prpr_nlp.methods import ppmp
from prpr_nlp.methods.ppmp_step import Step2
from prpr_nlp.model import Model, native

HAS_CC = shutil.which("cc") is not None


def _setup(poses=101):
    d = spiral_dict(poses)
    d["trajectory"]["beta_end_deg"] = (poses - 1) * 360 / 800
    sc = S.from_dict(d)
    tr = sc.build_trajectory()
    return sc, tr, sc.build_wrench(tr), Model(sc.manipulator.geometry)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PRPR_NLP_CACHE", str(tmp_path))
    monkeypatch.delenv(native.ENV, raising=False)
    return tmp_path


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
@pytest.mark.parametrize("fixed", [(), ("11",), ("21", "31"), ("11", "21", "31")])
def test_compiled_step2_is_the_virtual_machines_bit_for_bit(fixed, cache):
    sc, tr, F, model = _setup()
    settings = ppmp.step_settings(sc)
    fast, slow = Step2(model, fixed, settings), Step2(model, fixed, settings)
    assert fast.compile() and not slow.step.is_a("External")
    starts = ppmp.latin_hypercube(np.random.default_rng(3), 6, 0.01, 0.29)
    for keep_sign in (False, True):
        a, b = fast.run(tr, F, starts[0], keep_sign), slow.run(tr, F, starts[0], keep_sign)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        for threads in (1, 2):
            for x, y in zip(fast.run_many(tr, F, starts, keep_sign, threads), slow.run_many(tr, F, starts, keep_sign)):
                np.testing.assert_array_equal(x, y)


def _tiny(name):
    """A function no test loaded before in this process (a library once loaded stays loaded by its path)."""
    x = ca.SX.sym("x", 2)
    return ca.Function(name, [x], [ca.sin(x) * x[0] + 1 / 3])


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_library_is_made_once_then_found(cache):
    _, _, _, model = _setup(41)
    before = dict(native.counts)
    f = native.compiled(model.pose)
    assert native.counts["compiled"] == before["compiled"] + 1
    assert len(list(cache.glob("pose-*.so"))) == 1 and not list(cache.glob(".build-*"))  # no temporary left
    assert native.compiled(model.pose).is_a("External")
    assert native.counts["cached"] == before["cached"] + 1
    x = [np.array([0.0, 0.01]), 0.3, np.array([0.1, 0.2, 0.15]), np.array([10.0, -5.0, 1.0])]
    for a, b in zip(f(*x), model.pose(*x)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
@pytest.mark.parametrize("damage", ["garbage", "truncated", "swapped", "no record", "record of another key"])
def test_a_damaged_library_in_the_cache_is_made_again_never_loaded(cache, damage):
    f, other = _tiny(f"tiny_{damage.replace(' ', '_')}"), _tiny("tiny_other")
    cc = native._compiler("cc")
    lib, lib_other = (native.library_path(g, native.source(g), cc) for g in (f, other))
    native.compiled(f), native.compiled(other)
    rec = lib.with_suffix(".sha256")
    if damage == "garbage":
        lib.write_bytes(b"not a library")
    elif damage == "truncated":  # loading this one would die of SIGBUS
        lib.write_bytes(lib.read_bytes()[:3000])
    elif damage == "swapped":  # another function's library and record under this name
        lib.write_bytes(lib_other.read_bytes())
        rec.write_text(lib_other.with_suffix(".sha256").read_text())
    elif damage == "no record":
        rec.unlink()
    else:
        rec.write_text(lib_other.with_suffix(".sha256").read_text())
    compiled_before = native.counts["compiled"]
    g = native.compiled(f)
    assert g.is_a("External") and native.counts["compiled"] == compiled_before + 1
    np.testing.assert_array_equal(np.asarray(g([0.5, 2.0])), np.asarray(f([0.5, 2.0])))
    assert native._cached_bytes(lib) is not None  # whole again, with its record


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_a_loaded_library_does_not_depend_on_the_cache_file(cache):
    f = _tiny("tiny_private")
    g = native.compiled(f)
    lib = native.library_path(f, native.source(f), native._compiler("cc"))
    lib.write_bytes(b"")  # truncated in place while the process runs
    np.testing.assert_array_equal(np.asarray(g.map(4, "thread", 2)(np.ones((2, 4)))),
                                  np.asarray(f.map(4)(np.ones((2, 4)))))


def test_off_or_without_a_compiler_the_function_is_left_as_it_is(cache, monkeypatch):
    _, _, _, model = _setup(41)
    monkeypatch.setenv(native.ENV, "off")
    assert native.compiled(model.pose) is model.pose
    monkeypatch.delenv(native.ENV)
    monkeypatch.setenv("CC", str(cache / "no-such-compiler"))
    failed = native.counts["failed"]
    assert native.compiled(model.pose) is model.pose
    assert native.counts["failed"] == failed + 1 and not list(cache.glob("*.so"))


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_a_compiler_that_fails_leaves_the_function_and_the_cache_clean(cache, monkeypatch):
    _, _, _, model = _setup(41)
    fake = cache.parent / "fake-cc"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && echo fake-cc 1.0 && exit 0\necho broken >&2; exit 1\n')
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))  # answers --version, fails every compilation
    failed = native.counts["failed"]
    assert native.compiled(model.pose) is model.pose
    assert native.counts["failed"] == failed + 1
    assert not list(cache.iterdir())  # its temporary folder removed


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_cache_that_is_a_file_falls_back_to_a_temporary_folder(tmp_path, monkeypatch):
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the folder should be")
    monkeypatch.setenv("PRPR_NLP_CACHE", str(blocker))
    monkeypatch.delenv(native.ENV, raising=False)
    monkeypatch.setattr(native.tempfile, "tempdir", str(tmp_path))  # the fallback, inside the test's folder
    assert native.cache_dir() != blocker
    _, _, _, model = _setup(41)
    assert native.compiled(model.pose).is_a("External")
    assert blocker.read_text() == "a file where the folder should be"


def test_prune_keeps_the_most_recent(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "MAX_LIBRARIES", 2)
    for i in range(4):
        p = tmp_path / f"f{i}.so"
        p.write_bytes(b"x")
        p.with_suffix(".sha256").write_text("k h")
        os.utime(p, (1000 + i, 1000 + i))
    native._prune(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f2.sha256", "f2.so", "f3.sha256", "f3.so"]


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_step2_compiles_only_once_its_passes_cover_enough_poses(cache):
    sc, tr, F, model = _setup(41)
    s = Step2(model, ("11",), ppmp.step_settings(sc), compile_after=100)
    never = Step2(model, ("11",), ppmp.step_settings(sc), compile_after=None)
    never.run_many(tr, F, np.full((10, 3), 0.2))
    assert not never.step.is_a("External")
    first = s.run(tr, F, (0.2, 0.2, 0.2))
    assert not s.step.is_a("External")  # 41 poses
    s.run_many(tr, F, [(0.2, 0.2, 0.2), (0.1, 0.2, 0.25)])  # 123 in all: compiled now, and used
    assert s.step.is_a("External")
    for x, y in zip(first, s.run(tr, F, (0.2, 0.2, 0.2))):
        np.testing.assert_array_equal(x, y)


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
@pytest.mark.parametrize("kind", ["link", "world-writable", "group-writable"])
def test_a_cache_folder_others_could_write_is_never_used(tmp_path, monkeypatch, kind):
    """A library there is loaded and run: one planted by another user, with a record to match, must not be."""
    shared = tmp_path / "shared"
    shared.mkdir()
    if kind == "link":
        given = tmp_path / "link"
        given.symlink_to(shared)
    else:
        given = shared
        shared.chmod(0o777 if kind == "world-writable" else 0o770)
    monkeypatch.setenv("PRPR_NLP_CACHE", str(given))
    monkeypatch.delenv(native.ENV, raising=False)
    fallback = tmp_path / "tmp"
    fallback.mkdir()
    monkeypatch.setattr(native.tempfile, "tempdir", str(fallback))
    assert native.cache_dir() == fallback / f"prpr_nlp-{os.getuid()}"
    assert native.compiled(_tiny(f"tiny_{kind.replace('-', '_')}")).is_a("External")
    assert not list(shared.iterdir())  # nothing written where others could
    (fallback / f"prpr_nlp-{os.getuid()}").chmod(0o777)  # the fallback no better: nothing is compiled
    f = _tiny("tiny_nowhere")
    assert native.cache_dir() is None and native.compiled(f) is f


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_libraries_are_the_users_alone_and_leftovers_are_pruned(cache):
    stale = cache / ".build-abandoned"
    stale.mkdir()
    (stale / "f.c").write_text("int x;")
    old = time.time() - 2 * native.COMPILE_TIMEOUT_S
    os.utime(stale, (old, old))
    fresh = cache / ".build-running"  # another process compiling now
    fresh.mkdir()
    native.compiled(_tiny("tiny_modes"))
    libs = list(cache.glob("tiny_modes-*"))
    assert len(libs) == 2 and all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in libs)
    assert not stale.exists() and fresh.exists()
    assert not list(cache.glob(".load-*"))  # the private copy removed once loaded
