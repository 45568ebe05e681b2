"""symctl.warmup: after warm(), real work compiles and loads no kernel.

Each check runs in a fresh interpreter, so that nothing loaded by other
tests hides a specialization the warm-up misses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import require_aot

ROOT = Path(__file__).resolve().parent.parent

# Real work on problems the warm-up does not know: other grids, input counts,
# dimensions (the 4-D vehicle with a dependent heading and speed), finite
# systems, every insertion engine, simulation with injections, verify.
WORKLOAD = textwrap.dedent("""
    import copy, json, sys
    from symctl import warmup as W, insertion as I
    from symctl.simulation import Injection, simulate, winning_starts
    from symctl.spec import Box, load_spec
    from symctl.synthesis import synthesize

    groups = json.loads(sys.argv[1])
    W.warm(groups)
    before = W.signatures()
    uav_spec = load_spec("specs/tiny/uav-small.yaml")
    uav, _ = synthesize(uav_spec)
    veh, _ = synthesize(load_spec("specs/tiny/vehicle-small.yaml"))
    fig3, _ = synthesize(load_spec("specs/fig3.yaml"))
    lo, hi = veh.grid.lower, veh.grid.upper
    veh_box = ((lo[0] + 0.3 * (hi[0] - lo[0]), lo[0] + 0.5 * (hi[0] - lo[0])),)
    boxes = {"uav": Box(((0.5, 0.9), (0.5, 0.9), (0.3, 0.7))),
             "veh": Box(veh_box + tuple(zip(lo[1:], hi[1:])))}
    for name, art in (("uav", uav), ("veh", veh)):
        H = I.obstacle_cells(art, [boxes[name]])
        for engine in (None, "pred", "table", "rows"):
            I.ENGINE = engine
            I.insert(copy.deepcopy(art), H, "stopgap")
        I.ENGINE = None
        I.insert(copy.deepcopy(art), H, "stopgap", evaluate=True)
        I.insert(copy.deepcopy(art), H, "optimal")
    for mode in ("stopgap", "optimal"):
        simulate(copy.deepcopy(uav), uav_spec, winning_starts(uav, 3, seed=1), steps=20, seed=1,
                 injections=[Injection(step=2, boxes=(boxes["uav"],), mode=mode)])
    I.insert(copy.deepcopy(fig3), I.obstacle_cells(fig3, states=["6"]), "stopgap")
    I.insert(copy.deepcopy(fig3), I.obstacle_cells(fig3, states=["6"]), "optimal")
    # safety games: explicit predecessor lists (dcdc: f reads every state),
    # the factored index (f does not read the position), finite
    extra = json.loads(sys.argv[2])
    dc_spec = load_spec("specs/tiny/dcdc-small.yaml")
    dc, _ = synthesize(dc_spec)
    vsafe, _ = synthesize(load_spec(extra["factored"]))
    fsafe, _ = synthesize(load_spec(extra["finite"]))
    assert dc.controller.winning.any() and vsafe.controller.winning.any()
    dc_box = Box(((1.3, 1.35), (5.6, 5.65)))
    for art, H in ((dc, I.obstacle_cells(dc, [dc_box])),
                   (vsafe, I.obstacle_cells(vsafe, [Box(((1.0, 1.5), (-9, 9)))])),
                   (fsafe, I.obstacle_cells(fsafe, states=["1"]))):
        for mode in ("stopgap", "optimal"):
            I.insert(copy.deepcopy(art), H, mode)
    simulate(copy.deepcopy(dc), dc_spec, winning_starts(dc, 3, seed=1), steps=10, seed=1,
             injections=[Injection(step=2, boxes=(dc_box,))])
    # the independent check with its kernels, on every kind of controller
    from symctl.verification import verify
    for art in (uav, veh, fig3, dc, vsafe, fsafe):
        assert verify(art, engine="kernel").ok
    # block-wise syntheses in this process (what a worker runs): reach-avoid
    # on a grid and a finite system, safety games on a grid and a finite one
    import os, tempfile
    from symctl import distributed as SD
    tmp = tempfile.mkdtemp()
    for path in ("specs/tiny/uav-small.yaml", "specs/fig3.yaml", "specs/tiny/dcdc-small.yaml",
                 extra["finite"]):
        SD.synthesize_blocks(load_spec(path), None, os.path.join(tmp, "b.h5"), n_blocks=2)
    after = W.signatures()
    print(json.dumps({"new": {k: [str(s) for s in v if s not in before[k]]
                              for k, v in after.items() if v != before[k]},
                      "loaded": sum(len(v) > 0 for v in before.values())}))
""")


# A safety game whose f does not read the position (the factored index), and
# a finite one.
SAFETY_SPECS = {
    "factored": textwrap.dedent("""\
        symctl: 1
        name: w-factored
        objective: safety
        states:
          - {name: p, lower: 0, upper: 4, cells: 16}
          - {name: th, lower: -pi, upper: pi, cells: 8, periodic: true}
        inputs:
          - {name: v, values: [-1, 0, 1]}
          - {name: w, values: [-1, 1]}
        sampling_time: 0.5
        dynamics: {p: v * (1 + 0.1 * cos(th)), th: w}
        disturbance: {p: 0.01}
        growth_bound: {p: {th: 0.1 * abs(v)}}
        safe: [{p: [0.3, 3.7]}]
        """),
    "finite": textwrap.dedent("""\
        symctl: 1
        name: w-finite
        kind: finite
        objective: safety
        states: 3
        inputs: 2
        transitions: {0: {0: [1], 1: [2]}, 1: {0: [0]}}
        safe: [0, 1]
        """),
}


def _workload(groups, aot=False):
    # numba's kernels, whose loading the warm-up is about (aot: the
    # ahead-of-time compiled ones, which need no warm-up)
    r = subprocess.run([sys.executable, "-c", WORKLOAD, json.dumps(groups),
                        json.dumps(SAFETY_SPECS)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, SYMCTL_AOT="1" if aot else "0"))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.slow
def test_the_compiled_kernels_run_everything_without_a_warm_up():
    """With the ahead-of-time compiled kernels, the same workload without any
    warm-up loads no numba kernel at all (so warmup.prepare warms nothing
    for the groups they cover): every call of it has a compiled version for
    its argument types."""
    require_aot()
    from symctl import warmup as W

    assert set(W.COMPILED_GROUPS) == set(W.GROUPS)
    res = _workload([], aot=True)
    assert res["new"] == {}, f"numba kernels loaded beside the compiled ones: {res['new']}"


@pytest.mark.slow
def test_no_kernel_loaded_after_warm_up():
    res = _workload(None)
    assert res["new"] == {}, f"kernels compiled or loaded after the warm-up: {res['new']}"


@pytest.mark.slow
def test_the_check_sees_a_missing_group():
    # the same workload after warming only the solver loads the insertion
    # and the verify kernels: the check above can fail
    res = _workload(["solver"])
    assert any(k.startswith(("symctl.kernels.insertion.", "symctl.rowsets.")) for k in res["new"])
    assert any(k.startswith("symctl.kernels.verify.") for k in res["new"])


def test_dispatchers_found():
    # oracle: the functions decorated with @njit in the kernel modules' source
    import re

    from symctl import warmup

    expected = set()
    for mod in warmup.KERNEL_MODULES:
        path = ROOT / (mod.replace(".", "/") + ".py")
        for name in re.findall(r"^@njit[^\n]*\ndef (\w+)", path.read_text(), flags=re.M):
            expected.add(f"{mod}.{name}")
    assert len(expected) > 20
    assert set(warmup.dispatchers()) == expected
    # every module with kernels is listed
    with_kernels = {str(p.relative_to(ROOT).with_suffix("")).replace("/", ".")
                    for p in (ROOT / "symctl").rglob("*.py")
                    if re.search(r"^@(njit|numba\.njit|jit)\b", p.read_text(), flags=re.M)}
    assert with_kernels <= set(warmup.KERNEL_MODULES)


def test_unknown_group():
    from symctl import warmup
    from symctl.errors import InputError

    with pytest.raises(InputError, match="unknown warm-up group.*'nope'.*solver"):
        warmup.warm(["nope"])


@pytest.mark.cli
def test_module_entry_point():
    r = subprocess.run([sys.executable, "-m", "symctl.warmup", "insertion"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert lines[0].startswith("symctl warm-up: insertion: ") and lines[-1].startswith(
        "symctl warm-up: done")
    r = subprocess.run([sys.executable, "-m", "symctl.warmup", "bogus"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "unknown warm-up group" in r.stderr


@pytest.mark.cli
def test_module_entry_point_skip():
    # `make demo` warms every group but the block kernels (--skip blocks);
    # what is skipped is not warmed, an unknown group is an error
    r = subprocess.run([sys.executable, "-m", "symctl.warmup", "simulation", "insertion",
                        "--skip", "insertion"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    groups = [ln.split(":")[1].strip() for ln in r.stderr.splitlines()
              if not ln.startswith("symctl warm-up: done")]
    assert groups == ["simulation"]
    for args in (["--skip", "nope"], ["--skip"]):
        r = subprocess.run([sys.executable, "-m", "symctl.warmup", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
