"""Safety games solved in blocks (symctl.blocks_safety), run in this process.

Oracle: the in-process safety solver (tests/test_safety.py checks it
against a greatest-fixpoint oracle written from the definition): the same
winning set and the same permissive input sets, the (N, nu) matrix bit for
bit, and the same controller file; ``symctl verify``'s independent checker
accepts the block result.  Random ODE and finite safety specs, block counts
1..8, periodic dimensions, obstacles on block borders.
"""

from __future__ import annotations

import os
import re
import tempfile

import h5py
import numpy as np
import pytest
from conftest import planned, prop_settings
from hypothesis import given
from hypothesis import strategies as st
from test_blocks import finite_specs

import symctl.safety as SF
from symctl import artifact
from symctl import blocks as BL
from symctl import blocks_safety as BS
from symctl.spec import load_spec
from symctl.synthesis import synthesize
from symctl.verification import verify


def file_datasets(path):
    """Every dataset of a controller file: {name: ndarray}."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset)
                     else None)
    return out


def check_against_inprocess(spec, n_blocks):
    art, srep = synthesize(spec)
    plan = BL.plan_blocks(spec, n_blocks)
    ex = BL.LocalExecutor()
    sts, infos, rep = BS.run_rounds(spec.text, plan, ex)
    allowed, safe, obs = BS.gather_controller(plan, sts, ex)
    # the permissive sets bit for bit, hence the winning set
    assert allowed.shape == art.controller.allowed.shape
    assert np.array_equal(allowed, art.controller.allowed)
    assert np.array_equal(allowed.any(axis=1), art.controller.winning)
    assert np.array_equal(safe, art.safe) and np.array_equal(obs, art.obstacle)
    assert rep.transitions == srep.transitions
    with tempfile.TemporaryDirectory() as tmp:
        out, ref = os.path.join(tmp, "blocks.h5"), os.path.join(tmp, "ref.h5")
        summ = BL.write_blocks(out, spec, plan, sts, ex, infos=infos)
        artifact.save(ref, art)
        got, want = file_datasets(out), file_datasets(ref)
        assert sorted(got) == sorted(want)
        for k in want:
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
        a = artifact.load(out)
        assert a.safety and np.array_equal(a.controller.allowed, art.controller.allowed)
        assert verify(a).ok
    assert summ["winning_cells"] == srep.winning_cells
    assert summ["allowed_pairs"] == srep.allowed_pairs and summ["safe_cells"] == srep.safe_cells
    return rep


# ------------------------------------------------------------------ random specs
@st.composite
def ode_safety_specs(draw):
    """Random small ODE safety games: one input per dimension (moves of
    about one cell, or rest), couplings, a disturbance, a safe box that
    mostly covers the domain (with a condition), obstacles whose faces lie
    on the middle index, where the cuts fall."""
    d = draw(st.integers(1, 3))
    counts = [draw(st.integers(2, 9)) for _ in range(d)]
    periodic = [draw(st.booleans()) for _ in range(d)]
    states, inputs, dyn, gb, safe = [], [], [], [], []
    for i in range(d):
        p = ", periodic: true" if periodic[i] else ""
        states.append(f"  - {{name: x{i}, lower: 0, upper: {counts[i]}, cells: {counts[i]}{p}}}")
        vals = draw(st.lists(st.sampled_from([-1, 0, 1, 0.5]), min_size=1, max_size=4,
                             unique=True))
        inputs.append(f"  - {{name: v{i}, values: [{', '.join(map(str, vals))}]}}")
        j = (i + 1) % d
        c = draw(st.sampled_from([0, 0, 0, 0.1, -0.2])) if d > 1 else 0
        dyn.append(f"  x{i}: v{i}" + (f" + {c} * x{j}" if c else ""))
        if c:
            gb.append(f"  x{i}: {{x{j}: {abs(c)}}}")
        a = draw(st.sampled_from([0, 0, 0, 0, 0.5, 1]))
        b = draw(st.sampled_from([counts[i]] * 4 + [counts[i] - 0.5, counts[i] - 1]))
        safe.append(f"x{i}: [{min(a, b)}, {max(a, b)}]")
    if draw(st.integers(0, 3)) == 0:
        safe.append(f'where: "x0 >= {counts[0] / 4:g}"')
    obs = []
    for _ in range(draw(st.sampled_from([0, 0, 1, 2]))):
        box = []
        for i in range(d):
            m = counts[i] // 2
            a = draw(st.sampled_from([m - 1, m, m - 0.5]))
            box.append(f"x{i}: [{a}, {a + draw(st.sampled_from([0, 0.5, 1]))}]")
        obs.append("  - {" + ", ".join(box) + "}")
    w = draw(st.sampled_from([0, 0, 0, 0.05]))
    z = draw(st.sampled_from([0, 0, 0, 0.02]))
    text = "\n".join([
        "symctl: 1", "name: random-safety", "objective: safety", "states:", *states,
        "inputs:", *inputs, "sampling_time: 1", "integration: {substeps: 2}", "dynamics:", *dyn,
        "disturbance: {" + ", ".join(f"x{i}: {w}" for i in range(d)) + "}",
        *([f"measurement_error: {{x0: {z}}}"] if z else []),
        "growth_bound:" + ("" if gb else " {}"), *gb,
        "safe:", "  - {" + ", ".join(safe) + "}",
        *(["obstacles:", *obs] if obs else []), ""])
    return text, draw(st.integers(1, 8))


@pytest.mark.property
@prop_settings(60)
@given(ode_safety_specs())
def test_random_ode_safety_specs_equal_inprocess(case):
    spec, plan = planned(case)
    check_against_inprocess(spec, plan.n_blocks)


@pytest.mark.property
@prop_settings(40)
@given(ode_safety_specs(), st.sampled_from(["corners", "explicit", "factored"]))
def test_both_predecessor_enumerations(case, engine):
    # the blocks enumerate predecessors as the in-process solver chooses
    # (explicit lists where every cell is its own class, the factored index
    # of the window otherwise); forced either way, the same controller
    spec, plan = planned(case)
    SF.ENGINE = engine
    try:
        check_against_inprocess(spec, plan.n_blocks)
    finally:
        SF.ENGINE = None


@st.composite
def finite_safety_specs(draw):
    text, nb = draw(finite_specs())
    n = int(re.search(r"states: (\d+)", text).group(1))
    safe = sorted(set(draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=n))))
    text = re.sub(r"targets: \[.*\]", f"safe: [{', '.join(map(str, safe))}]", text)
    text = re.sub(r"cost:\n(  .*\n)*", "", text)
    return text.replace("kind: finite\n", "kind: finite\nobjective: safety\n"), nb


@pytest.mark.property
@prop_settings(80)
@given(finite_safety_specs())
def test_random_finite_safety_specs_equal_inprocess(case):
    text, nb = case
    check_against_inprocess(load_spec(text), nb)


# ------------------------------------------------------------------ fixed cases
def test_dcdc_small_all_block_counts():
    spec = load_spec("specs/tiny/dcdc-small.yaml")
    for nb in (1, 2, 3, 8):
        rep = check_against_inprocess(spec, nb)
        assert rep.blocks == nb
        if nb > 1:
            # removals cross the cuts: more than one round, cells exchanged
            assert rep.rounds > 1 and rep.cells_exchanged > 0


def test_api_blocks_with_a_cut(tmp_path):
    # symctl.synthesize(..., blocks=, cut=): the file read back is the
    # in-process permissive controller; the summary reports the safety game
    import symctl

    art, srep = synthesize(load_spec("specs/tiny/dcdc-small.yaml"))
    ctrl = symctl.synthesize("specs/tiny/dcdc-small.yaml", tmp_path / "c.h5", blocks=4,
                             cut="x1:2,x2:2")
    d = dict(ctrl.synthesis_report)
    assert d["distributed"]["cut"] == "x1:2,x2:2" and d["objective"] == "safety"
    assert d["allowed_pairs"] == srep.allowed_pairs and d["safe_cells"] == srep.safe_cells
    assert np.array_equal(ctrl.allowed, art.controller.allowed)
    assert np.array_equal(ctrl.safe, art.safe)


def test_finite_safety_game_in_blocks_through_the_api(tmp_path):
    # a cycle 0 -> 1 -> ... -> 5 -> 0 (input 0) with self-loops (input 1),
    # the unsafe state 4 on it, and 6 <-> 7 (input 0; 7 -> 4 under input 1),
    # cut into ranges of states that split the cycle
    text = "\n".join(["symctl: 1", "name: chain", "kind: finite", "objective: safety",
                      "states: 8", "inputs: 2", "transitions:",
                      *[f"  {x}: {{0: [{(x + 1) % 6}], 1: [{x}]}}" for x in range(6)],
                      "  6: {0: [7]}", "  7: {0: [6], 1: [4]}", "safe: [0, 1, 2, 3, 5, 6, 7]", ""])
    import symctl

    spec = load_spec(text)
    art, _ = synthesize(spec)
    for nb in (1, 2, 3, 4, 8):
        ctrl = symctl.synthesize(spec, tmp_path / f"f{nb}.h5", blocks=nb)
        assert np.array_equal(ctrl.allowed, art.controller.allowed), nb
    # (by hand) every safe state of the cycle keeps its self-loop and its
    # step along the cycle, but 3 (its step enters 4); 6 <-> 7 under input 0
    want = np.zeros((8, 2), dtype=bool)
    want[[0, 1, 2, 3, 5], 1] = True
    want[[0, 1, 2, 5, 6, 7], 0] = True
    assert np.array_equal(art.controller.allowed, want)


def test_removals_travel_back_through_every_block():
    # a chain x -> x + 1 ending in the unsafe state 11, a self-loop only at 0:
    # every state but 0 is lost, the removals crossing every cut in turn
    text = "\n".join(["symctl: 1", "name: chain", "kind: finite", "objective: safety",
                      "states: 12", "inputs: 2", "transitions:", "  0: {0: [1], 1: [0]}",
                      *[f"  {x}: {{0: [{x + 1}]}}" for x in range(1, 11)], "  11:",
                      "safe: [" + ", ".join(map(str, range(11))) + "]", ""])
    spec = load_spec(text)
    for nb in (1, 2, 4, 6):
        rep = check_against_inprocess(spec, nb)
        assert rep.rounds == nb  # the last round sends nothing
    art, _ = synthesize(spec)
    assert np.flatnonzero(art.controller.winning).tolist() == [0]
