"""Long kernels in a thread (symctl.background): Ctrl-C is answered at once,
and the compiled solver kernels stop when asked.

The command-line half (a 20 s solve interrupted: exit 130 within seconds)
is in tests/test_cli.py; on a local cluster in tests/test_distributed.py.
"""

from __future__ import annotations

import _thread
import threading
import time

import numpy as np
import pytest

from symctl import background, safety, solver
from symctl.abstraction import build_abstraction
from symctl.sets import region_mask
from symctl.solver import BoxArrays
from symctl.spec import load_spec


def test_an_interrupt_reaches_the_caller_while_the_kernel_runs():
    prog = background.progress_array()
    stopped = threading.Event()

    def kernel():  # stands in for a compiled kernel that releases the GIL
        t_end = time.monotonic() + 30
        while prog[1] == 0 and time.monotonic() < t_end:
            prog[0] += 1
            time.sleep(0.001)
        stopped.set()
        return "partial"

    timer = threading.Timer(0.3, _thread.interrupt_main)
    t0 = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        background.run_kernel(kernel, prog)
    assert time.monotonic() - t0 < 5  # (the kernel alone runs for 30 s)
    assert prog[1] == 1 and stopped.wait(5)


def test_results_and_errors_of_the_kernel_come_back():
    seen = []
    got = background.run_kernel(lambda: 42, background.progress_array(), 7,
                                lambda d, t: seen.append((d, t)))
    assert got == 42 and seen[-1] == (7, 7)

    def bad():
        raise ValueError("inside the kernel")

    with pytest.raises(ValueError, match="inside the kernel"):
        background.run_kernel(bad)


def _stopped(monkeypatch, module):
    """The module's kernels get progress arrays that ask them to stop;
    returns the list of the arrays handed out (``[done, stop]`` each)."""
    made = []

    def progress_array():
        a = np.array([0, 1], dtype=np.int64)
        made.append(a)
        return a

    monkeypatch.setattr(module, "progress_array", progress_array)
    return made


@pytest.mark.parametrize("engine", ["auto", "legacy"])
def test_the_reach_avoid_kernels_stop_when_asked(monkeypatch, engine):
    # asked to stop before they begin, they stop at their first progress
    # report (after one batch of 1,024 cells) instead of solving all; what
    # they had finalized by then is final (the full solve's values)
    spec = load_spec("specs/tiny/demo.yaml")
    ab = build_abstraction(spec)
    arr = BoxArrays.from_abstraction(ab)
    target = region_mask(ab.grid, spec.targets, inner=True)
    obstacle = region_mask(ab.grid, spec.obstacles, inner=False)
    full = solver.solve(arr, target, obstacle, engine=engine)
    n_full = int(np.isfinite(full.value).sum())
    assert n_full > 10_000 + int(target.sum())
    made = _stopped(monkeypatch, solver)
    try:
        part = solver.solve(arr, target, obstacle, engine=engine)
    except RuntimeError:  # (the input rule may find a value without its input)
        part = None
    assert made and all(0 < a[0] <= 2 * 1024 for a in made), [a.tolist() for a in made]
    if part is not None:
        fin = np.isfinite(part.value)
        assert fin.sum() < n_full
        np.testing.assert_array_equal(part.value[fin], full.value[fin])


def test_the_safety_kernels_stop_when_asked(monkeypatch):
    # a removal stopped at its first progress report leaves a superset of the
    # greatest fixpoint (SCOTS's converter), strictly larger
    spec = load_spec("specs/scots/dcdc.yaml")
    ab = build_abstraction(spec)
    arr = BoxArrays.from_abstraction(ab)
    safe = region_mask(ab.grid, spec.safe, inner=True)
    full = safety.solve_safety(arr, safe)
    made = _stopped(monkeypatch, safety)
    part = safety.solve_safety(arr, safe)
    assert made and all(0 < a[0] <= 2 * 1024 for a in made), [a.tolist() for a in made]
    assert (part.winning >= full.winning).all()
    assert part.winning.sum() > full.winning.sum()
