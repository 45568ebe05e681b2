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
  allowed pair of the patched controller reaches the new obstacle.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import box_abstractions, brute_successors, prop_settings, to_csr
from symctl.safety import shrink, solve_safety
from symctl.solver import BoxArrays, CsrArrays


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
def finite_games(draw):
    n = draw(st.integers(1, 24))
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


@pytest.mark.property
@prop_settings(300)
@given(finite_games())
def test_finite_safety_equals_greatest_fixpoint(game):
    n, nu, lists, safe, _ = game
    ctrl = solve_safety(csr(n, nu, lists), safe)
    want = gfp_oracle(n, nu, lists, safe)
    assert np.array_equal(ctrl.allowed, want)
    check_invariant(ctrl, nu, lists)
    assert not (ctrl.winning & ~safe).any()


@pytest.mark.property
@prop_settings(250)
@given(box_abstractions())
def test_box_safety_equals_greatest_fixpoint(case):
    ab, target, obstacle = case
    lists = brute_successors(ab)
    n, nu = ab.grid.size, ab.n_inputs
    safe = ~obstacle
    ctrl = solve_safety(BoxArrays.from_abstraction(ab), safe)
    assert np.array_equal(ctrl.allowed, gfp_oracle(n, nu, lists, safe))
    check_invariant(ctrl, nu, lists)


@pytest.mark.property
@prop_settings(300)
@given(finite_games())
def test_shrink_is_alg1_and_equals_resynthesis(game):
    n, nu, lists, safe, H = game
    arr = csr(n, nu, lists)
    ctrl = solve_safety(arr, safe)
    new, lost = shrink(arr, ctrl, H)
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
@given(box_abstractions(max_dims=2))
def test_box_shrink_equals_resynthesis(case):
    ab, target, obstacle = case
    arr = BoxArrays.from_abstraction(ab)
    safe = ~obstacle
    H = np.random.default_rng(ab.grid.size).random(ab.grid.size) < 0.15
    ctrl = solve_safety(arr, safe)
    new, _ = shrink(arr, ctrl, H)
    assert np.array_equal(new.allowed, solve_safety(arr, safe & ~H).allowed)


def test_controller_views():
    # 0 -> {1}, 1 -> {1} (u0) or {2} (u1), 2 unsafe
    lists = [frozenset({1}), frozenset(), frozenset({1}), frozenset({2}), frozenset({2}),
             frozenset({2})]
    ctrl = solve_safety(csr(3, 2, lists), np.array([True, True, False]))
    assert ctrl.allowed.tolist() == [[True, False], [True, False], [False, False]]
    assert ctrl.input.tolist() == [0, 0, -1]
    assert ctrl.value.tolist() == [0.0, 0.0, np.inf]
