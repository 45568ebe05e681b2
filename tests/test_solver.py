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
  equation, and the input conventions (-2 target, -1 none).
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import (attractor, box_abstractions, brute_costs, brute_successors,
                      check_controller, make_grid, prop_settings, to_csr)
from symctl import reference
from symctl.abstraction import BoxAbstraction
from symctl.solver import NO_INPUT, TARGET, BoxArrays, CsrArrays, solve_boxes, solve_finite
from symctl.spec import load_spec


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


def _solve_boxes_checked(ab, target, obstacle):
    ctrl = solve_boxes(BoxArrays.from_abstraction(ab), target, obstacle)
    lists = brute_successors(ab)
    check_controller(ctrl, ab.n_inputs, lists, brute_costs(ab), target, obstacle)
    return ctrl


@pytest.mark.property
@prop_settings(250)
@given(box_abstractions())
def test_solve_boxes_equals_value_iteration(case):
    ab, target, obstacle = case
    g = ab.grid
    nu = ab.n_inputs
    lists = brute_successors(ab)
    cost = brute_costs(ab)
    ctrl = solve_boxes(BoxArrays.from_abstraction(ab), target, obstacle)
    assert ctrl.value.shape == (g.size,)
    _compare_with_vi(g.size, nu, lists, cost, target, obstacle, ctrl)
    check_controller(ctrl, nu, lists, cost, target, obstacle)


@pytest.mark.property
@prop_settings(40)
@given(box_abstractions(max_dims=2, max_count=5))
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
