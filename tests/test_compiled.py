"""The ahead-of-time compiled kernels (symctl.kernels.compiled): their
dispatch key is numba's, a stale build is never used, the policy, and a
whole command on them (the solvers' oracle tests run with both backends:
tests/test_solver.py, tests/test_safety.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import ROOT, kernel_backend, prop_settings, require_aot
from symctl.kernels import compiled

DTYPES = ["int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
          "float32", "float64", "bool"]


@st.composite
def arrays(draw):
    dt = np.dtype(draw(st.sampled_from(DTYPES)))
    shape = tuple(draw(st.lists(st.integers(1, 4), min_size=1, max_size=3)))
    a = np.zeros(shape, dtype=dt)
    how = draw(st.sampled_from(["c", "t", "step", "ro"]))
    if how == "t":
        a = a.T
    elif how == "step":
        a = a[tuple(slice(None, None, 2) for _ in shape)]
    elif how == "ro":
        a.setflags(write=False)
    return a


LEAVES = st.one_of(arrays(), st.integers(-2**62, 2**62), st.floats(allow_nan=False),
                   st.booleans(), st.sampled_from([np.int32(3), np.uint8(1), np.float64(2.5),
                                                   np.int64(-1), np.bool_(True)]))


@pytest.mark.property
@prop_settings(300)
@given(st.recursive(LEAVES, lambda inner: st.lists(inner, max_size=5).map(tuple), max_leaves=12))
def test_dispatch_key_is_numbas_type(a):
    """The key computed without numba equals the builder's key of
    numba.typeof(a), for arrays, scalars and (nested) tuples of them such
    as the kernels' system tuple: a compiled kernel runs only on the
    argument types it was compiled for."""
    import numba

    from symctl.kernels.aot_build import _key

    assert compiled.arg_key(a) == _key(numba.typeof(a))


def test_stale_or_foreign_builds_are_not_used(monkeypatch):
    require_aot()
    saved = compiled._state.pop("loaded")
    try:
        monkeypatch.setattr(compiled, "source_hash", lambda: "0" * 64)
        assert compiled.status() == (False, "stale: the kernel sources changed since it was built")
        assert not compiled.allowed()
        compiled._state.pop("loaded")
        monkeypatch.undo()
        monkeypatch.setattr(compiled, "cpu_tag", lambda: "other")
        assert compiled.status() == (False, "built on another CPU")
        # a namespace without a usable build is numba's module itself
        from symctl.kernels import boxsolve

        assert compiled.kernels("boxsolve") is boxsolve
    finally:
        compiled._state["loaded"] = saved


def test_policy(monkeypatch):
    require_aot()
    assert compiled.releases_gil(), "make install builds kernels that release the GIL"
    import types

    fake = types.SimpleNamespace(get_worker=lambda: object())

    def no_worker():
        raise ValueError("No worker found")

    for nogil in (True, False):
        monkeypatch.setitem(compiled._state, "nogil", nogil)
        assert compiled.releases_gil() == nogil
        assert compiled.allowed(10**9, progress=False)
        assert compiled.allowed(compiled.PROGRESS_PAIRS, progress=True)
        # a large problem with a progress bar, a task of a Dask worker: the
        # compiled kernels only when they release the GIL
        assert compiled.allowed(compiled.PROGRESS_PAIRS + 1, progress=True) == nogil
        with compiled.disabled():
            assert not compiled.allowed()
        monkeypatch.setenv("SYMCTL_AOT", "0")
        assert not compiled.allowed()
        monkeypatch.delenv("SYMCTL_AOT")
        with monkeypatch.context() as m:
            m.setitem(sys.modules, "distributed", fake)  # inside a worker's task
            fake.get_worker = lambda: object()
            assert compiled.allowed() == nogil
            fake.get_worker = no_worker  # a client, or no task: allowed
            assert compiled.allowed()


def test_compiled_kernels_release_the_gil():
    """A compiled solve runs while another thread keeps running Python code
    (what a progress bar and a Dask worker's event loop need): the thread
    counts on during the kernel, as it does beside numba's ``nogil``
    kernels."""
    import threading
    import time

    from symctl.solver import BoxArrays, solve
    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    require_aot()
    art, _ = synthesize(load_spec(str(ROOT / "specs" / "tiny" / "vehicle-reduced.yaml")))
    arr = BoxArrays.from_abstraction(art.abstraction)
    target, obstacle = art.target, art.obstacle
    ticks, running = [], [True]

    def count():
        while running[0]:
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    before = compiled.CALLS["aot"]
    th = threading.Thread(target=count)
    th.start()
    t0 = time.perf_counter()
    try:
        solve(arr, target, obstacle)
    finally:
        t1 = time.perf_counter()
        running[0] = False
        th.join()
    assert compiled.CALLS["aot"] > before, "the solve did not run the compiled kernels"
    during = [t for t in ticks if t0 < t < t1]
    # the solve takes over a second here, most of it in one kernel
    # (dijkstra_box): one that held the GIL would leave the thread no tick
    # until it returns (a thread waiting for the GIL cannot take it from
    # compiled code), a gap of most of the solve; beside one that releases
    # it the thread ticks about every millisecond (less often on a loaded
    # machine, never 0.4 of a second apart)
    assert t1 - t0 > 0.8
    gap = float(np.diff([t0, *during, t1]).max())
    assert gap < 0.4 * (t1 - t0), (gap, t1 - t0, len(during))


def test_a_kernel_falls_back_for_other_argument_types():
    """An argument type the build did not see (here: a strided array) runs
    numba's kernel, with the same result."""
    with kernel_backend("aot"):
        KS = compiled.kernels("boxsolve")
        from symctl.kernels import boxsolve

        # a function that is not exported is numba's own (a plain attribute)
        assert "init_counters" not in compiled.EXPORTS["boxsolve"]
        assert KS.init_counters is boxsolve.init_counters
        # box_tables on a strided argument: numba's dispatcher
        args = [np.array([3, 3]), np.zeros(2, np.uint8), np.ones(2, np.uint8),
                np.zeros((1, 2), np.int64), np.zeros((1, 1, 2), np.int32),
                np.ones((1, 1, 2), np.int32), np.ones((1, 1), np.uint8)]
        a = KS.box_tables(*args)
        args[3] = np.zeros((1, 4), np.int64)[:, ::2]
        before = compiled.CALLS["jit"]
        b = KS.box_tables(*args)
        assert compiled.CALLS["jit"] == before + 1
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")


def _synth(spec, out, **env):
    return subprocess.run([SYMCTL, "synthesize", spec, "-o", str(out), "-q"], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, **env), timeout=300)


@pytest.mark.cli
@pytest.mark.parametrize("spec", ["specs/tiny/demo.yaml", "specs/tiny/dcdc-small.yaml"])
def test_a_synthesis_without_numba_writes_the_same_file(spec, tmp_path):
    """A whole `symctl synthesize` on the compiled kernels never imports
    numba and writes the same controller as numba's kernels."""
    require_aot()
    # (a normal exit: os._exit would drop the C-level buffer of the report)
    r = _synth(spec, tmp_path / "a.h5", PYTHONPROFILEIMPORTTIME="1", SYMCTL_NORMAL_EXIT="1")
    assert r.returncode == 0, r.stderr
    mods = {ln.split("|")[-1].strip().split(".")[0] for ln in r.stderr.splitlines()
            if ln.startswith("import time:") and "|" in ln}
    assert "numpy" in mods and "numba" not in mods and "llvmlite" not in mods
    r = _synth(spec, tmp_path / "j.h5", SYMCTL_AOT="0", PYTHONPROFILEIMPORTTIME="1",
               SYMCTL_NORMAL_EXIT="1")
    assert r.returncode == 0, r.stderr
    assert "numba" in r.stderr
    with h5py.File(tmp_path / "a.h5") as fa, h5py.File(tmp_path / "j.h5") as fj:
        names = []
        fa["controller"].visit(names.append)
        assert names
        for k in names:
            if isinstance(fa["controller"][k], h5py.Dataset):
                np.testing.assert_array_equal(fa["controller"][k][()], fj["controller"][k][()])


def test_install_renames_module_then_index_and_drops_older_modules(tmp_path, monkeypatch):
    """The builder's last step: the new module and its index by rename, the
    modules of older builds removed, no temporary file left."""
    import json
    import sysconfig

    from symctl.kernels import aot_build

    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    monkeypatch.setattr(compiled, "HERE", str(tmp_path))
    monkeypatch.setattr(compiled, "INDEX", str(tmp_path / "_aot.json"))
    (tmp_path / f"_aot_old{suffix}").write_bytes(b"old")
    (tmp_path / "other.py").write_text("# not a module of a build")
    built = tmp_path / "build-out"
    built.write_bytes(b"new module")
    aot_build._install(str(built), f"_aot_new{suffix}", {"module": "_aot_new", "exports": []})
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["_aot.json", f"_aot_new{suffix}", "build-out", "other.py"])
    assert (tmp_path / f"_aot_new{suffix}").read_bytes() == b"new module"
    assert json.loads((tmp_path / "_aot.json").read_text())["module"] == "_aot_new"


@pytest.mark.filterwarnings("ignore:The 'pycc' module is pending deprecation")
def test_a_failed_build_changes_nothing(monkeypatch, capsys):
    """A build whose compiler fails (no C compiler) says why, returns 0 and
    leaves the installed build as it was."""
    require_aot()
    from numba.pycc import CC

    from symctl.kernels import aot_build

    before = sorted(os.listdir(compiled.HERE))
    with open(compiled.INDEX) as f:
        index = f.read()

    def fail(self):
        raise OSError("no C compiler (test)")

    monkeypatch.setattr(CC, "compile", fail)
    assert aot_build.build() == 0
    assert "not built (OSError: no C compiler (test))" in capsys.readouterr().err
    assert sorted(os.listdir(compiled.HERE)) == before
    with open(compiled.INDEX) as f:
        assert f.read() == index
