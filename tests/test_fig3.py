"""Example III.1 (Fig. 3) on specs/fig3.yaml reproduces the paper's narrative."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from symctl import artifact
from symctl.insertion import insert, obstacle_cells
from symctl.spec import load_spec
from symctl.synthesis import synthesize

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")


def succ(spec, x, u):
    p = x * spec.n_inputs + u
    return set(spec.succ[spec.succ_ptr[p]:spec.succ_ptr[p + 1]].tolist())


def closed_loop_reaches(spec, inp, start, goal):
    """Every path of the closed loop from ``start`` ends in ``goal`` (a set):
    the set of states reachable in k steps outside ``goal`` is empty for some
    k <= n (no cycle, no state without a symbol)."""
    front = {start} - goal
    for _ in range(spec.n_states + 1):
        if not front:
            return True
        if any(inp[x] < 0 for x in front):
            return False
        front = {y for x in front for y in succ(spec, x, int(inp[x]))} - goal
    return False


@pytest.fixture(scope="module")
def fig3():
    spec = load_spec(ROOT / "specs" / "fig3.yaml")
    art, _ = synthesize(spec)
    return spec, art


def test_the_spec_agrees_with_the_facts_of_the_text(fig3):
    spec, art = fig3
    assert succ(spec, 10, 0) == {6, 7} and succ(spec, 10, 1) == {5, 6}
    assert succ(spec, 9, 1) == {4}
    pred = lambda y, u: {x for x in range(spec.n_states) if y in succ(spec, x, u)}  # noqa: E731
    assert pred(6, 0) == {9, 10} and pred(6, 1) == {10} and pred(10, 0) == {13, 14}
    assert set(np.flatnonzero(art.target)) == {0, 1, 2, 3}
    inp = art.controller.input
    # mu steers 13 -> 10 -> 6 with input 0, and every state reaches the target
    assert inp[13] == 0 and inp[10] == 0 and inp[9] == 0
    for x in range(spec.n_states):
        assert closed_loop_reaches(spec, inp, x, {0, 1, 2, 3})


def test_insertion_of_state_6_follows_the_narrative(fig3):
    spec, _ = fig3
    art = synthesize(spec)[0]
    old = art.controller.input.copy()
    rep = insert(art, obstacle_cells(art, states=["6"]), "stopgap")
    new = art.controller.input
    assert new[10] == -1                      # 10 is forbidden: 6 is in F(10, 1) too
    assert new[9] == 1                        # 9 switches to input 1 (F(9,1) = {4})
    assert new[13] == 1 and new[14] == 1      # 13 and 14 switch in the next wave
    changed = set(np.flatnonzero(new != old).tolist())
    assert changed == {6, 9, 10, 13, 14}
    assert rep.waves == 2
    assert closed_loop_reaches(spec, new, 13, {0})
    # 13 -> 9 -> 4 -> 0
    path, x = [13], 13
    while x != 0:
        (x,) = succ(spec, x, int(new[x]))
        path.append(x)
    assert path == [13, 9, 4, 0]


@pytest.mark.cli
def test_fig3_through_the_command_line(tmp_path):
    out = tmp_path / "fig3.h5"
    r = subprocess.run([SYMCTL, "synthesize", str(ROOT / "specs" / "fig3.yaml"), "-o", str(out),
                        "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([SYMCTL, "insert-obstacle", str(out), "--state", "6", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["switched"] == 3 and d["newly_forbidden"] == 2 and d["lost_symbol"] == 2
    a = artifact.load(out)
    assert a.controller.input[[9, 10, 13, 14]].tolist() == [1, -1, 1, 1]
    assert subprocess.run([SYMCTL, "verify", str(out), "-q"]).returncode == 0
    shutil.rmtree(tmp_path, ignore_errors=True)
