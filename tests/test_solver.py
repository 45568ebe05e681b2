"""The worst-case optimal reach-avoid solvers (symctl.solver).

Proves, against brute-force oracles written from the contract:

* ``solve_finite`` equals the min-max value iteration of
  ``symctl.reference`` on hundreds of random finite systems (winning set
  exactly, values to 1e-9), and its winning set equals the attractor of the
  reach-avoid game;
* ``solve_boxes`` on random factored box abstractions (periodic wrap,
  borders, dependent dimensions, failing pairs) equals the value iteration on
  the explicitly expanded boxes;
* every result satisfies the closed-loop guarantee (chosen successors are
  winning, the value decreases by at least the step cost), the Bellman
  equation, and the input conventions (-2 target, -1 none);
* the box solver and the old generic kernel (``engine="legacy"``) give the
  same values to the last bit, equal to the value iteration's to the last bit
  (the floating-point fixpoint is unique), on random box abstractions (small
  and large boxes: one- and two-byte counters) and random finite systems, and
  the same controller on every small spec in ``specs/``;
* the inputs follow the documented rule, checked against a brute-force
  oracle written from it: mu(x) is the smallest input u with
  ``g(x, u) + max V(F(x, u)) == V(x)``; ties included.
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, event, given
from hypothesis import strategies as st

from conftest import (BACKENDS, attractor, box_abstractions, brute_costs, brute_successors,
                      check_controller, kernel_backend, make_grid, prop_settings, rule_inputs,
                      to_csr)
from symctl import reference
from symctl.abstraction import BoxAbstraction
from symctl.solver import (NO_INPUT, TARGET, BoxArrays, CsrArrays, canonical_inputs, solve,
                           solve_boxes, solve_finite)
from symctl.sets import region_mask
from symctl.spec import load_spec

SPECS = Path(__file__).resolve().parent.parent / "specs"


# ---------------------------------------------------------------- finite systems
@st.composite
def finite_systems(draw):
    n = draw(st.integers(1, 20))
    nu = draw(st.integers(1, 4))
    p_empty = draw(st.sampled_from([0.0, 0.2, 0.5]))
    lists = []
    for _ in range(n * nu):
        if draw(st.floats(0, 1)) < p_empty:
            lists.append(frozenset())   # input unavailable
        else:
            lists.append(frozenset(draw(st.lists(st.integers(0, n - 1), min_size=1,
                                                 max_size=min(n, 4)))))
    kind = draw(st.sampled_from(["unit", "integer", "real", "wide"]))
    if kind == "unit":
        cost = [1.0] * (n * nu)
    elif kind == "integer":
        cost = [float(c) for c in draw(st.lists(st.integers(1, 5), min_size=n * nu,
                                                max_size=n * nu))]
    elif kind == "real":
        cost = draw(st.lists(st.floats(0.01, 10.0), min_size=n * nu, max_size=n * nu))
    else:
        cost = draw(st.lists(st.sampled_from([1e-3, 0.1, 1.0, 7.5, 1e3]), min_size=n * nu,
                             max_size=n * nu))
    target = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    obstacle = draw(st.lists(st.sampled_from([False, False, False, True]), min_size=n,
                             max_size=n))
    return n, nu, lists, np.array(cost), np.array(target), np.array(obstacle)


def _compare_with_vi(n, nu, lists, cost, target, obstacle, ctrl):
    ptr, succ = to_csr(lists)
    V = reference.value_iteration(n, nu, ptr, succ, cost, target, obstacle)
    assert np.array_equal(np.isfinite(ctrl.value), np.isfinite(V)), "winning sets differ"
    fin = np.isfinite(V)
    np.testing.assert_allclose(ctrl.value[fin], V[fin], rtol=1e-9, atol=1e-9)
    assert np.array_equal(np.isfinite(V), attractor(n, nu, lists, target, obstacle))


@pytest.mark.property
@prop_settings(220)
@given(finite_systems())
def test_solve_finite_equals_value_iteration(system):
    n, nu, lists, cost, target, obstacle = system
    ptr, succ = to_csr(lists)
    ctrl = solve_finite(CsrArrays(n, nu, ptr, succ, cost), target, obstacle)
    assert ctrl.value.shape == (n,) and ctrl.input.shape == (n,)
    _compare_with_vi(n, nu, lists, cost, target, obstacle, ctrl)
    check_controller(ctrl, nu, lists, cost, target, obstacle)


def test_solve_finite_does_not_modify_inputs():
    lists = [frozenset({1}), frozenset({1, 2}), frozenset({2})]
    ptr, succ = to_csr(lists)
    arr = CsrArrays(3, 1, ptr, succ, np.array([1.0, 2.0, 1.0]))
    target = np.array([False, False, True])
    obstacle = np.array([False, False, False])
    t0, o0 = target.copy(), obstacle.copy()
    solve_finite(arr, target, obstacle)
    assert np.array_equal(target, t0) and np.array_equal(obstacle, o0)


def test_target_inside_obstacle_is_not_a_target():
    # 0 -> 1 -> 2; 1 is both target and obstacle, 2 is a target
    lists = [frozenset({1}), frozenset({2}), frozenset({2})]
    ptr, succ = to_csr(lists)
    ctrl = solve_finite(CsrArrays(3, 1, ptr, succ, np.ones(3)),
                        np.array([False, True, True]), np.array([False, True, False]))
    assert not np.isfinite(ctrl.value[0]) and not np.isfinite(ctrl.value[1])
    assert ctrl.input[1] == NO_INPUT and ctrl.input[2] == TARGET and ctrl.value[2] == 0


def test_docs_fig3_example():
    """The worked example of docs/spec-format.md (Example 2), whose optimal
    costs the document states: 1: 1 (a), 2: 2 (a), 0: 3 (a), 3: 3 (b)."""
    text = """\
symctl: 1
name: fig3
kind: finite
states: 6
inputs: [a, b]
transitions:
  0: {a: [1, 2], b: [3]}
  1: {a: [4], b: [1, 5]}
  2: {a: [4, 1]}
  3: {a: [3], b: [2]}
targets: [4]
obstacles: [5]
cost: {0: {b: 3}}
"""
    spec = load_spec(text)
    ctrl = solve_finite(CsrArrays.from_spec(spec), spec.targets, spec.obstacles)
    assert ctrl.value.tolist() == [3.0, 1.0, 2.0, 3.0, 0.0, np.inf]
    assert ctrl.input.tolist() == [0, 0, 0, 1, TARGET, NO_INPUT]


# ---------------------------------------------------------------- box abstractions
def test_brute_successors_equal_reference_expansion():
    """The test's own expansion of boxes agrees with reference.expand_boxes
    (so the box tests below do not rest on either alone)."""
    rng = np.random.default_rng(0)
    for _ in range(40):
        ab = _fixed_abstraction(rng)
        ptr, succ = reference.expand_boxes(ab)
        mine = brute_successors(ab)
        for p, s in enumerate(mine):
            assert sorted(s) == succ[ptr[p]:ptr[p + 1]].tolist(), f"pair {p}"
        np.testing.assert_array_equal(reference.pair_costs(ab), brute_costs(ab))


def _fixed_abstraction(rng):
    """A deterministic random abstraction (for the non-hypothesis test)."""
    d = int(rng.integers(1, 4))
    counts = rng.integers(2, 6, size=d)
    periodic = rng.random(d) < 0.5
    dep = np.flatnonzero(rng.random(d) < 0.5)
    cdims = np.flatnonzero(rng.random(d) < 0.5)
    nu = int(rng.integers(1, 4))
    n_class = int(np.prod(counts[dep])) if len(dep) else 1
    n_cc = int(np.prod(counts[cdims])) if len(cdims) else 1
    ext = rng.integers(1, 4, size=(n_class, nu, d))
    ext = np.where(periodic, np.minimum(ext, counts), ext)
    off = rng.integers(-4, 4, size=(n_class, nu, d))
    ab = BoxAbstraction(grid=make_grid(np.zeros(d), np.ones(d), counts, periodic),
                        inputs=np.zeros((nu, 1)), dep_dims=dep.astype(np.int64),
                        off_lo=off.astype(np.int32), ext=ext.astype(np.int32),
                        valid=rng.random((n_class, nu)) < 0.8, cost_dims=cdims.astype(np.int64),
                        cost=rng.uniform(0.5, 2, size=(n_cc, nu)), radius=np.zeros((nu, d)))
    return ab


def test_solve_boxes_no_predecessors_at_the_end():
    """1-D, 4 cells, f reads x: cells 0..3 go to 0, 2, 2, 1 -- the last
    cell has no predecessor (empty trailing groups of the factored inverse
    used to crash BoxArrays.system()).  Nothing is a target: nothing wins."""
    ab = _line_abstraction([0, 1, 0, -2])
    ctrl = _solve_boxes_checked(ab, np.zeros(4, bool), np.zeros(4, bool))
    assert not np.isfinite(ctrl.value).any()


def test_solve_boxes_no_predecessors_at_the_end_with_target():
    ab = _line_abstraction([0, 1, 0, -2])   # 0->0, 1->2, 2->2, 3->1
    target = np.array([False, False, True, False])
    ctrl = _solve_boxes_checked(ab, target, np.zeros(4, bool))
    # 3 -> 1 -> 2: values 2, 1, 0; 0 loops forever
    assert ctrl.value.tolist() == [np.inf, 1.0, 0.0, 2.0]


def _line_abstraction(offsets):
    n = len(offsets)
    return BoxAbstraction(grid=make_grid([0.0], [1.0], [n], [False]), inputs=np.zeros((1, 1)),
                          dep_dims=np.array([0]), off_lo=np.array(offsets, np.int32).reshape(n, 1, 1),
                          ext=np.ones((n, 1, 1), np.int32), valid=np.ones((n, 1), bool),
                          cost_dims=np.zeros(0, np.int64), cost=np.ones((1, 1)),
                          radius=np.zeros((1, 1)))


def _wins_outside_target(case):
    """Whether a case of :func:`box_abstractions` has a winning cell outside
    the target (by the attractor oracle): else the closed-loop and Bellman
    checks of :func:`check_controller` have no cell to look at."""
    ab, target, obstacle = case
    win = attractor(ab.grid.size, ab.n_inputs, brute_successors(ab), target, obstacle)
    return bool((win & ~target).any())


@st.composite
def reach_boxes(draw, **kw):
    """:func:`box_abstractions` (``kw``) with a winning cell outside the
    target (the others are rejected: about half), but for 1 in 10 examples
    drawn as they are (where nothing but the target may win: the
    conventions alone)."""
    raw = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).random() < 0.1
    case = draw(box_abstractions(**kw))
    wins = _wins_outside_target(case)
    assume(raw or wins)
    event("wins outside the target" if wins else "wins only the target")
    return case


def _solve_boxes_checked(ab, target, obstacle):
    ctrl = solve_boxes(BoxArrays.from_abstraction(ab), target, obstacle)
    lists = brute_successors(ab)
    check_controller(ctrl, ab.n_inputs, lists, brute_costs(ab), target, obstacle)
    return ctrl


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(250)
@given(case=reach_boxes())
def test_solve_boxes_equals_value_iteration(backend, case):
    ab, target, obstacle = case
    g = ab.grid
    nu = ab.n_inputs
    lists = brute_successors(ab)
    cost = brute_costs(ab)
    with kernel_backend(backend):
        ctrl = solve_boxes(BoxArrays.from_abstraction(ab), target, obstacle)
    assert ctrl.value.shape == (g.size,)
    _compare_with_vi(g.size, nu, lists, cost, target, obstacle, ctrl)
    check_controller(ctrl, nu, lists, cost, target, obstacle)


@pytest.mark.property
@prop_settings(40)
@given(reach_boxes(max_dims=2, max_count=5))
def test_box_arrays_are_reusable(case):
    """Solving twice with the same BoxArrays (cached inverse) gives the same
    result, and the arrays of the abstraction are not modified."""
    ab, target, obstacle = case
    before = (ab.off_lo.copy(), ab.ext.copy(), ab.valid.copy(), ab.cost.copy())
    arr = BoxArrays.from_abstraction(ab)
    c1 = solve_boxes(arr, target, obstacle)
    c2 = solve_boxes(arr, target, obstacle)
    np.testing.assert_array_equal(c1.value, c2.value)
    np.testing.assert_array_equal(c1.input, c2.input)
    for a, b in zip(before, (ab.off_lo, ab.ext, ab.valid, ab.cost)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_solve_boxes_on_tiny_specs(tiny_abstractions):
    """Closed-loop guarantee and VI agreement on a real abstraction
    (bicycle-small: non-periodic heading, failing borders, obstacles)."""
    spec, ab = tiny_abstractions("bicycle-small")
    g = ab.grid
    target = g.union_mask(spec.targets, inner=True)
    obstacle = g.union_mask(spec.obstacles, inner=False)
    ctrl = solve_boxes(BoxArrays.from_abstraction(ab), target, obstacle)
    ptr, succ = reference.expand_boxes(ab)
    lists = [frozenset(succ[ptr[p]:ptr[p + 1]].tolist()) for p in range(len(ptr) - 1)]
    cost = reference.pair_costs(ab)
    assert (np.isfinite(ctrl.value) & ~target).sum() > 0, "expected a non-trivial controller"
    check_controller(ctrl, ab.n_inputs, lists, cost, target, obstacle)
    V = reference.value_iteration(g.size, ab.n_inputs, ptr, succ, cost, target, obstacle)
    assert np.array_equal(np.isfinite(V), np.isfinite(ctrl.value))
    fin = np.isfinite(V)
    np.testing.assert_allclose(ctrl.value[fin], V[fin], rtol=1e-9)



# ---------------------------------------------------------------- engines and the input rule
def _engines_agree(arr, n, nu, lists, cost, target, obstacle):
    new = solve(arr, target, obstacle)
    old = solve(arr, target, obstacle, engine="legacy")
    assert np.array_equal(new.value, old.value), "values differ between the engines"
    assert np.array_equal(new.input, old.input), "inputs differ between the engines"
    ptr, succ = to_csr(lists)
    V = reference.value_iteration(n, nu, ptr, succ, cost, target, obstacle)
    assert np.array_equal(new.value, V), "values differ from the value iteration's"
    np.testing.assert_array_equal(new.input, rule_inputs(nu, lists, cost, V, target, obstacle))
    return new


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(250)
@given(case=reach_boxes())
def test_box_engines_agree_bitwise_and_follow_the_rule(backend, case):
    ab, target, obstacle = case
    with kernel_backend(backend):
        _engines_agree(BoxArrays.from_abstraction(ab), ab.grid.size, ab.n_inputs,
                       brute_successors(ab), brute_costs(ab), target, obstacle)


@pytest.mark.property
@prop_settings(60)
@given(reach_boxes(max_dims=2, max_count=5, long_dim=True))
def test_box_engines_agree_on_long_rows(case):
    """A dimension the dynamics do not read of 60-150 cells: runs of
    predecessors that span several words of the active bitmap."""
    ab, target, obstacle = case
    _engines_agree(BoxArrays.from_abstraction(ab), ab.grid.size, ab.n_inputs,
                   brute_successors(ab), brute_costs(ab), target, obstacle)


@pytest.mark.property
@prop_settings(200)
@given(finite_systems())
def test_finite_engines_agree_bitwise_and_follow_the_rule(system):
    n, nu, lists, cost, target, obstacle = system
    ptr, succ = to_csr(lists)
    _engines_agree(CsrArrays(n, nu, ptr, succ, cost), n, nu, lists, cost, target, obstacle)


def test_large_boxes_use_two_byte_counters():
    """Boxes of more than 255 cells: two-byte counters, the same results as
    the old kernel and the value iteration."""
    rng = np.random.default_rng(7)
    counts, nu = (40, 40), 3
    ext = rng.integers(15, 18, size=(1, nu, 2)).astype(np.int32)
    off = np.empty((1, nu, 2), np.int32)
    off[..., 0] = -(ext[..., 0] - 1) // 2 + rng.integers(-2, 3, size=(1, nu))  # periodic
    off[..., 1] = rng.integers(1, 3, size=(1, nu))    # the box lies above the cell
    ab = BoxAbstraction(grid=make_grid(np.zeros(2), np.ones(2), counts, [True, False]),
                        inputs=np.zeros((nu, 1)), dep_dims=np.zeros(0, np.int64),
                        off_lo=off, ext=ext, valid=np.ones((1, nu), bool),
                        cost_dims=np.zeros(0, np.int64), cost=rng.uniform(0.5, 2, (1, nu)),
                        radius=np.zeros((nu, 2)))
    N = ab.grid.size
    j1 = ab.grid.unravel(np.arange(N))[1]
    target = j1 >= 20
    obstacle = (rng.random(N) < 0.01) & (j1 < 20)
    arr = BoxArrays.from_abstraction(ab)
    assert 255 < int(arr.layout()[4].max()) <= 65535
    ctrl = _engines_agree(arr, N, nu, brute_successors(ab), brute_costs(ab), target, obstacle)
    assert (np.isfinite(ctrl.value) & ~target).sum() > 100


def test_huge_boxes_use_four_byte_counters():
    """A box of 65,536 cells (four-byte counters): a periodic line of 65,537
    cells whose one input sends every cell to all the others.  The target is
    every cell but one, ``z``: ``z`` reaches it in one step, ``V(z) = g``,
    and every other cell is a target."""
    n = 65537
    ab = BoxAbstraction(grid=make_grid([0.0], [1.0], [n], [True]), inputs=np.zeros((1, 1)),
                        dep_dims=np.zeros(0, np.int64), off_lo=np.ones((1, 1, 1), np.int32),
                        ext=np.full((1, 1, 1), n - 1, np.int32), valid=np.ones((1, 1), bool),
                        cost_dims=np.zeros(0, np.int64), cost=np.full((1, 1), 0.75),
                        radius=np.zeros((1, 1)))
    z = 12345
    target = np.ones(n, bool)
    target[z] = False
    arr = BoxArrays.from_abstraction(ab)
    assert int(arr.layout()[4].max()) > 65535
    ctrl = solve(arr, target, np.zeros(n, bool))
    assert ctrl.value[z] == 0.75 and ctrl.input[z] == 0
    assert np.all(ctrl.value[target] == 0) and np.all(ctrl.input[target] == TARGET)


def _tie_line(values):
    text = f"""\
symctl: 1
name: tie
states: [{{name: x, lower: 0, upper: 21, width: 1}}]
inputs: [{{name: u, values: {values}}}]
sampling_time: 1
growth_bound: {{}}
dynamics: {{x: u}}
target: [{{x: [0, 2]}}, {{x: [19, 21]}}]
"""
    from symctl.abstraction import build_abstraction

    spec = load_spec(text)
    ab = build_abstraction(spec)
    return ab, ab.grid.union_mask(spec.targets, inner=True), np.zeros(ab.grid.size, bool)


@pytest.mark.parametrize("values", [[1.5, -1.5], [-1.5, 1.5]])
def test_ties_go_to_the_smallest_input(values):
    """docs/specs.md's reproduction: on a line with targets at both ends the
    middle cell has the same value under both inputs; by the rule it gets
    input 0 whatever the order of the values (the old kernel kept the pair
    that finished first, input 1 with the first order)."""
    ab, target, obstacle = _tie_line(values)
    lists, cost = brute_successors(ab), brute_costs(ab)
    for engine in ("auto", "legacy"):
        ctrl = solve(BoxArrays.from_abstraction(ab), target, obstacle, engine=engine)
        V = ctrl.value
        ties = [x for x in range(ab.grid.size) if np.isfinite(V[x]) and not target[x]
                and sum(bool(lists[x * 2 + u]) and cost[x * 2 + u] + max(V[y] for y in
                        lists[x * 2 + u]) == V[x] for u in range(2)) == 2]
        assert 10 in ties
        np.testing.assert_array_equal(ctrl.input, rule_inputs(2, lists, cost, V, target,
                                                              obstacle))


def test_finite_tie_goes_to_the_smallest_input():
    """docs/specs.md's finite reproduction: state 3 has the value 2 under both
    inputs and gets input 0."""
    spec = load_spec("symctl: 1\nname: t\nkind: finite\nstates: 5\ninputs: 2\n"
                     "transitions: {1: {0: [0]}, 2: {0: [0]}, 3: {0: [2], 1: [1]}}\n"
                     "targets: [0]\n")
    for engine in ("auto", "legacy"):
        ctrl = solve(CsrArrays.from_spec(spec), spec.targets, spec.obstacles, engine=engine)
        assert ctrl.value[3] == 2.0 and ctrl.input[3] == 0


def test_canonical_inputs_refuses_a_value_that_is_not_the_fixpoint():
    """The rule needs the fixpoint: a value that no input attains is a bug,
    reported, not turned into a silent -1."""
    ab = _line_abstraction([0, 1, 0, -2])   # 0->0, 1->2, 2->2, 3->1
    target = np.array([False, False, True, False])
    arr = BoxArrays.from_abstraction(ab)
    ctrl = solve(arr, target, np.zeros(4, bool))
    V = ctrl.value.copy()
    V[3] += 0.5
    with pytest.raises(RuntimeError, match="no input attains"):
        canonical_inputs(arr, V, target, np.zeros(4, bool))


def test_unknown_engine_is_an_error():
    ab = _line_abstraction([0, 1, 0, -2])
    with pytest.raises(ValueError, match="engine"):
        solve(BoxArrays.from_abstraction(ab), np.ones(4, bool), np.zeros(4, bool), engine="x")


_SMALL_SPECS = ["fig3.yaml", "tiny/bicycle-small.yaml", "tiny/demo.yaml", "tiny/uav-small.yaml",
                "tiny/vehicle-small.yaml", "tiny/noisy-corridor.yaml"]
_MEDIUM_SPECS = ["tiny/vehicle-reduced.yaml", "uav/a1.yaml",
                 "uav/a2.yaml", "uav/a3.yaml", "uav/a4.yaml", "uav/base.yaml", "uav/base1.yaml",
                 "uav/base2.yaml", "scots/vehicle.yaml"]


#: Safety games (objective: safety) have no reach-avoid solve: tests/test_safety.py
#: and tests/test_scots.py.
_SAFETY_SPECS = ["tiny/dcdc-small.yaml", "scots/dcdc.yaml"]


def test_every_spec_is_listed():
    """Each spec under specs/ is compared here or (the large ones, minutes)
    in the solver benchmark (bench/solver.py); the safety games elsewhere."""
    heavy = {"vehicle.yaml", "bench/aircraft-box.yaml", "scots/aircraft.yaml"}
    have = {str(p.relative_to(SPECS)) for p in SPECS.rglob("*.yaml")
            if p.parent.name != "mission"}
    assert have == set(_SMALL_SPECS) | set(_MEDIUM_SPECS) | heavy | set(_SAFETY_SPECS)


def _spec_engines_agree(name):
    from symctl.abstraction import build_abstraction

    spec = load_spec(SPECS / name)
    if spec.kind == "finite":
        arr = CsrArrays.from_spec(spec)
        target, obstacle = spec.targets.astype(bool), spec.obstacles.astype(bool)
        lists = [frozenset(arr.succ[arr.succ_ptr[p]:arr.succ_ptr[p + 1]].tolist())
                 for p in range(arr.succ_ptr.size - 1)]
        nu, cost = arr.n_inputs, arr.cost
    else:
        ab = build_abstraction(spec)
        g = ab.grid
        z = ab.measurement_error
        target = region_mask(g, spec.targets, inner=True, margin=z)
        obstacle = region_mask(g, spec.obstacles, inner=False, margin=z)
        arr = BoxArrays.from_abstraction(ab)
        lists = None
        if g.size * ab.n_inputs <= 100_000:
            ptr, succ = reference.expand_boxes(ab)
            lists = [frozenset(succ[ptr[p]:ptr[p + 1]].tolist()) for p in range(ptr.size - 1)]
            nu, cost = ab.n_inputs, reference.pair_costs(ab)
    new = solve(arr, target, obstacle)
    old = solve(arr, target, obstacle, engine="legacy")
    assert np.array_equal(new.value, old.value), f"{name}: values differ"
    assert np.array_equal(new.input, old.input), f"{name}: inputs differ"
    if name != "tiny/vehicle-small.yaml":   # (by design: nothing outside the target wins)
        assert (np.isfinite(new.value) & ~target).any(), f"{name}: expected a non-trivial controller"
    if lists is not None:
        np.testing.assert_array_equal(new.input, rule_inputs(nu, lists, cost, new.value, target,
                                                             obstacle))


@pytest.mark.parametrize("name", _SMALL_SPECS)
def test_small_specs_same_controller_as_the_old_solver(name):
    _spec_engines_agree(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", _MEDIUM_SPECS)
def test_medium_specs_same_controller_as_the_old_solver(name):
    _spec_engines_agree(name)


@pytest.mark.property
@given(st.lists(st.integers(1, 7), min_size=1, max_size=4), st.data())
def test_grid_index_and_cell_coords_equal_unravel(counts, data):
    # oracle: numpy's unravel_index of every flat cell id
    from symctl.abstraction import subgrid_coords
    from symctl.solver import grid_index

    stride = data.draw(st.lists(st.integers(0, 50), min_size=len(counts), max_size=len(counts)))
    N = int(np.prod(counts))
    idx = np.array(np.unravel_index(np.arange(N), tuple(counts)))  # (d, N)
    got = grid_index(np.array(counts), np.array(stride))
    assert got.dtype == np.int32 and got.shape == (N,)
    assert np.array_equal(got, (idx * np.array(stride)[:, None]).sum(axis=0))
    co = subgrid_coords(np.array(counts), range(len(counts)), np.int32)
    assert co.dtype == np.int32 and co.shape == (N, len(counts))
    assert np.array_equal(co, idx.T)


@pytest.mark.property
@prop_settings(60)
@given(seed=st.integers(0, 2**32 - 1), nt=st.integers(0, 3), dtype=st.sampled_from(
    [np.uint8, np.uint16, np.int32]))
def test_init_counters_equal_the_definition(seed, nt, dtype):
    """The box solver's initial counters (``kernels.boxsolve.init_counters``)
    against their definition written with numpy: pair ``(k, t, u)`` holds
    ``vol[k, u]`` where every translation index ``t_b`` lies in ``[tlo,
    thi]`` of ``(k, u, b)`` (empty ranges included), else 0."""
    from symctl.kernels import boxsolve

    rng = np.random.default_rng(seed)
    C, nu = int(rng.integers(1, 5)), int(rng.integers(1, 7))
    tcount = rng.integers(1, 6, size=max(nt, 1)).astype(np.int64)
    T = int(np.prod(tcount[:nt])) if nt else 1
    lo = rng.integers(-1, 6, size=(C, nu, max(nt, 1)))
    hi = lo + rng.integers(-2, 6, size=lo.shape)
    tlo, thi = lo.astype(np.int32).reshape(-1), hi.astype(np.int32).reshape(-1)
    vol = rng.integers(0, np.iinfo(dtype).max if dtype != np.int32 else 10**6,
                       size=(C, nu)).astype(np.int64)
    cnt = np.full(C * T * nu, 7, dtype=dtype)
    boxsolve.init_counters(vol, tcount, tlo, thi, nt, T, cnt)
    if nt:
        tj = np.indices(tuple(tcount[:nt])).reshape(nt, -1).T  # (T, nt), row-major
        ok = np.all((tj[None, :, None, :] >= lo[:, None, :, :nt])
                    & (tj[None, :, None, :] <= hi[:, None, :, :nt]), axis=3)  # (C, T, nu)
    else:
        ok = np.ones((C, 1, nu), dtype=bool)
    want = np.where(ok, vol[:, None, :], 0).astype(dtype).reshape(-1)
    assert np.array_equal(cnt, want)


@pytest.mark.property
@given(st.lists(st.integers(1, 5), min_size=1, max_size=4), st.data())
def test_packed_cost_classes_sum_to_every_cells_cost_class(counts, data):
    # the box solver reads a cell's cost class as packed[t] + packed[T + k]
    # (x = k * T + t in its internal layout); the definition: the class of the
    # cell's grid indices, sum_i j_i * stride_i, moved to the internal order
    from symctl.solver import grid_index, packed_cost_classes

    d = len(counts)
    counts = np.array(counts, dtype=np.int64)
    dep_mask = np.array(data.draw(st.lists(st.booleans(), min_size=d, max_size=d)))
    cdims = [i for i in range(d) if data.draw(st.booleans())]
    stride = np.zeros(d, dtype=np.int64)
    s = 1
    for i in reversed(cdims):
        stride[i] = s
        s *= counts[i]
    dep, trans = np.flatnonzero(dep_mask), np.flatnonzero(~dep_mask)
    packed = packed_cost_classes(counts, stride, dep, trans)
    T = int(np.prod(counts[trans]))
    C = int(np.prod(counts[dep]))
    assert packed.shape == (T + C,) and packed.dtype == np.int32
    internal = grid_index(counts, stride).reshape(tuple(counts)).transpose(
        np.concatenate([dep, trans])).reshape(-1)
    x = np.arange(C * T)
    np.testing.assert_array_equal(packed[x % T] + packed[T + x // T], internal)
