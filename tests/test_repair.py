"""The exact repair's local re-solve (symctl.kernels.repair) against oracles.

The contract of ``repair_box``: given the true values outside a region of
free cells (``V = inf`` inside), it returns the least fixpoint of
``V(x) = min_u g(x, u) + max V(F(x, u))`` on the region.  Any region that
holds every cell whose value changed must give the re-synthesis's values,
so the oracle is a brute-force value iteration of the whole system with the
enlarged obstacle set (``symctl.reference``), written from the definition;
the regions here are the changed cells plus random free cells.  Every way
the kernel can run (the window table of the boxes or one predecessor box
per input; counters from a summed-area table or from runs) must agree, with
numba's kernels and the compiled ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (BACKENDS, box_abstractions, brute_costs, brute_successors, kernel_backend,
                      make_grid, prop_settings, rule_inputs, to_csr)
from hypothesis import assume, given
from hypothesis import strategies as st

from symctl import reference
from symctl.solver import BoxArrays, CsrArrays

_NONE = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 0), np.uint64))


def _kernels():
    from symctl.kernels.compiled import get

    return get("repair")


@pytest.mark.property
@prop_settings(80)
@given(case=box_abstractions(max_dims=3, max_count=6, max_inputs=4))
def test_reach_table_holds_exactly_the_boxes(case):
    """Bit ``u`` of ``tab[k, w]`` is set exactly when the box of class ``k``
    under ``u`` (an available pair) holds the offset ``lo + w`` (modulo the
    count in periodic dimensions), and every available box lies in the
    window ``lo .. hi``."""
    ab = case[0]
    arr = BoxArrays.from_abstraction(ab)
    lo, hi, tab = arr.reach()
    if lo.size == 0:
        assert tab.size == 0
    # (about two thirds of the drawn systems get no table: many classes, or a
    # window that would cover a periodic dimension; those are not examples
    # of the table)
    assume(lo.size > 0)
    n = ab.grid.counts.astype(np.int64)
    per = ab.grid.periodic.astype(bool)
    shape = hi - lo + 1
    assert np.all(shape[per] < n[per])
    C, nu, d = ab.off_lo.shape
    offs = np.stack(np.unravel_index(np.arange(int(np.prod(shape))), tuple(shape)), 1) + lo
    for k in range(C):
        for u in range(nu):
            rel = offs - ab.off_lo[k, u].astype(np.int64)
            rel = np.where(per, rel % n, rel)
            inside = np.all((rel >= 0) & (rel < ab.ext[k, u]), axis=1)
            bit = (tab[k] >> np.uint64(u)) & np.uint64(1)
            want = inside if ab.valid[k, u] else np.zeros_like(inside)
            np.testing.assert_array_equal(bit.astype(bool), want, err_msg=f"class {k}, input {u}")
            if ab.valid[k, u]:
                # the whole box is in the window (all its cells are offsets in it)
                assert inside.sum() == int(np.prod(np.minimum(ab.ext[k, u], np.where(per, n, 1 << 30))))


def test_reach_table_on_a_translation_invariant_grid():
    """One class (every cell moves alike): the table is built, with the
    offsets of the inputs' boxes."""
    from symctl.abstraction import BoxAbstraction

    grid = make_grid(np.zeros(3), np.ones(3), [8, 8, 8], [False, False, True])
    off = np.array([[[-1, -1, 6], [0, -1, -1], [-1, 0, -1], [0, 0, -2]]], dtype=np.int32)
    ext = np.full((1, 4, 3), 2, dtype=np.int32)
    ab = BoxAbstraction(grid=grid, inputs=np.arange(4.0)[:, None], dep_dims=np.zeros(0, np.int64),
                        off_lo=off, ext=ext, valid=np.ones((1, 4), bool),
                        cost_dims=np.zeros(0, np.int64), cost=np.ones((1, 4)),
                        radius=np.zeros((4, 3)))
    lo, hi, tab = BoxArrays.from_abstraction(ab).reach()
    # the periodic offset 6 of 8 is written as -2
    np.testing.assert_array_equal(lo, [-1, -1, -2])
    np.testing.assert_array_equal(hi, [1, 1, 0])
    assert tab.shape == (1, 27)
    # the offset (0, 0, 0) is in the boxes of inputs 1 and 2 only
    w = (0 + 1) * 9 + (0 + 1) * 3 + (0 + 2)
    assert int(tab[0, w]) == 0b0110


@st.composite
def repairs(draw):
    """A random box system, its optimal values, a new obstacle, and a region:
    the cells whose value changed plus random free cells."""
    ab, target, obstacle = draw(box_abstractions(max_dims=3, max_count=7, max_inputs=4))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    N = ab.grid.size
    H = rng.random(N) < draw(st.sampled_from([0.02, 0.1, 0.3]))
    tgt, obs = target & ~H, obstacle | H
    lists, cost = brute_successors(ab), brute_costs(ab)
    ptr, succ = to_csr(lists)
    V = reference.value_iteration(N, ab.n_inputs, ptr, succ, cost, tgt, obs)
    V0 = reference.value_iteration(N, ab.n_inputs, ptr, succ, cost, target, obstacle)
    free = ~(tgt & ~obs) & ~obs
    changed = free & (V != V0)
    extra = free & (rng.random(N) < draw(st.sampled_from([0.0, 0.1, 0.5])))
    region = np.flatnonzero(changed | extra).astype(np.int64)
    return ab, lists, cost, tgt, obs, V, region


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("way", ["table+sat", "table+runs", "per-input"])
@prop_settings(120)
@given(case=repairs())
def test_repair_box_is_the_least_fixpoint(backend, way, case):
    """The region's values equal the value iteration's (bitwise: the same
    float operations), whatever way the kernel runs; the canonical inputs
    of the region are the rule's (the smallest input that attains the
    value)."""
    ab, lists, cost, tgt, obs, Vstar, region = case
    arr = BoxArrays.from_abstraction(ab)
    S = arr.system()
    reach = _NONE if way == "per-input" else arr.reach()
    # (a way through the table needs a system that has one: else it would
    # run the per-input walks again)
    assume(way == "per-input" or reach[0].size > 0)
    sat_limit = 1 << 30 if way == "table+sat" else 0
    V = Vstar.copy()
    V[region] = np.inf
    with kernel_backend(backend):
        K = _kernels()
        done = K.repair_box(S, region, V, *reach, sat_limit, np.zeros(1, np.int64))
        np.testing.assert_array_equal(V, Vstar)
        assert done == int(np.isfinite(Vstar[region]).sum())
        inp = np.full(V.shape[0], 99, dtype=np.int32)
        assert K.canonical_cells(S, region, V, inp) == 0
    want = rule_inputs(ab.n_inputs, lists, cost, Vstar, tgt, obs)
    np.testing.assert_array_equal(inp[region], want[region])
    others = np.ones(V.shape[0], bool)
    others[region] = False
    assert np.all(inp[others] == 99), "canonical_cells wrote outside its cells"


@st.composite
def sat_repairs(draw):
    """Random box systems on which the repair counts with its summed-area
    table: the dynamics read no state (one class), input 0's box is the
    3-cell cube around the cell and every other input's a box of 1 or 2
    cells per dimension inside it, one cell away in one dimension (the
    window of the boxes, 3 cells wide, is input 0's box: the table applies),
    on 1 to 5 non-periodic dimensions;
    a new obstacle and a region as in :func:`repairs` (never empty)."""
    from symctl.abstraction import BoxAbstraction

    d = draw(st.integers(1, 5))
    counts = [draw(st.integers(3, {1: 12, 2: 10, 3: 7}.get(d, 4))) for _ in range(d)]
    nu = draw(st.integers(2, 9))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    off = np.full((1, nu, d), -1, dtype=np.int32)
    ext = np.full((1, nu, d), 3, dtype=np.int32)
    ext[0, 1:] = 1 + (rng.random((nu - 1, d)) < (0.5 if d <= 2 else 0.2))
    off[0, 1:] = np.where(ext[0, 1:] == 2, rng.integers(-1, 1, size=(nu - 1, d)),
                          rng.integers(-1, 2, size=(nu - 1, d)))
    # every input but 0 leaves the cell for sure (a step of one cell in some
    # dimension), so that many cells can reach the target
    step = rng.integers(0, d, size=nu - 1)
    ext[0, 1 + np.arange(nu - 1), step] = 1
    off[0, 1 + np.arange(nu - 1), step] = rng.choice([-1, 1], size=nu - 1)
    valid = np.ones((1, nu), dtype=bool)
    valid[0, 1:] = rng.random(nu - 1) < 0.9
    cost = (rng.integers(1, 5, size=(1, nu)).astype(np.float64) if draw(st.booleans())
            else rng.uniform(0.05, 3.0, size=(1, nu)))
    grid = make_grid(np.zeros(d), np.ones(d), counts, [False] * d)
    ab = BoxAbstraction(grid=grid, inputs=np.arange(nu, dtype=np.float64)[:, None],
                        dep_dims=np.zeros(0, dtype=np.int64), off_lo=off, ext=ext, valid=valid,
                        cost_dims=np.zeros(0, dtype=np.int64), cost=cost, radius=np.zeros((nu, d)))
    N = grid.size
    target = rng.random(N) < draw(st.sampled_from([0.05, 0.2]))
    j = grid.unravel(np.arange(N))[int(rng.integers(d))]
    target |= j == 0
    obstacle = rng.random(N) < draw(st.sampled_from([0.0, 0.1]))
    H = rng.random(N) < draw(st.sampled_from([0.05, 0.2]))
    tgt, obs = target & ~H, obstacle | H
    lists, costs = brute_successors(ab), brute_costs(ab)
    ptr, succ = to_csr(lists)
    V = reference.value_iteration(N, nu, ptr, succ, costs, tgt, obs)
    V0 = reference.value_iteration(N, nu, ptr, succ, costs, target, obstacle)
    free = ~(tgt & ~obs) & ~obs
    region = free & ((V != V0) | (rng.random(N) < draw(st.sampled_from([0.5, 0.9]))))
    if not region.any():
        region[np.flatnonzero(free)[:1]] = True
    return ab, V, np.flatnonzero(region).astype(np.int64)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(100)
@given(case=sat_repairs())
def test_repair_box_with_summed_area_counters(backend, case):
    """The re-solve with the summed-area counters (which the kernel writes
    out for 2 to 4 dimensions and loops over otherwise) against value
    iteration, bitwise, on 1 to 5 dimensions; the table and the counters do
    apply on every example."""
    ab, Vstar, region = case
    if not region.size:  # (every free cell is a target or an obstacle)
        return
    arr = BoxArrays.from_abstraction(ab)
    reach = arr.reach()
    assert reach[0].shape[0] == ab.grid.ndim, "the window table does not apply"
    V = Vstar.copy()
    V[region] = np.inf
    with kernel_backend(backend):
        done = _kernels().repair_box(arr.system(), region, V, *reach, 1 << 30,
                                     np.zeros(1, np.int64))
    np.testing.assert_array_equal(V, Vstar)
    assert done == int(np.isfinite(Vstar[region]).sum())


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(120)
@given(n=st.integers(2, 14), nu=st.integers(1, 4), seed=st.integers(0, 2**32 - 1))
def test_canonical_cells_on_finite_systems(backend, n, nu, seed):
    """On explicit systems: the rule's inputs on random cells, from the
    optimal values."""
    rng = np.random.default_rng(seed)
    lists = [frozenset(rng.integers(0, n, int(rng.integers(0, 4))).tolist())
             for _ in range(n * nu)]
    cost = rng.integers(1, 4, n * nu).astype(float)
    target = rng.random(n) < 0.3
    obstacle = rng.random(n) < 0.1
    ptr, succ = to_csr(lists)
    V = reference.value_iteration(n, nu, ptr, succ, cost, target, obstacle)
    free = ~target & ~obstacle
    cells = np.flatnonzero(free & (rng.random(n) < 0.7)).astype(np.int64)
    inp = np.full(n, 99, dtype=np.int32)
    with kernel_backend(backend):
        assert _kernels().canonical_cells(CsrArrays(n, nu, ptr, succ, cost).system(), cells, V,
                                          inp) == 0
    np.testing.assert_array_equal(inp[cells],
                                  rule_inputs(nu, lists, cost, V, target, obstacle)[cells])


def test_canonical_cells_reports_a_value_no_input_attains():
    """A finite value that is not the fixpoint's (a bug upstream) is counted,
    not hidden."""
    lists = [frozenset([1]), frozenset([1])]
    ptr, succ = to_csr(lists)
    S = CsrArrays(2, 1, ptr, succ, np.ones(2)).system()
    V = np.array([5.0, 0.0])  # the fixpoint has V(0) = 1
    inp = np.zeros(2, dtype=np.int32)
    assert _kernels().canonical_cells(S, np.array([0], np.int64), V, inp) == 1
    assert inp[0] == -1
