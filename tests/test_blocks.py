"""Block-decomposed synthesis (symctl.blocks), run in this process.

Oracle: the in-process solver, values bit for bit and inputs cell by cell
(both follow the documented input rule: the smallest input attaining
``min_u g + max V`` over the final values; tests/test_solver.py checks the
in-process solver against a brute-force evaluation of it).  Random ODE and
finite specs, block counts 1..8, periodic dimensions, obstacles on block
borders.
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pytest
from conftest import planned, prop_settings
from hypothesis import example, given
from hypothesis import strategies as st

from symctl import artifact
from symctl import blocks as BL
from symctl.errors import InputError
from symctl.spec import load_spec
from symctl.synthesis import synthesize


# ------------------------------------------------------------------ oracle
def block_solve(spec, n_blocks, cut=None, out=None, schedule=None):
    plan = BL.plan_blocks(spec, n_blocks, cut)
    ex = BL.LocalExecutor()
    sts, infos, rep = BL.run_rounds(spec.text, plan, ex, schedule=schedule)
    if out is not None:
        BL.write_blocks(out, spec, plan, sts, ex, infos=infos)
    return BL.gather_controller(plan, sts, ex) + (rep, plan)


def check_against_inprocess(spec, n_blocks, cut=None, schedule=None):
    art, srep = synthesize(spec)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "blocks.h5")
        V, inp, tgt, obs, rep, plan = block_solve(spec, n_blocks, cut, out=out, schedule=schedule)
        got = artifact.load(out)
    assert plan.n_blocks == n_blocks or spec.kind == "finite"
    np.testing.assert_array_equal(V, art.controller.value)  # bit for bit (inf included)
    assert np.array_equal(tgt, art.target)
    assert np.array_equal(obs, art.obstacle)
    # the in-process solver follows the same input rule (tests/test_solver.py
    # checks it against a brute-force evaluation)
    np.testing.assert_array_equal(inp, art.controller.input)
    assert rep.transitions == srep.transitions
    # the file written from the blocks holds the same controller and tables
    np.testing.assert_array_equal(got.controller.value, art.controller.value)
    np.testing.assert_array_equal(got.controller.input, art.controller.input)
    assert np.array_equal(got.target, art.target) and np.array_equal(got.obstacle, art.obstacle)
    if spec.kind == "ode":
        for k in ("off_lo", "ext", "valid", "cost", "radius", "measurement_error"):
            np.testing.assert_array_equal(getattr(got.abstraction, k),
                                          getattr(art.abstraction, k), err_msg=k)
    return rep


# ------------------------------------------------------------------ random specs
@st.composite
def ode_specs(draw):
    d = draw(st.integers(1, 3))
    counts = [draw(st.integers(2, 7)) for _ in range(d)]
    periodic = [draw(st.booleans()) for _ in range(d)]
    states = []
    for i in range(d):
        p = ", periodic: true" if periodic[i] else ""
        states.append(f"  - {{name: x{i}, lower: 0, upper: {counts[i]}, cells: {counts[i]}{p}}}")
    vals = draw(st.lists(st.sampled_from([-1.5, -1, -0.5, 0, 0.5, 1, 1.5]), min_size=1,
                         max_size=3, unique=True))
    coup = [draw(st.sampled_from([0, 0, 0.2, -0.3])) for _ in range(d)]
    dyn, gb = [], []
    for i in range(d):
        j = (i + 1) % d
        term = f" + {coup[i]} * x{j}" if coup[i] and d > 1 else ""
        scale = draw(st.sampled_from([1, 0.7]))
        dyn.append(f"  x{i}: {scale} * v{term}")
        if coup[i] and d > 1:
            gb.append(f"  x{i}: {{x{j}: {abs(coup[i])}}}")
    w = draw(st.sampled_from([0, 0.05, 0.3]))
    tg = []
    for i in range(d):
        a = draw(st.integers(0, counts[i] - 1))
        b = draw(st.integers(a + 1, counts[i]))
        tg.append(f"x{i}: [{a}, {b}]")
    obs = []
    for _ in range(draw(st.integers(0, 2))):
        box = []
        for i in range(d):
            # faces on the middle index, where cuts fall
            m = counts[i] // 2
            a = draw(st.sampled_from([m - 1, m, m - 0.5]))
            box.append(f"x{i}: [{a}, {a + draw(st.sampled_from([0, 0.5, 1]))}]")
        obs.append("  - {" + ", ".join(box) + "}")
    # conditions on sets (where:), decided per cell by interval arithmetic
    if draw(st.booleans()):
        tg.append(f'where: "x0 + {draw(st.sampled_from([0, 0.5]))} >= {counts[0] / 3:g}"')
    if obs and draw(st.booleans()):
        obs.append('  - {where: "(x0 - %g)**2 <= 0.3"}' % (counts[0] / 2))
    cost = draw(st.sampled_from(["1", "0.5 + v**2", "1 + 0.1 * x0"]))
    if cost == "1 + 0.1 * x0" and periodic[0]:
        cost = "1 + 0.1 * abs(sin(x0))"
    # the growth bound as given, or computed from the dynamics (per input or
    # per class of cells)
    gbl = ["growth_bound:" + ("" if gb else " {}"), *gb]
    how = draw(st.sampled_from(["given", "given", "auto", "auto-per-class"]))
    if how != "given":
        gbl = [f"growth_bound: {how}"]
    z = draw(st.sampled_from([0, 0, 0.1]))
    text = "\n".join([
        "symctl: 1", "name: random", "states:", *states,
        "inputs:", f"  - {{name: v, values: [{', '.join(map(str, vals))}]}}",
        "sampling_time: 1", "integration: {substeps: 2}", "dynamics:", *dyn,
        "disturbance: {" + ", ".join(f"x{i}: {w}" for i in range(d)) + "}",
        *([f"measurement_error: {{x0: {z}}}"] if z else []),
        *gbl,
        "target:", "  - {" + ", ".join(tg) + "}",
        *(["obstacles:", *obs] if obs else []),
        f"cost: {cost}", ""])
    nb = draw(st.integers(1, 8))
    return text, nb


@pytest.mark.property
@prop_settings(60)
@given(ode_specs())
def test_random_ode_specs_equal_inprocess(case):
    spec, plan = planned(case)
    check_against_inprocess(spec, plan.n_blocks)


@pytest.mark.property
@prop_settings(40)
@given(ode_specs(), st.data())
def test_block_pieces_of_any_range_equal_inprocess(case, data):
    # what write_blocks asks each block for: its cells among the global ids
    # a <= id < z (positions, values, inputs, sets), for any range
    spec, plan = planned(case)
    art, _ = synthesize(spec)
    ex = BL.LocalExecutor()
    sts, _, _ = BL.run_rounds(spec.text, plan, ex)
    N = art.n_cells
    a = data.draw(st.integers(0, N - 1))
    z = data.draw(st.integers(a, N))
    seen = np.zeros(z - a, dtype=int)
    for b, s in enumerate(sts):
        v, i, tg, ob = BL.unpack_piece(ex.gather([ex.submit(BL.block_piece, s, a, z)])[0])
        pos = BL.own_positions(ex.gather([ex.submit(BL.block_window, s)])[0], plan, a, z)
        lo, hi = plan.block_range(b)
        gco = np.array(np.unravel_index(np.arange(a, z), plan.counts))
        mine = np.all((gco >= lo[:, None]) & (gco < hi[:, None]), axis=0)
        assert np.array_equal(np.sort(pos), np.flatnonzero(mine))  # exactly its cells
        seen[pos] += 1
        np.testing.assert_array_equal(v, art.controller.value[a + pos])
        np.testing.assert_array_equal(i, art.controller.input[a + pos])
        assert np.array_equal(tg, art.target[a + pos]) and np.array_equal(ob, art.obstacle[a + pos])
        first, last = plan.id_range(b)
        assert np.all((a + pos >= first) & (a + pos <= last))
    assert np.all(seen == 1)  # the blocks partition the range


@st.composite
def finite_specs(draw):
    n = draw(st.integers(1, 16))
    nu = draw(st.integers(1, 3))
    lines = []
    for x in range(n):
        ent = []
        for u in range(nu):
            if draw(st.floats(0, 1)) < 0.2:
                continue
            succ = sorted(set(draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=4))))
            ent.append(f"{u}: [{', '.join(map(str, succ))}]")
        lines.append(f"  {x}: {{{', '.join(ent)}}}" if ent else f"  {x}:")
    costs = []
    for x in range(n):
        ent = [f"{u}: {draw(st.sampled_from([1, 2, 0.5, 7.25]))}" for u in range(nu)
               if draw(st.booleans())]
        if ent:
            costs.append(f"  {x}: {{{', '.join(ent)}}}")
    tg = sorted(set(draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3))))
    ob = sorted(set(draw(st.lists(st.integers(0, n - 1), max_size=2))) - set(tg))
    text = "\n".join(["symctl: 1", "name: rnd", "kind: finite", f"states: {n}", f"inputs: {nu}",
                      "transitions:", *lines, f"targets: [{', '.join(map(str, tg))}]",
                      *([f"obstacles: [{', '.join(map(str, ob))}]"] if ob else []),
                      *(["cost:", *costs] if costs else []), ""])
    return text, draw(st.integers(1, 8))


@pytest.mark.property
@prop_settings(80)
@given(finite_specs())
@example(("symctl: 1\nname: rnd\nkind: finite\nstates: 15\ninputs: 3\ntransitions:\n"
          + "".join(f"  {x}:\n" if x not in (6, 12) else "" for x in range(15))
          + "  6: {1: [3]}\n  12: {2: [6]}\ntargets: [3]\n", 2))  # a halo behind the block
def test_random_finite_specs_equal_inprocess(case):
    text, nb = case
    check_against_inprocess(load_spec(text), nb)


# ------------------------------------------------------------------ fixed cases
def test_demo_all_block_counts():
    spec = load_spec("specs/tiny/demo.yaml")
    for nb in (1, 2, 3, 8):
        rep = check_against_inprocess(spec, nb)
        assert rep.blocks == nb


def test_measurement_error_conditions_and_growth_per_class():
    # sets with conditions and a measurement error (noisy-corridor), and the
    # growth bound computed per class of cells: every block computes the same
    # boxes, radii and cells as the whole grid
    text = open("specs/tiny/noisy-corridor.yaml").read()
    for gb in ("growth_bound: {}", "growth_bound: auto-per-class"):
        spec = load_spec(text.replace("growth_bound: {}", gb))
        for nb in (2, 5):
            check_against_inprocess(spec, nb)


def test_cut_override_and_errors():
    spec = load_spec("specs/tiny/uav-small.yaml")
    plan = BL.plan_blocks(spec, 4, BL.parse_cut("px", spec.state_names))
    assert plan.pieces[0] == 4 and plan.n_blocks == 4
    plan = BL.plan_blocks(spec, 1, BL.parse_cut("px:2,pz:2", spec.state_names))
    assert plan.n_blocks == 4 and plan.describe() == "px:2,pz:2"
    # a block count that was asked for (--blocks) must agree with given pieces
    assert BL.plan_blocks(spec, 4, BL.parse_cut("px:2,pz:2", spec.state_names),
                          exact=True).n_blocks == 4
    with pytest.raises(InputError, match="--blocks 3 disagrees with --cut"):
        BL.plan_blocks(spec, 3, BL.parse_cut("px:2,pz:2", spec.state_names), exact=True)
    with pytest.raises(InputError, match="unknown state 'q'"):
        BL.parse_cut("q", spec.state_names)
    with pytest.raises(InputError, match="cannot cut"):
        BL.plan_blocks(spec, 1024, BL.parse_cut("px", spec.state_names))


def test_heuristic_cuts_where_the_target_extends():
    # the vehicle's target spans every heading and speed: cut those, not x1
    spec = load_spec("specs/tiny/vehicle-reduced.yaml")
    plan = BL.plan_blocks(spec, 4)
    assert set(plan.cut_dims) <= {2, 3}


def test_block_window_reach_covers_every_successor():
    # every successor box of a block's pair lies in the block's window
    spec = load_spec("specs/tiny/bicycle-small.yaml")
    art, _ = synthesize(spec)
    ab = art.abstraction
    g = ab.grid
    plan = BL.plan_blocks(spec, 4)
    for b in range(plan.n_blocks):
        w = BL._box_block(spec, plan, b).window
        lo, hi = plan.block_range(b)
        cells = np.ravel_multi_index(np.meshgrid(*[np.arange(lo[i], hi[i]) for i in range(g.ndim)],
                                                 indexing="ij"), tuple(g.counts)).reshape(-1)
        for x in cells[:: max(1, cells.size // 200)]:
            for u in range(ab.n_inputs):
                blo, ext, ok = ab.successor_box(int(x), u)
                if not ok:
                    continue
                for i in range(g.ndim):
                    idx = np.arange(blo[i], blo[i] + ext[i])
                    if g.periodic[i]:
                        idx = np.mod(idx, g.counts[i])
                    assert (w.dim_index(i, idx, g.counts[i], g.periodic[i]) >= 0).all()


@pytest.mark.property
@prop_settings(60)
@given(ode_specs(), st.sampled_from([1, 5, 40, 1000]), st.sampled_from(["none", "index", "auto"]))
def test_random_ode_specs_any_schedule(case, budget, wait):
    # tiny work budgets: many rounds, blocks far ahead of each other, halo
    # values that arrive late (the late path), waits: the same controller
    spec, plan = planned(case)
    check_against_inprocess(spec, plan.n_blocks, schedule={"budget": budget, "wait": wait})


@pytest.mark.property
@prop_settings(60)
@given(finite_specs(), st.sampled_from([1, 3, 1000]), st.sampled_from(["none", "index", "auto"]))
def test_random_finite_specs_any_schedule(case, budget, wait):
    text, nb = case
    check_against_inprocess(load_spec(text), nb, schedule={"budget": budget, "wait": wait})


def test_late_halo_values_are_exercised():
    # the blocks race (no waits, small budgets): halo values arrive after the
    # block has passed them, and the late path repairs the values
    spec = load_spec("specs/tiny/demo.yaml")
    rep = check_against_inprocess(spec, 4, schedule={"budget": 200, "wait": "none"})
    assert rep.work["late_halo_pops"] > 0 and rep.work["late_pops"] > rep.work["late_halo_pops"]
    assert rep.rounds > 5


def test_late_path_reads_costs_of_every_dimension():
    # the racing blocks above, with a running cost of a dimension the dynamics
    # read (x3: the cell's class) and of one they do not (x1): the late path
    # evaluates pairs of both kinds of cost class (it fails with either part
    # of the packed cost-class table left out)
    with open("specs/tiny/demo.yaml") as f:
        text = f.read()
    spec = load_spec(text + "cost: 1 + 0.1 * x1 + 0.05 * abs(x3)\n")
    rep = check_against_inprocess(spec, 4, schedule={"budget": 200, "wait": "none"})
    assert rep.work["late_halo_pops"] > 0 and rep.work["late_pops"] > rep.work["late_halo_pops"]


def test_waiting_blocks_receive_halo_values_in_order():
    # a pipeline along x1 (every block waits for the lower ones): what a block
    # receives it has not passed yet, so its halo values arrive in order
    spec = load_spec("specs/tiny/demo.yaml")
    rep = check_against_inprocess(spec, 3, BL.parse_cut("x1", spec.state_names),
                                  schedule={"budget": 500, "wait": "index"})
    assert rep.work["halo_pops"] > 0


def test_an_idle_sender_with_values_on_the_way_bounds_the_round():
    # SCOTS's vehicle cut across x1 near the target: the small block runs out
    # of work while the big one still sends it halo values.  The idle block
    # pops next from those values, so the big block must not pop past them
    # as if its sender had finished (the rounds then redo the work the
    # returning values lower).  Oracle for the work: a schedule of small
    # fixed budgets, which never runs far ahead (budgets that grow fourfold
    # each round, as on a fast machine, reach the same work within 15 %;
    # treating the idle sender as finished took 39 % more).
    import math

    from symctl.grid import Grid

    spec = load_spec(os.path.join(os.path.dirname(__file__), "specs", "scots-vehicle.yaml"))
    g = Grid.from_states(spec.states)
    cut = {0: (float(g.lower[0] + 38 * g.width[0]),)}
    careful = block_solve(spec, 2, cut, schedule={"budget": 20000})[4]
    rep = check_against_inprocess(spec, 2, cut, schedule={"seconds": math.inf})
    assert rep.work["total"] <= 1.15 * careful.work["total"]
    assert careful.rounds > 10 * rep.rounds


def test_a_sender_with_values_on_the_way_has_not_finished():
    # two blocks that send to each other: block 1's budget is lifted only
    # when block 0 is idle, sent nothing and was sent nothing (values on
    # their way to it wake it up, and what it then computes comes back)
    def info(b, idle, sent, sent_to):
        return {"b": b, "dep": {}, "idle": idle, "sent": sent, "sent_to": sent_to,
                "budget": 1 << 21, "work": 0, "seconds": 0.0, "theta": math.inf,
                "stats": [0] * BL.KB_N_STATS}

    sched = BL.Schedule([[1], [0]])
    sched.update([info(0, True, 0, {}), info(1, False, 7, {0: 7})])
    assert sched.ctrl(1, 3)["budget"] >= 0
    sched.update([info(0, True, 0, {}), info(1, False, 0, {})])
    assert sched.ctrl(1, 4)["budget"] == -1


def test_rounds_that_mostly_repair_get_smaller_budgets():
    # SCOTS's maze cut across its periodic heading: values flow both ways
    # across both borders, and a block with a large budget pops far ahead
    # on halo values that the other block then lowers (each such cell is
    # popped again).  With budgets that grow fourfold each round (as on a
    # fast machine) the work stays within twice that of small fixed
    # budgets; without the rule for rounds of repairs it was 2.6 times.
    spec = load_spec(os.path.join(os.path.dirname(__file__), "specs", "scots-vehicle.yaml"))
    cut = BL.parse_cut("x3:2", spec.state_names)
    careful = block_solve(spec, 2, cut, schedule={"budget": 20000})[4]
    rep = check_against_inprocess(spec, 2, cut, schedule={"seconds": math.inf})
    assert rep.work["total"] <= 2.0 * careful.work["total"]
    assert rep.work["late_pops"] > 0  # (the blocks still race)
