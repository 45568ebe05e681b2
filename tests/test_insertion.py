"""Obstacle insertion (Alg. 1 and the exact repair) against brute-force oracles.

The oracles are written from the math (``shared/notes/algorithm-1.md``), not
from the kernels: a plain greatest fixpoint for the maximal controlled-
invariant set, a brute-force min-max value iteration for the re-synthesis.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (BACKENDS, box_abstractions, brute_costs, brute_successors, kernel_backend,
                      make_grid, prop_settings, rule_inputs, to_csr)
from hypothesis import given
from hypothesis import strategies as st

from symctl.abstraction import BoxAbstraction
from symctl.artifact import Artifact
from symctl.insertion import insert
from symctl.reference import value_iteration
from symctl.solver import BoxArrays, CsrArrays, solve


@st.composite
def finite_systems(draw, max_states=16, max_inputs=4):
    n = draw(st.integers(2, max_states))
    nu = draw(st.integers(1, max_inputs))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lists = []
    for _ in range(n * nu):
        k = 0 if rng.random() < 0.1 else int(rng.integers(1, 4))
        lists.append(frozenset(rng.integers(0, n, k).tolist()))
    if draw(st.booleans()):
        cost = rng.integers(1, 4, n * nu).astype(float)
    else:
        cost = rng.uniform(0.05, 2.0, n * nu)
    target = rng.random(n) < draw(st.sampled_from([0.1, 0.25, 0.5]))
    obstacle = rng.random(n) < draw(st.sampled_from([0.0, 0.1]))
    H1 = rng.random(n) < draw(st.sampled_from([0.05, 0.2, 0.4]))
    H2 = rng.random(n) < 0.15
    return n, nu, lists, cost, target, obstacle, H1, H2


def finite_artifact(n, nu, lists, cost, target, obstacle):
    ptr, succ = to_csr(lists)
    sysarr = CsrArrays(n, nu, ptr, succ, cost)
    ctrl = solve(sysarr, target, obstacle)
    return Artifact(kind="finite", name="random", spec_text="", abstraction=None,
                    system=sysarr, state_names=tuple(map(str, range(n))),
                    input_names=tuple(map(str, range(nu))), target=target.copy(),
                    obstacle=obstacle.copy(), controller=ctrl)


def box_artifact(ab, target, obstacle):
    ctrl = solve(BoxArrays.from_abstraction(ab), target, obstacle)
    return Artifact(kind="ode", name="random", spec_text="", abstraction=ab, system=None,
                    state_names=ab.grid.names, input_names=("u",), target=target.copy(),
                    obstacle=obstacle.copy(), controller=ctrl)


def max_controlled_invariant(n, nu, lists, S0, target):
    """Greatest fixpoint: the largest S in S0 where every non-target cell has
    an input with a non-empty successor set inside S."""
    S = S0.copy()
    while True:
        keep = S.copy()
        for x in np.flatnonzero(S & ~target):
            if not any(lists[x * nu + u] and all(S[y] for y in lists[x * nu + u])
                       for u in range(nu)):
                keep[x] = False
        if np.array_equal(keep, S):
            return S
        S = keep


def check_stopgap(art0, art, lists, H):
    """Theorem III.1 and the maximal controlled-invariant set, by brute force."""
    n, nu = art.n_cells, art.n_inputs
    inp = art.controller.input
    forbidden = art0.obstacle | H
    tgt0 = art0.target & ~art0.obstacle
    valid = ~forbidden & ((inp >= 0) | (tgt0 & ~H))
    # (a) Theorem III.1: a cell with a symbol only steers into valid cells
    for x in np.flatnonzero(inp >= 0):
        s = lists[x * nu + int(inp[x])]
        assert s, f"cell {x}: its input is not available"
        assert all(valid[y] for y in s), f"cell {x} can reach a forbidden or unsolved cell"
    # (b) the cells that keep a symbol (plus targets) = maximal controlled invariant set
    W0 = np.isfinite(art0.controller.value)
    S = max_controlled_invariant(n, nu, lists, W0 & ~forbidden, tgt0 & ~H)
    keep = (inp >= 0) | (inp == -2)
    assert np.array_equal(keep, S), (np.flatnonzero(keep ^ S), "differ from the greatest fixpoint")
    # nothing gained a symbol
    assert not (keep & ~W0).any()


def check_alg1_inputs(art0, art, lists):
    """The inputs Alg. 1 gives, whatever the order of its waves: a kept cell
    keeps its old input when that still steers into kept cells only, else
    takes the first input (index order) that does.  (Validity only shrinks, so
    the last time Alg. 1 re-examines a cell it takes the first input valid
    then, and that one stays valid to the end.)"""
    nu = art.n_inputs
    inp = art.controller.input
    keep = (inp >= 0) | (inp == -2)

    def ok(x, u):
        s = lists[x * nu + u]
        return bool(s) and all(keep[y] for y in s)

    for x in np.flatnonzero(inp >= 0):
        u0 = int(art0.controller.input[x])
        want = u0 if u0 >= 0 and ok(x, u0) else next(u for u in range(nu) if ok(x, u))
        assert inp[x] == want, f"cell {x}: input {inp[x]}, Alg. 1 gives {want}"


def check_optimal(art, lists, cost, target, obstacle):
    n, nu = art.n_cells, art.n_inputs
    ptr, succ = to_csr(lists)
    V = value_iteration(n, nu, ptr, succ, cost, target, obstacle)
    Vn = art.controller.value
    win = np.isfinite(V)
    assert np.array_equal(win, np.isfinite(Vn)), "winning sets differ from a re-synthesis"
    assert np.allclose(V[win], Vn[win], rtol=0, atol=1e-9)
    assert art.optimal
    # the inputs follow the synthesis's rule (the smallest input that attains
    # the value), so the controller is a re-synthesis's, cell by cell
    np.testing.assert_array_equal(art.controller.input,
                                  rule_inputs(nu, lists, cost, Vn, target, obstacle))


def closed_loop_cost(n, nu, lists, cost, inp, target):
    """Worst-case cost of the closed loop of a fixed controller, by brute
    force: value iteration with the single input inp[x] (inf where the loop
    may cycle or reach a cell without a symbol)."""
    single = [frozenset() for _ in range(n * nu)]
    for x in range(n):
        if inp[x] >= 0:
            single[x * nu] = lists[x * nu + int(inp[x])]
    c1 = np.zeros(n * nu)
    for x in range(n):
        if inp[x] >= 0:
            c1[x * nu] = cost[x * nu + int(inp[x])]
        c1[x * nu + 1:(x + 1) * nu] = 1.0
    ptr, succ = to_csr(single)
    return value_iteration(n, nu, ptr, succ, c1, target, np.zeros(n, bool))


def check_stopgap_values(a0, a, lists, cost, target, obstacle, H, evaluate):
    n, nu = a.n_cells, a.n_inputs
    V = a.controller.value
    inp = a.controller.input
    lost = (a0.controller.input != -1) & (inp == -1)
    assert np.all(np.isinf(V[lost]))
    ptr, succ = to_csr(lists)
    Vstar = value_iteration(n, nu, ptr, succ, cost, target & ~H, obstacle | H)
    kept = inp >= 0
    if evaluate:
        # exactly the worst-case cost of the patched closed loop
        Vcl = closed_loop_cost(n, nu, lists, cost, inp, (target & ~obstacle & ~H))
        np.testing.assert_allclose(V[kept], Vcl[kept], rtol=0, atol=1e-9)
        assert a.value_semantics == "closed-loop"
        assert np.all(V[kept] >= Vstar[kept] - 1e-9)  # no better than the optimum
    else:
        # the old values: a lower bound of the new optimum
        assert a.value_semantics == "lower-bound"
        assert np.all(V[kept] <= Vstar[kept] + 1e-9)


def run_all_checks(make, lists, cost, target, obstacle, H1, H2):
    # stopgap: Theorem III.1 and the maximal controlled-invariant set
    a0 = make()
    a = make()
    insert(a, H1, "stopgap")
    check_stopgap(a0, a, lists, H1)
    check_alg1_inputs(a0, a, lists)
    check_stopgap_values(a0, a, lists, cost, target, obstacle, H1, evaluate=False)
    e = make()
    insert(e, H1, "stopgap", evaluate=True)
    check_stopgap(a0, e, lists, H1)
    check_stopgap_values(a0, e, lists, cost, target, obstacle, H1, evaluate=True)
    # (c) optimal repair = full re-synthesis with the enlarged obstacle set
    b = make()
    insert(b, H1, "optimal")
    check_optimal(b, lists, cost, target & ~H1, obstacle | H1)
    # (d) H1 then H2 equals H1 | H2, in both modes
    s1, s2 = make(), make()
    insert(s1, H1, "stopgap")
    s1_mid = make()
    s1_mid.controller = s1.controller.copy()
    insert(s1, H2, "stopgap")
    check_alg1_inputs(s1_mid, s1, lists)
    insert(s2, H1 | H2, "stopgap")
    assert np.array_equal(s1.controller.input != -1, s2.controller.input != -1)
    check_stopgap(a0, s1, lists, H1 | H2)
    o1, o2 = make(), make()
    insert(o1, H1, "optimal")
    insert(o1, H2, "optimal")
    insert(o2, H1 | H2, "optimal")
    assert np.array_equal(o1.controller.value, o2.controller.value)
    check_optimal(o1, lists, cost, target & ~(H1 | H2), obstacle | H1 | H2)
    # the optimal mode after a stopgap insertion re-solves and is still exact
    m = make()
    insert(m, H1, "stopgap")
    insert(m, H2, "optimal")
    check_optimal(m, lists, cost, target & ~(H1 | H2), obstacle | H1 | H2)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(320)
@given(case=finite_systems())
def test_insertion_on_random_finite_systems(backend, case):
    n, nu, lists, cost, target, obstacle, H1, H2 = case
    with kernel_backend(backend):
        run_all_checks(lambda: finite_artifact(n, nu, lists, cost, target, obstacle),
                       lists, cost, target, obstacle, H1, H2)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tables", [None, "numpy", "pred", "table", "rows", "threads"])
@prop_settings(60)
@given(case=box_abstractions(max_dims=3, max_count=5), seed=st.integers(0, 2**32 - 1))
def test_insertion_on_random_box_abstractions(backend, tables, case, seed):
    """Every way of running Alg. 1's waves on grids (numpy summed-area-table
    waves, predecessor enumeration, summed-area-table kernels, bit rows)
    satisfies every property, with numba's kernels and with the
    ahead-of-time compiled ones; ``threads``: the summed-area-table kernels
    with every wave split over three threads in slices of one candidate or
    more."""
    import symctl.insertion as ins

    threads = ins.THREAD_CELLS, ins.kernel_threads
    if tables == "threads":
        ins.THREAD_CELLS, ins.kernel_threads = 1, (lambda: 3)
        tables = "table"
    saved, ins.ENGINE = ins.ENGINE, tables
    ran, asked, np_waves = [], [], []
    rows, stopgap, npw = ins._stopgap_rows, ins._stopgap, ins._numpy_wave

    def spy_rows(*a):
        ran.append(1)
        return rows(*a)

    def spy_numpy(*a):
        res = npw(*a)
        np_waves.append(res is not None)
        return res

    def spy_stopgap(art, system, H, *a):
        asked.append(H.size > 0)
        return stopgap(art, system, H, *a)

    ins._stopgap_rows, ins._stopgap, ins._numpy_wave = spy_rows, spy_stopgap, spy_numpy
    try:
        with kernel_backend(backend):
            _box_case(case, seed)
    finally:
        ins.ENGINE = saved
        ins.THREAD_CELLS, ins.kernel_threads = threads
        ins._stopgap_rows, ins._stopgap, ins._numpy_wave = rows, stopgap, npw
    ab = case[0]
    if tables == "rows" and len(ab.dep_dims) < ab.grid.ndim and any(asked):
        assert ran, "the bit-row engine did not run"
    if tables in ("numpy", "pred", "table"):
        assert not ran
    if tables == "numpy":
        assert all(np_waves), "a numpy wave gave up"
        assert np_waves or not any(asked)
    if tables in ("pred", "table", "rows"):
        assert not np_waves


@st.composite
def drifting_rows(draw):
    """Box abstractions with a long dimension (60-150 cells) that ``f`` does
    not read, every input a drift (a shift per dimension, jittered per class)
    with boxes of 1-3 cells along it (one elsewhere), targets scattered over a fifth of the grid: large
    winning sets, so that an obstacle makes many cells switch."""
    d = draw(st.integers(1, 3))
    b = draw(st.integers(0, d - 1))
    counts = [draw(st.integers(60, 150)) if i == b else draw(st.integers(2, 4))
              for i in range(d)]
    periodic = [draw(st.booleans()) for _ in range(d)]
    dep = sorted(draw(st.sets(st.sampled_from([i for i in range(d) if i != b] or [0]))) - {b})
    nu = draw(st.integers(2, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n_class = int(np.prod([counts[i] for i in dep])) if dep else 1
    off = np.empty((n_class, nu, d), dtype=np.int32)
    ext = np.empty((n_class, nu, d), dtype=np.int32)
    for i in range(d):
        big = 3 if i == b else 1
        ext[:, :, i] = rng.integers(1, big + 1, size=(n_class, nu))
        shift = rng.integers(-big, big + 1, size=(1, nu))
        jitter = rng.choice([-1, 0, 0, 0, 1], size=(n_class, nu)) if i != b else 0
        off[:, :, i] = shift + jitter - (ext[:, :, i] - 1) // 2
        if periodic[i]:
            ext[:, :, i] = np.minimum(ext[:, :, i], counts[i])
            off[:, :, i] += counts[i] * rng.integers(-1, 2, size=(n_class, nu))
    grid = make_grid(np.zeros(d), np.ones(d), counts, periodic)
    ab = BoxAbstraction(grid=grid, inputs=np.arange(nu, dtype=np.float64)[:, None],
                        dep_dims=np.array(dep, dtype=np.int64), off_lo=off, ext=ext,
                        valid=rng.random((n_class, nu)) < 0.95,
                        cost_dims=np.array([], dtype=np.int64),
                        cost=rng.uniform(0.5, 2.0, size=(1, nu)), radius=np.zeros((nu, d)))
    N = grid.size
    target = rng.random(N) < 0.2
    obstacle = rng.random(N) < 0.02
    return ab, target, obstacle


@pytest.mark.property
@pytest.mark.parametrize("engine", ["numpy", "pred", "rows", "rows-threads"])
@prop_settings(40)
@given(case=drifting_rows(), seed=st.integers(0, 2**32 - 1))
def test_stopgap_on_long_rows(engine, case, seed):
    """Grids with a long dimension that ``f`` does not read (rows of several
    words, shifts across word boundaries, rotations in periodic ones): Theorem
    III.1, the maximal controlled-invariant set and Alg. 1's inputs.
    ``rows-threads``: the bit rows with every round and the inputs split
    over three threads (slices of a row or more)."""
    import symctl.insertion as ins

    split = engine == "rows-threads"
    engine = engine[:4] if split else engine

    ab, target, obstacle = case
    rng = np.random.default_rng(seed)
    N = ab.grid.size
    # a slab and some scattered cells, so that the forbidden set spreads
    j = ab.grid.unravel(np.arange(N))
    i = int(rng.integers(ab.grid.ndim))
    lo = int(rng.integers(ab.grid.counts[i]))
    H = ((j[i] >= lo) & (j[i] <= lo + int(rng.integers(0, 3)))) | (rng.random(N) < 0.01)
    lists = brute_successors(ab)
    saved = ins.ENGINE, ins.THREAD_ROWS, ins.kernel_threads
    ins.ENGINE = engine
    if split:
        ins.THREAD_ROWS, ins.kernel_threads = 1, (lambda: 3)
    try:
        a0 = box_artifact(ab, target, obstacle)
        a = box_artifact(ab, target, obstacle)
        rep = insert(a, H, "stopgap")
    finally:
        ins.ENGINE, ins.THREAD_ROWS, ins.kernel_threads = saved
    check_stopgap(a0, a, lists, H)
    check_alg1_inputs(a0, a, lists)
    assert rep.newly_forbidden >= int((H & ~obstacle).sum())


def _box_case(case, seed):
    ab, target, obstacle = case
    rng = np.random.default_rng(seed)
    N = ab.grid.size
    H1 = rng.random(N) < rng.choice([0.05, 0.2])
    H2 = rng.random(N) < 0.1
    lists = brute_successors(ab)
    cost = brute_costs(ab)
    run_all_checks(lambda: box_artifact(ab, target, obstacle), lists, cost, target, obstacle,
                   H1, H2)


def test_stopgap_reexamines_cells_that_switched_earlier():
    """The point algorithm-1.md fixes: lines 6-7 test the *current* input.

    Target 0; 1 -u0-> 0; 2 -u0-> 1, 2 -u1-> 3; 3 -u0-> 4, 3 -u1-> 1; 4 -u0-> 1.
    The optimal controller steers 2 and 3 through 1.  Forbidding 1 makes 2
    switch to u1 (into 3) in the first wave, while 3 and 4 lose their
    symbols; in the second wave 2 must be re-examined under its *new* input
    (3 is forbidden now) and lose its symbol.  Testing the original input
    would leave 2 steering into the forbidden 3."""
    n, nu = 5, 2
    L = {(1, 0): {0}, (2, 0): {1}, (2, 1): {3}, (3, 0): {4}, (3, 1): {1}, (4, 0): {1}}
    lists = [frozenset(L.get((x, u), ())) for x in range(n) for u in range(nu)]
    cost = np.ones(n * nu)
    target = np.array([1, 0, 0, 0, 0], bool)
    obstacle = np.zeros(n, bool)
    art0 = finite_artifact(n, nu, lists, cost, target, obstacle)
    assert art0.controller.input.tolist() == [-2, 0, 0, 1, 0]
    art = finite_artifact(n, nu, lists, cost, target, obstacle)
    H = np.array([0, 1, 0, 0, 0], bool)
    rep = insert(art, H, "stopgap")
    assert art.controller.input.tolist() == [-2, -1, -1, -1, -1]
    assert rep.waves >= 2
    check_stopgap(art0, art, lists, H)


# ---------------------------------------------------------------- the paper's vehicle
@pytest.fixture(scope="module")
def reduced_vehicle():
    from pathlib import Path

    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    spec = load_spec(Path(__file__).resolve().parent.parent / "specs/tiny/vehicle-reduced.yaml")
    return spec, synthesize(spec)[0]


#: docs/specs.md: the documented start states on the reduced grid
START_H0 = (2.0, 2.0, 0.0, 14.0)
START_H1 = (2.0, 2.0, 0.0, 10.0)


@pytest.mark.slow
@pytest.mark.parametrize("name, box, start", [
    ("H0", ((20, 40), (0, 4), (-np.inf, np.inf), (0, 18)), START_H0),
    ("H1", ((20, 40), (0, 8), (-np.inf, np.inf), (12, 18)), START_H1),
])
def test_vehicle_h0_h1_keep_the_start_state(reduced_vehicle, name, box, start):
    import copy

    from symctl.insertion import obstacle_cells
    from symctl.spec import Box
    from symctl.verification import verify

    spec, art0 = reduced_vehicle
    art = copy.deepcopy(art0)
    c = int(art.grid.locate([start])[0])
    assert art.controller.input[c] >= 0
    insert(art, obstacle_cells(art, [Box(box)]), "stopgap")
    assert art.controller.input[c] >= 0, f"{name}: the start state lost its symbol"
    rep = verify(art)
    assert rep.ok, rep.violations[:5]


@pytest.mark.slow
def test_vehicle_h1_engines_agree(reduced_vehicle):
    """On the reduced 4-D vehicle, H1 (tens of thousands of rewrites) gives the
    same controller, cell by cell, with the bit rows, the table-driven waves
    (kernel and numpy) and the predecessor waves (docs/insertion.md: Alg. 1's output depends on
    the kept set only)."""
    import copy

    import symctl.insertion as ins
    from symctl.spec import Box

    _, art0 = reduced_vehicle
    box = Box(((20, 40), (0, 8), (-np.inf, np.inf), (12, 18)))
    results = {}
    saved = ins.ENGINE
    threads = ins.kernel_threads
    try:
        for engine in ("rows", "rows-1", "table", "numpy", "pred"):
            ins.ENGINE = engine[:4]
            # the row engine on two threads (rounds of 2,048 rows or more),
            # and on one
            ins.kernel_threads = (lambda: 1) if engine == "rows-1" else (lambda: 2)
            art = copy.deepcopy(art0)
            rep = insert(art, ins.obstacle_cells(art, [box]), "stopgap")
            results[engine] = (art.controller.input.copy(), rep)
    finally:
        ins.ENGINE, ins.kernel_threads = saved, threads
    ref, rep = results["rows"]
    assert rep.row_rounds > 0 and rep.switched > 1000
    for engine in ("rows-1", "table", "numpy", "pred"):
        inp, r = results[engine]
        assert (r.row_rounds > 0) == (engine == "rows-1")
        assert np.array_equal(inp, ref), f"{engine}: {np.count_nonzero(inp != ref)} cells differ"
        assert (r.newly_forbidden, r.switched, r.lost_symbol) == (
            rep.newly_forbidden, rep.switched, rep.lost_symbol)


@pytest.mark.property
@prop_settings(80)
@given(case=box_abstractions(max_dims=3, max_count=5), seed=st.integers(0, 2**32 - 1))
def test_full_resolve_fallback_is_the_exact_repair(case, seed):
    """The optimal mode's fallback (a whole re-solve when many cells are
    affected on a large grid) and the local repair give the same controller,
    and both the optimal one (value iteration); forced here on small grids."""
    import symctl.insertion as ins

    ab, target, obstacle = case
    rng = np.random.default_rng(seed)
    H = rng.random(ab.grid.size) < rng.choice([0.05, 0.2])
    lists, cost = brute_successors(ab), brute_costs(ab)
    local = box_artifact(ab, target, obstacle)
    r_local = insert(local, H, "optimal")
    saved = ins.FULL_RESOLVE_FRACTION, ins.FULL_RESOLVE_PAIRS
    ins.FULL_RESOLVE_FRACTION, ins.FULL_RESOLVE_PAIRS = -1.0, 0
    try:
        full = box_artifact(ab, target, obstacle)
        r_full = insert(full, H, "optimal")
    finally:
        ins.FULL_RESOLVE_FRACTION, ins.FULL_RESOLVE_PAIRS = saved
    assert not r_local.full_resolve and r_full.full_resolve
    np.testing.assert_array_equal(local.controller.value, full.controller.value)
    np.testing.assert_array_equal(local.controller.input, full.controller.input)
    check_optimal(full, lists, cost, target & ~H, obstacle | H)
    # the fallback reports the cells whose optimal value grew (the obstacle's
    # own aside): the oracle's values before and after
    ptr, succ = to_csr(lists)
    v0 = value_iteration(ab.grid.size, ab.n_inputs, ptr, succ, cost, target, obstacle)
    v1 = value_iteration(ab.grid.size, ab.n_inputs, ptr, succ, cost, target & ~H, obstacle | H)
    grew = ~np.isclose(v0, v1, rtol=0, atol=1e-9) & (v1 > v0) & ~H
    assert r_full.affected == np.count_nonzero(grew)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(60)
@given(case=box_abstractions(max_dims=3, max_count=6), seed=st.integers(0, 2**32 - 1))
def test_affected_region_stops_past_its_limit(backend, case, seed):
    """``affected_region`` with a ``limit`` (the optimal mode passes the size
    from which a full re-solve is cheaper) decides ``size > limit`` exactly as
    the whole region does, returns the first ``limit + 1`` cells of the whole
    region's order when it stops, and the whole region when it does not."""
    from symctl.kernels.compiled import get

    ab, target, obstacle = case
    N = ab.grid.size
    rng = np.random.default_rng(seed)
    art = box_artifact(ab, target, obstacle)
    H = np.flatnonzero((rng.random(N) < rng.choice([0.05, 0.2, 0.5])) & ~obstacle)
    forbidden = (obstacle | np.isin(np.arange(N), H)).astype(np.uint8)
    arrays = BoxArrays.from_abstraction(ab)
    S, reach = arrays.system(), arrays.reach()
    V = art.controller.value

    with kernel_backend(backend):
        def region(limit):
            inp = art.controller.input.copy()
            return get("insertion").affected_region(S, H, V, inp, forbidden, *reach, limit), inp

        whole, inp_whole = region(N)
        # (the whole region against the definition: it holds every cell whose
        # optimal value grows, by value iteration before and after)
        lists, cost = brute_successors(ab), brute_costs(ab)
        ptr, succ = to_csr(lists)
        Hm = np.zeros(N, bool)
        Hm[H] = True
        v0 = value_iteration(N, ab.n_inputs, ptr, succ, cost, target, obstacle)
        v1 = value_iteration(N, ab.n_inputs, ptr, succ, cost, target & ~Hm, obstacle | Hm)
        grew = np.flatnonzero(~np.isclose(v0, v1, rtol=0, atol=1e-9) & (v1 > v0) & ~Hm)
        assert np.isin(grew, whole).all()
        for limit in {-1, 0, 1, whole.size - 1, whole.size, whole.size + 1,
                      int(rng.integers(0, N + 1))}:
            got, inp = region(limit)
            assert (got.size > limit) == (whole.size > limit)
            if whole.size > limit:
                assert got.size == max(limit + 1, 0)
                np.testing.assert_array_equal(got, whole[:got.size])
            else:
                np.testing.assert_array_equal(got, whole)
                np.testing.assert_array_equal(inp, inp_whole)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("reach", ["table", "per-input"])
@prop_settings(60)
@given(case=box_abstractions(max_dims=3, max_count=12), seed=st.integers(0, 2**32 - 1))
def test_small_repair_on_larger_grids_is_optimal(backend, reach, case, seed):
    """A small repair on grids of up to 12^3 cells (the local re-solve of
    :mod:`symctl.kernels.repair`: bitmaps of the region, counters from a
    summed-area table or from runs, periodic or not; the affected region
    and the re-solve either through the window table of the boxes, where
    it applies, or one predecessor box per input) equals the optimum
    (value iteration), inputs by the synthesis's rule."""
    ab, target, obstacle = case
    N = ab.grid.size
    rng = np.random.default_rng(seed)
    H = np.zeros(N, bool)
    H[rng.choice(N, size=min(N, int(rng.integers(1, 4))), replace=False)] = True
    lists, cost = brute_successors(ab), brute_costs(ab)
    art = box_artifact(ab, target, obstacle)
    with kernel_backend(backend), pytest.MonkeyPatch.context() as mp:
        if reach == "per-input":
            mp.setattr(BoxArrays, "REACH_CLASSES", -1)
        rep = insert(art, H, "optimal")
        assert (art._arrays.reach()[0].size > 0) <= (reach == "table")
    assert not rep.full_resolve
    check_optimal(art, lists, cost, target & ~H, obstacle | H)
