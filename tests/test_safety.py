"""The safety (invariance) game (symctl.safety).

Proves, against a greatest-fixpoint oracle written from the definition
(explicit successor sets, plain Python sets):

* ``solve_safety`` gives the maximal controlled-invariant subset of the safe
  set and exactly its permissive input sets, bit for bit, on hundreds of
  random finite systems and random factored box abstractions (periodic wrap,
  borders, failing pairs);
* the permissive controller keeps every closed loop in the winning set
  (checked exhaustively: every allowed pair's successors are winning, every
  winning cell has an allowed pair);
* ``shrink`` (Alg. 1 on a safety controller) equals a fresh synthesis with
  the obstacle removed from the safe set, and Theorem III.1 holds: no
  allowed pair of the patched controller reaches the new obstacle;
* both predecessor enumerations of box systems (explicit lists, factored
  index) give the same controller;
* ``symctl verify``'s independent checker accepts every synthesized
  controller and finds each kind of crafted defect (a missing or an extra
  allowed input, a missing winning cell);
* the closed loop on the real ODE (Monte Carlo with disturbance and
  measurement noise) never leaves the safe set, and the input rule of
  ``simulate`` keeps the input while the cell allows it.
"""

import copy
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

import symctl.safety as SF
from conftest import (BACKENDS, ROOT, box_abstractions, brute_successors, kernel_backend,
                      make_grid, prop_settings, subgrid_index, to_csr)
from symctl import artifact
from symctl.abstraction import BoxAbstraction
from symctl.artifact import Artifact
from symctl.safety import SafetyPolicy, shrink, solve_safety
from symctl.solver import BoxArrays, CsrArrays
from symctl.verification import verify


def gfp_oracle(n, nu, lists, safe):
    """W = nu Z. safe ∩ {x : exists u, F(x,u) non-empty and F(x,u) ⊆ Z},
    by plain iteration from Z = safe; allowed(x, u) iff x in W, F(x, u)
    non-empty, F(x, u) ⊆ W."""
    Z = {x for x in range(n) if safe[x]}
    while True:
        Z2 = {x for x in Z
              if any(lists[x * nu + u] and lists[x * nu + u] <= Z for u in range(nu))}
        if Z2 == Z:
            break
        Z = Z2
    allowed = np.zeros((n, nu), dtype=bool)
    for x in Z:
        for u in range(nu):
            s = lists[x * nu + u]
            allowed[x, u] = bool(s) and s <= Z
    return allowed


def check_invariant(ctrl, nu, lists):
    """The closed-loop guarantee, exhaustively."""
    win = ctrl.winning
    for x in range(win.size):
        for u in range(nu):
            if ctrl.allowed[x, u]:
                s = lists[x * nu + u]
                assert s, f"cell {x}: allowed input {u} is not available"
                assert all(win[y] for y in s), f"cell {x}, input {u} leaves the winning set"
    assert np.array_equal(win, ctrl.allowed.any(axis=1))


@st.composite
def finite_games(draw, min_states=1):
    n = draw(st.integers(min_states, 24))
    nu = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    p_empty = draw(st.sampled_from([0.0, 0.1, 0.3]))
    fan = draw(st.sampled_from([1, 2, 4]))
    lists = []
    for _ in range(n * nu):
        if rng.random() < p_empty:
            lists.append(frozenset())
        else:
            lists.append(frozenset(rng.integers(0, n, int(rng.integers(1, fan + 1))).tolist()))
    safe = rng.random(n) < draw(st.sampled_from([0.5, 0.8, 0.95, 1.0]))
    H = rng.random(n) < draw(st.sampled_from([0.05, 0.2]))
    return n, nu, lists, safe, H


def csr(n, nu, lists):
    ptr, succ = to_csr(lists)
    return CsrArrays(n, nu, ptr, succ, np.ones(n * nu))


@st.composite
def nonempty_games(draw):
    """:func:`finite_games` of two states or more whose greatest fixpoint
    has two cells or more: where the drawn one has fewer, two or three
    random cells become safe, each with a self-loop on a random input (each
    of them is then winning)."""
    n, nu, lists, safe, H = draw(finite_games(min_states=2))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if gfp_oracle(n, nu, lists, safe).any(axis=1).sum() < 2:
        lists, safe = list(lists), safe.copy()
        for x in rng.choice(n, size=min(n, int(rng.integers(2, 4))), replace=False):
            lists[x * nu + int(rng.integers(nu))] = frozenset({int(x)})
            safe[x] = True
    return n, nu, lists, safe, H


@st.composite
def forbidden_cells(draw, W):
    """A new obstacle for the winning set ``W``: random cells outside ``W``,
    and in 9 of 10 examples a random non-empty subset of ``W`` that, where
    ``W`` has two cells or more, leaves one out (so that Alg. 1 has
    something to remove, its cascade runs, and it need not end empty); the
    rest keep the case of an obstacle that misses ``W`` (nothing to do).
    (The shares come from a drawn seed: hypothesis favours small
    integers.)"""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    H = ~W & (rng.random(W.size) < rng.choice([0.0, 0.05, 0.2]))
    cells = rng.permutation(np.flatnonzero(W))
    if cells.size and rng.random() < 0.9:
        hit = rng.random(cells.size) < rng.choice([0.1, 0.3, 0.6])
        hit[0] = True
        if cells.size >= 2:
            hit[-1] = False
        H[cells[hit]] = True
    return H


@st.composite
def safety_boxes(draw, max_dims=3, rich=False):
    """:func:`box_abstractions` whose greatest fixpoint (safe set: not the
    obstacle) is not empty, but for 1 in 10 examples drawn as they are (the
    empty fixpoint stays covered, by a few per cent).

    One to four random cells are made safe, and one random input of their
    class holds them in place (a box of one cell at offset 0, written a
    few periods away in periodic dimensions): each of them is winning.  In
    half of the examples whose ``f`` does not read every dimension, the
    class tables are first expanded to one class per cell (the same
    successor sets; the engines that count transitions on the way, and
    their index of the cells' own classes, run on them).

    ``rich``: besides, the controller admits each defect of
    :func:`_verify_finds_defects`: with a second input where there is one
    (a copy of the first, moved by a cell), one held cell is held by two
    inputs, and another one, of another class, has an input that fails (not
    valid, or past a border)."""
    ab, target, obstacle = draw(box_abstractions(max_dims=max_dims))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if rng.random() < 0.1:
        return ab, target, obstacle
    g = ab.grid
    counts = [int(c) for c in g.counts]
    d, N = len(counts), g.size
    dep, off, ext, valid = ab.dep_dims, ab.off_lo.copy(), ab.ext.copy(), ab.valid.copy()
    inputs, cost, radius = ab.inputs, ab.cost, ab.radius
    if rich and ab.n_inputs == 1:
        off = np.concatenate([off, off + rng.integers(-1, 2, size=off.shape, dtype=np.int32)],
                             axis=1)
        ext, valid = np.repeat(ext, 2, axis=1), np.repeat(valid, 2, axis=1)
        inputs, cost, radius = [np.repeat(a, 2, axis=0 if a is not cost else 1)
                                for a in (inputs, cost, radius)]
    nu = off.shape[1]
    cls = [subgrid_index(np.unravel_index(x, counts), counts, dep) for x in range(N)]
    if len(dep) < d and (rng.random() < 0.5 or (rich and off.shape[0] == 1)):
        dep = np.arange(d, dtype=np.int64)
        off, ext, valid = off[cls], ext[cls], valid[cls]
        cls = list(range(N))
    obstacle = obstacle.copy()

    def hold(x, u):
        k = cls[x]
        for i in range(d):
            off[k, u, i] = counts[i] * int(rng.integers(-2, 3)) if g.periodic[i] else 0
        ext[k, u] = 1
        valid[k, u] = True
        obstacle[x] = False

    held = rng.choice(N, size=min(N, int(rng.integers(1, 5))), replace=False)
    how = [int(rng.integers(nu)) for _ in held]
    for x, u in zip(held, how):
        hold(x, u)
    if rich:
        x0, u0 = held[0], how[0]
        u1 = (u0 + int(rng.integers(1, nu))) % nu
        hold(x0, u1)                     # two inputs keep x0 in W
        x1 = rng.choice([x for x in range(N) if cls[x] != cls[x0]])
        u2 = int(rng.integers(nu))
        u3 = (u2 + int(rng.integers(1, nu))) % nu
        hold(x1, u2)                     # x1 is in W ...
        border = [i for i in range(d) if not g.periodic[i]]
        if border and rng.random() < 0.5:
            off[cls[x1], u3, border[0]] = counts[border[0]]
        else:
            valid[cls[x1], u3] = False   # ... and has an input that fails
    return (replace(ab, inputs=inputs, dep_dims=dep, off_lo=off, ext=ext, valid=valid, cost=cost,
                    radius=radius), target, obstacle)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(300)
@given(game=finite_games())
def test_finite_safety_equals_greatest_fixpoint(backend, game):
    n, nu, lists, safe, _ = game
    with kernel_backend(backend):
        ctrl = solve_safety(csr(n, nu, lists), safe)
    want = gfp_oracle(n, nu, lists, safe)
    assert np.array_equal(ctrl.allowed, want)
    check_invariant(ctrl, nu, lists)
    assert not (ctrl.winning & ~safe).any()


@pytest.fixture(params=["corners", "explicit", "factored"])
def engine(request):
    old = SF.ENGINE
    SF.ENGINE = request.param
    yield request.param
    SF.ENGINE = old


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(250)
@given(case=safety_boxes())
def test_box_safety_equals_greatest_fixpoint(backend, case):
    ab, target, obstacle = case
    lists = brute_successors(ab)
    n, nu = ab.grid.size, ab.n_inputs
    safe = ~obstacle
    want = gfp_oracle(n, nu, lists, safe)
    event("greatest fixpoint " + ("non-empty" if want.any() else "empty"))
    event("every cell its own class" if len(ab.dep_dims) == ab.grid.ndim else "shared classes")
    old = SF.ENGINE
    try:
        for eng in ("corners", "explicit", "factored"):
            SF.ENGINE = eng
            arr = BoxArrays.from_abstraction(ab)
            with kernel_backend(backend):
                ctrl = solve_safety(arr, safe)
            assert np.array_equal(ctrl.allowed, want), eng
            check_invariant(ctrl, nu, lists)
            if arr.transitions is not None:  # (counted by the availability pass)
                event("transitions counted")
                assert arr.transitions == sum(len(s) for s in lists), eng
    finally:
        SF.ENGINE = old


@pytest.mark.property
@prop_settings(300)
@given(nonempty_games(), st.data())
def test_shrink_is_alg1_and_equals_resynthesis(game, data):
    n, nu, lists, safe, _ = game
    H = data.draw(forbidden_cells(gfp_oracle(n, nu, lists, safe).any(axis=1)), label="H")
    arr = csr(n, nu, lists)
    ctrl = solve_safety(arr, safe)
    new, lost = shrink(arr, ctrl, H)
    event("H meets W" if (H & ctrl.winning).any() else "H misses W")
    event("the cascade removes cells outside H" if (ctrl.winning & ~new.winning & ~H).any()
          else "no cascade beyond H")
    # Alg. 1 keeps exactly the maximal invariant subset of W \ H, with exactly
    # the inputs that stay in it (an oracle that never saw the old controller)
    want = gfp_oracle(n, nu, lists, ctrl.winning & ~H)
    assert np.array_equal(new.allowed, want)
    assert np.array_equal(new.allowed, solve_safety(arr, safe & ~H).allowed)
    # the permissive set only shrinks, and only the reported cells leave W
    assert not (new.allowed & ~ctrl.allowed).any()
    assert np.array_equal(np.sort(lost), np.flatnonzero(ctrl.winning & ~new.winning))
    # Theorem III.1: no allowed pair reaches H; H itself is not winning
    check_invariant(new, nu, lists)
    assert not (new.winning & H).any()
    for x in range(n):
        for u in range(nu):
            if new.allowed[x, u]:
                assert not any(H[y] for y in lists[x * nu + u])


@pytest.mark.property
@prop_settings(80)
@given(safety_boxes(max_dims=2), st.data())
def test_box_shrink_equals_resynthesis(case, data):
    ab, target, obstacle = case
    safe = ~obstacle
    lists = brute_successors(ab)
    W = gfp_oracle(ab.grid.size, ab.n_inputs, lists, safe).any(axis=1)
    event("greatest fixpoint " + ("non-empty" if W.any() else "empty"))
    H = data.draw(forbidden_cells(W), label="H")
    event("H meets W" if (H & W).any() else "H misses W")
    old = SF.ENGINE
    try:
        for eng in ("corners", "explicit", "factored"):
            SF.ENGINE = eng
            arr = BoxArrays.from_abstraction(ab)
            ctrl = solve_safety(arr, safe)
            new, _ = shrink(arr, ctrl, H)
            want = gfp_oracle(ab.grid.size, ab.n_inputs, lists, ctrl.winning & ~H)
            assert np.array_equal(new.allowed, want), eng
            assert np.array_equal(new.allowed, solve_safety(arr, safe & ~H).allowed), eng
    finally:
        SF.ENGINE = old


def test_controller_views():
    # 0 -> {1}, 1 -> {1} (u0) or {2} (u1), 2 unsafe
    lists = [frozenset({1}), frozenset(), frozenset({1}), frozenset({2}), frozenset({2}),
             frozenset({2})]
    ctrl = solve_safety(csr(3, 2, lists), np.array([True, True, False]))
    assert ctrl.allowed.tolist() == [[True, False], [True, False], [False, False]]
    assert ctrl.input.tolist() == [0, 0, -1]
    assert ctrl.value.tolist() == [0.0, 0.0, np.inf]


@pytest.mark.parametrize("nu", [1, 2, 5, 8, 9, 13])
def test_controller_views_equal_numpys_reductions(nu):
    """winning and input (read from one byte per row up to 8 inputs) are
    numpy's any / first argmax along the rows, -1 where no input is left."""
    rng = np.random.default_rng(nu)
    for p in (0.0, 0.1, 0.6, 1.0):
        A = rng.random((300, nu)) < p
        c = SafetyPolicy(A)
        win = A.any(axis=1)
        first = np.where(win, np.argmax(A, axis=1), -1)
        assert np.array_equal(c.winning, win)
        assert c.input.dtype == np.int32 and np.array_equal(c.input, first)
        assert np.array_equal(c.value, np.where(win, 0.0, np.inf))


@pytest.mark.parametrize("nu", [1, 2, 7, 16, 17, 40])
def test_row_reductions_equal_numpys(nu):
    from symctl.safety import row_any, row_count

    rng = np.random.default_rng(nu)
    for p in (0.0, 0.05, 0.5, 1.0):
        A = rng.random((211, nu)) < p
        assert np.array_equal(row_any(A), A.any(axis=1))
        assert np.array_equal(row_count(A), A.sum(axis=1))
    assert row_any(np.zeros((0, nu), bool)).shape == (0,)


def _pairs_abstraction():
    """1-D, 4 cells, 1 input: 0 -> 1, 1 -> 0, 2 -> 3, 3 -> 2."""
    from symctl.abstraction import BoxAbstraction
    from symctl.grid import Grid

    g = Grid(lower=np.array([0.0]), upper=np.array([4.0]), counts=np.array([4]),
             periodic=np.array([False]), names=("x",))
    off = np.array([[[1]], [[-1]], [[1]], [[-1]]], dtype=np.int32)
    return BoxAbstraction(grid=g, inputs=np.zeros((1, 1)), dep_dims=np.array([0]), off_lo=off,
                          ext=np.ones((4, 1, 1), np.int32), valid=np.ones((4, 1), bool),
                          cost_dims=np.zeros(0, np.int64), cost=np.ones((1, 1)),
                          radius=np.zeros((1, 1)))


def test_cached_predecessors_follow_the_safe_set(engine):
    """The predecessor index (corner buckets, explicit lists) is built for
    the pairs allowed at first use; a later synthesis with a larger safe set
    on the same arrays rebuilds it."""
    arr = BoxArrays.from_abstraction(_pairs_abstraction())
    small = solve_safety(arr, np.array([True, True, True, False]))
    big = solve_safety(arr, np.ones(4, bool))
    assert small.allowed[:, 0].tolist() == [True, True, False, False]
    assert big.allowed[:, 0].tolist() == [True, True, True, True]
    new, lost = shrink(arr, big, np.array([True, False, False, False]))
    assert new.allowed[:, 0].tolist() == [False, False, True, True] and lost.tolist() == [0, 1]


# -- the independent checker (symctl verify) -----------------------------------

def _artifact(ab, safe, allowed):
    N = ab.grid.size
    return Artifact(kind="ode", name="t", spec_text="", abstraction=ab, system=None,
                    state_names=tuple(ab.grid.names), input_names=("u",),
                    target=np.zeros(N, bool), obstacle=np.zeros(N, bool),
                    controller=SafetyPolicy(allowed), objective="safety", safe=safe,
                    value_semantics="safety")


DEFECTS = ("extra input", "missing input", "missing cell", "empty controller")


def _verify_finds_defects(ab, safe, seed, every=False):
    """``symctl verify`` accepts the synthesized controller of ``ab`` and
    rejects it with each kind of defect that the controller admits, crafted
    at a random place (``every``: at every place); returns the kinds
    checked (those of :data:`DEFECTS` that the controller admits)."""
    lists = brute_successors(ab)
    n, nu = ab.grid.size, ab.n_inputs
    ctrl = solve_safety(BoxArrays.from_abstraction(ab), safe)
    rep = verify(_artifact(ab, safe, ctrl.allowed))
    assert rep.ok and rep.maximal_checked, rep.violations
    rng = np.random.default_rng(seed)
    A = ctrl.allowed
    W = ctrl.winning
    checked = set()

    def some(items):
        return items if every else [items[rng.integers(len(items))]]

    # an extra input that leaves the winning set (or the domain)
    bad = [(x, u) for x in np.flatnonzero(W) for u in range(nu)
           if not A[x, u] and not (lists[x * nu + u] and all(W[y] for y in lists[x * nu + u]))]
    for x, u in some(bad) if bad else []:
        B = A.copy()
        B[x, u] = True
        r = verify(_artifact(ab, safe, B))
        assert not r.ok and any(v["kind"].startswith("an allowed input leaves") for v in r.violations)
        checked.add("extra input")
    # a missing allowed input at a cell that keeps another one
    two = [x for x in np.flatnonzero(W) if A[x].sum() >= 2]
    for x in some(two) if two else []:
        for u in np.flatnonzero(A[x]) if every else np.flatnonzero(A[x])[:1]:
            B = A.copy()
            B[x, u] = False
            r = verify(_artifact(ab, safe, B))
            assert not r.ok and any("not exact" in v["kind"] for v in r.violations)
        checked.add("missing input")
    # a winning cell removed with all its inputs: not a fixpoint, or, where its
    # predecessors lose their inputs too, not invariant; never accepted
    for x in some(np.flatnonzero(W)) if W.any() else []:
        B = A.copy()
        B[x] = False
        assert not verify(_artifact(ab, safe, B)).ok
        checked.add("missing cell")
    # the empty controller: every nonempty gfp is missed
    if W.any():
        r = verify(_artifact(ab, safe, np.zeros((n, nu), bool)))
        assert not r.ok and any("greatest fixpoint" in v["kind"] for v in r.violations)
        checked.add("empty controller")
    return checked


@pytest.mark.property
@prop_settings(150)
@given(safety_boxes(max_dims=2, rich=True), st.integers(0, 2**31))
def test_verify_accepts_synthesis_and_finds_every_defect(case, seed):
    ab, _, obstacle = case
    checked = _verify_finds_defects(ab, ~obstacle, seed)
    for kind in DEFECTS:
        event(("checked: " if kind in checked else "not admitted: ") + kind)


def _three_moves_abstraction(periodic):
    """1-D, 5 cells, inputs stay / +1 / -1; +1 fails at cell 2 (not valid).
    With cell 4 unsafe, W = {0..3}, and every kind of defect is admitted:
    +1 at 3 leaves W, +1 at 2 fails, -1 at 0 leaves the domain (or, periodic,
    reaches the unsafe cell 4); every cell of W has two or three inputs."""
    n = 5
    off = np.zeros((n, 3, 1), np.int32)
    off[:, 1], off[:, 2] = 1, -1
    valid = np.ones((n, 3), bool)
    valid[2, 1] = False
    return BoxAbstraction(grid=make_grid([0.0], [5.0], [n], [periodic]), inputs=np.zeros((3, 1)),
                          dep_dims=np.array([0]), off_lo=off, ext=np.ones((n, 3, 1), np.int32),
                          valid=valid, cost_dims=np.zeros(0, np.int64), cost=np.ones((1, 3)),
                          radius=np.zeros((3, 1)))


@pytest.mark.parametrize("periodic", [False, True])
def test_verify_finds_every_defect_kind_everywhere(periodic):
    """Deterministic: a system that admits every kind of defect, each crafted
    at every place it can be (so each kind is checked in every run)."""
    ab = _three_moves_abstraction(periodic)
    safe = np.array([True, True, True, True, False])
    W = solve_safety(BoxArrays.from_abstraction(ab), safe).winning
    assert W.tolist() == [True, True, True, True, False]
    assert _verify_finds_defects(ab, safe, 0, every=True) == set(DEFECTS)


def test_verify_finds_a_non_maximal_fixpoint():
    """Two cells that keep each other safe, left out of W: W is a fixpoint of
    the local check (no input of theirs stays in W), only the greatest-fixpoint
    iteration finds them."""
    ab = _pairs_abstraction()
    safe = np.ones(4, bool)
    full = solve_safety(BoxArrays.from_abstraction(ab), safe)
    assert full.allowed.all()
    partial = full.allowed.copy()
    partial[2:] = False
    rep = verify(_artifact(ab, safe, partial))
    assert not rep.ok and rep.rounds >= 1
    assert [v["cell"] for v in rep.violations] == [2, 3]
    assert all("greatest" in v["kind"] for v in rep.violations)


# -- the closed loop on the real ODE -------------------------------------------

@pytest.fixture(scope="module")
def dcdc_small():
    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    spec = load_spec(ROOT / "specs" / "tiny" / "dcdc-small.yaml")
    art, _ = synthesize(spec)
    return art, spec


def test_file_round_trip_and_verify(dcdc_small, tmp_path):
    art, _ = dcdc_small
    p = tmp_path / "d.h5"
    artifact.save(p, art)
    b = artifact.load(p)
    assert b.safety and b.meta["format_minor"] == 2
    assert np.array_equal(b.controller.allowed, art.controller.allowed)
    assert np.array_equal(b.safe, art.safe) and not b.target.any()
    assert verify(b).ok


def test_monte_carlo_stays_safe(dcdc_small):
    """1000 runs on the real ODE, worst-corner disturbance and measurement
    noise within z: no run leaves the safe set, hits the obstacle or the
    border (the guarantee of the permissive controller)."""
    from symctl.simulation import SAFE, simulate, summary, winning_starts

    art, spec = dcdc_small
    assert np.any(spec.measurement_error > 0) and np.any(spec.disturbance > 0)
    X0 = winning_starts(art, 1000, seed=5)
    tr = simulate(art, spec, X0, steps=40, seed=6, disturbance="worst-corner",
                  measurement="worst-corner")
    s = summary(tr)
    assert s["stayed_safe"] == 1000, s
    assert set(tr.outcome) == {SAFE}
    assert s["unsafe"] == s["obstacle_hits"] == s["domain_exits"] == s["no_symbol"] == 0
    assert s["input_switches"]["max"] > 0  # the loop does switch: both modes are used


def test_input_rule_keeps_the_input_while_allowed(dcdc_small):
    """The documented rule, checked on the recorded runs: at every step the
    input is the previous one if the measured cell allows it, else the
    smallest allowed index."""
    from symctl.simulation import simulate, winning_starts

    art, spec = dcdc_small
    X0 = winning_starts(art, 50, seed=7)
    tr = simulate(art, spec, X0, steps=30, seed=8, measurement="random")
    A = art.controller.allowed
    U = art.abstraction.inputs
    g = art.grid
    for r in range(X0.shape[0]):
        prev = None
        for t in range(int(tr.steps[r])):
            c = int(g.locate(tr.measured[t, r][None])[0])
            u = int(np.flatnonzero(np.all(U == tr.inputs[t, r], axis=1))[0])
            assert A[c, u]
            if prev is not None and A[c, prev]:
                assert u == prev
            else:
                assert u == int(np.flatnonzero(A[c])[0])
            prev = u


def test_injection_into_a_safety_controller(dcdc_small):
    """An obstacle inserted mid-run: the patched controller is the one a
    re-synthesis gives, and runs that keep a symbol stay safe."""
    from symctl.insertion import insert, obstacle_cells
    from symctl.simulation import Injection, simulate, summary, winning_starts
    from symctl.spec import Box

    art, spec = dcdc_small
    # (a box that leaves most of the winning set: 4,315 of its 4,351 cells;
    # a larger one in the middle empties it, and then no run has a symbol)
    box = Box(((1.25, 1.27), (5.70, 5.72)))
    a = copy.deepcopy(art)
    tr = simulate(a, spec, winning_starts(art, 200, seed=9), steps=30, seed=10,
                  injections=[Injection(step=5, boxes=(box,))])
    s = summary(tr)
    assert s["unsafe"] == s["obstacle_hits"] == s["domain_exits"] == 0
    assert s["stayed_safe"] + s["lost_symbol_at_injection"] == 200
    assert s["stayed_safe"] > 0
    # judged on the true states too: every run that kept a symbol stays in
    # the spec's safe box and out of the inserted box, step by step
    lo = np.array([a_ for a_, _ in spec.safe[0].bounds])
    hi = np.array([b_ for _, b_ in spec.safe[0].bounds])
    for r in range(200):
        if tr.outcome[r] == "lost-symbol":
            continue
        X = tr.states[: int(tr.steps[r]) + 1, r]
        assert np.all((X >= lo) & (X <= hi)), r
        Xa = X[6:]  # (after the injection at step 5)
        assert not np.any(np.all((Xa >= [1.25, 5.70]) & (Xa <= [1.27, 5.72]), axis=1)), r
    b = copy.deepcopy(art)
    rep = insert(b, obstacle_cells(b, [box]), "optimal")
    arr = BoxArrays.from_abstraction(art.abstraction)
    again = solve_safety(arr, art.safe & ~b.obstacle)
    assert np.array_equal(b.controller.allowed, again.allowed)
    assert np.array_equal(a.controller.allowed, again.allowed)
    assert rep.lost_symbol == int((art.controller.winning & ~again.winning).sum())
