"""symctl.verification's engines: the numba kernels of symctl.kernels.verify
against the numpy reference and against the definition.

* the pair checks (fail, max V over the successors, all successors in a
  mask) of both engines agree bit for bit, and with sets built from the
  definition (:func:`conftest.brute_successors`; CSR lists), on random
  factored box abstractions (periodic wrap with offsets several periods away,
  boxes leaving the domain, invalid pairs, random values with ``inf``, with
  and without a mask, random pairs and out-of-range ones) and random finite
  systems;
* a whole ``verify`` gives the same report with either engine, on
  synthesized controllers and on damaged ones (reach-avoid and safety, box
  and finite systems), and the damage is found;
* ``engine="auto"`` stays on numpy for small work; bad tables the file
  validation admits (extreme offsets, extents capped at ``counts + 1``) do not
  crash the kernels.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import (BACKENDS, box_abstractions, brute_costs, brute_successors, kernel_backend,
                      make_grid, prop_settings, to_csr)
from hypothesis import given
from hypothesis import strategies as st

from symctl import verification as VF
from symctl.abstraction import BoxAbstraction
from symctl.artifact import Artifact
from symctl.errors import InputError
from symctl.safety import SafetyPolicy, solve_safety
from symctl.solver import BoxArrays, CsrArrays, solve


def _box_art(ab, target=None, obstacle=None, ctrl=None):
    N = ab.grid.size
    return Artifact(kind="ode", name="t", spec_text="", abstraction=ab, system=None,
                    state_names=tuple(ab.grid.names), input_names=("u",),
                    target=np.zeros(N, bool) if target is None else target,
                    obstacle=np.zeros(N, bool) if obstacle is None else obstacle,
                    controller=ctrl)


def _csr_art(n, nu, lists, cost, target=None, obstacle=None, ctrl=None):
    ptr, succ = to_csr(lists)
    return Artifact(kind="finite", name="t", spec_text="", abstraction=None,
                    system=CsrArrays(n, nu, ptr, succ, cost),
                    state_names=tuple(map(str, range(n))), input_names=tuple(map(str, range(nu))),
                    target=np.zeros(n, bool) if target is None else target,
                    obstacle=np.zeros(n, bool) if obstacle is None else obstacle,
                    controller=ctrl)


def _random_values(rng, n):
    """Values >= 0 with ties, zeros and infinities (what a file may hold)."""
    V = np.where(rng.random(n) < 0.5, rng.integers(0, 4, n).astype(float),
                 rng.uniform(0, 10, n))
    V[rng.random(n) < rng.choice([0.0, 0.2, 0.6])] = np.inf
    return V


def _random_pairs(rng, n, nu):
    """Every pair in order, then random pairs (repeats included)."""
    m = int(rng.integers(0, 3 * n * nu + 1))
    cells = np.concatenate([np.repeat(np.arange(n), nu), rng.integers(0, n, m)])
    inputs = np.concatenate([np.tile(np.arange(nu), n), rng.integers(0, nu, m)])
    return cells.astype(np.int64), inputs.astype(np.int64)


def _oracle(lists, nu, cells, inputs, V, mask):
    """(fail, max V, all in mask) from explicit successor sets."""
    fail, mx, allok = [], [], []
    for x, u in zip(cells.tolist(), inputs.tolist()):
        s = lists[x * nu + u]
        fail.append(not s)
        mx.append(max((V[y] for y in s), default=-np.inf))
        allok.append(mask is None or all(mask[y] for y in s))
    return np.array(fail, bool), np.array(mx, float), np.array(allok, bool)


def _same(a, b):
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.array_equal(x, y), (x, y)
    # bit for bit (-inf, inf and the signs of zeros included)
    assert a[1].tobytes() == b[1].tobytes()


def _check_engines(art, lists, nu, cells, inputs, V, mask):
    ker = VF.successor_checks(art, "kernel")(cells, inputs, V, mask)
    ref = VF.successor_checks(art, "numpy")(cells, inputs, V, mask)
    _same(ker, ref)
    _same(ker, _oracle(lists, nu, cells, inputs, V, mask))
    # the kernels' checks split over three threads in slices of a pair or more
    saved = VF.THREAD_PAIRS, VF.kernel_threads
    VF.THREAD_PAIRS, VF.kernel_threads = 1, (lambda: 3)
    try:
        split = VF.successor_checks(art, "kernel")(cells, inputs, V, mask)
    finally:
        VF.THREAD_PAIRS, VF.kernel_threads = saved
    _same(split, ref)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(300)
@given(case=box_abstractions(), seed=st.integers(0, 2**32 - 1), masked=st.booleans())
def test_box_pair_checks_match_the_reference_and_the_definition(backend, case, seed, masked):
    ab = case[0]
    rng = np.random.default_rng(seed)
    n, nu = ab.grid.size, ab.n_inputs
    cells, inputs = _random_pairs(rng, n, nu)
    V = _random_values(rng, n)
    mask = rng.random(n) < rng.choice([0.5, 0.9, 1.0]) if masked else None
    with kernel_backend(backend):
        _check_engines(_box_art(ab), brute_successors(ab), nu, cells, inputs, V, mask)


@st.composite
def finite_systems(draw, max_states=20, max_inputs=4):
    n = draw(st.integers(1, max_states))
    nu = draw(st.integers(1, max_inputs))
    p_empty = draw(st.sampled_from([0.0, 0.2, 0.6]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lists = [frozenset() if rng.random() < p_empty
             else frozenset(rng.integers(0, n, int(rng.integers(1, 6))).tolist())
             for _ in range(n * nu)]
    return n, nu, lists, rng.uniform(0.1, 2.0, n * nu)


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(300)
@given(sys=finite_systems(), seed=st.integers(0, 2**32 - 1), masked=st.booleans())
def test_csr_pair_checks_match_the_reference_and_the_definition(backend, sys, seed, masked):
    n, nu, lists, cost = sys
    rng = np.random.default_rng(seed)
    cells, inputs = _random_pairs(rng, n, nu)
    V = _random_values(rng, n)
    mask = rng.random(n) < rng.choice([0.5, 0.9, 1.0]) if masked else None
    with kernel_backend(backend):
        _check_engines(_csr_art(n, nu, lists, cost), lists, nu, cells, inputs, V, mask)


# -- whole reports -------------------------------------------------------------
def _damage(rng, ctrl, n, nu):
    """A copy of a reach-avoid controller with random inputs changed and
    random values perturbed (the file stays loadable: values >= 0)."""
    c = copy.deepcopy(ctrl)
    hit = rng.random(n) < 0.2
    c.input[hit & (c.input >= 0)] = rng.integers(0, nu, int((hit & (c.input >= 0)).sum()))
    hit = rng.random(n) < 0.1
    c.value[hit] = np.where(rng.random(int(hit.sum())) < 0.3, np.inf,
                            rng.uniform(0, 5, int(hit.sum())))
    return c


def _optimal_verdict(ctrl, lists, cost, target, obstacle, nu):
    """Whether a reach-avoid controller marked optimal is what ``verify``
    must accept, from the definition: its values are the optimal ones (the
    least fixpoint, by value iteration on the explicit successor sets) and
    each winning cell's input attains its value through a pair that does not
    fail (inputs: TARGET on targets)."""
    from symctl.reference import value_iteration

    n = len(lists) // nu
    ptr, succ = to_csr(lists)
    vstar = value_iteration(n, nu, ptr, succ, cost, target, obstacle)
    V, inp = ctrl.value, ctrl.input
    if not np.array_equal(np.isfinite(V), np.isfinite(vstar)):
        return False
    fin = np.isfinite(vstar)
    if not np.allclose(V[fin], vstar[fin], rtol=1e-9, atol=1e-9):
        return False
    for x in np.flatnonzero(fin & ~(target & ~obstacle)):
        u = int(inp[x])
        if u < 0 or not lists[x * nu + u]:
            return False
        q = cost[x * nu + u] + max(vstar[y] for y in lists[x * nu + u])
        if not np.isclose(q, vstar[x], rtol=1e-9, atol=1e-9):
            return False
    return True


def _same_reports(art):
    chunk = int(art.n_cells // 3 + 1)  # several chunks (and rounds in chunks)
    a = VF.verify(art, engine="kernel", chunk=chunk)
    b = VF.verify(art, engine="numpy", chunk=chunk)
    assert a.as_dict() == b.as_dict()
    return a


@pytest.mark.property
@prop_settings(120)
@given(box_abstractions(), st.integers(0, 2**32 - 1))
def test_box_reports_agree(case, seed):
    ab, target, obstacle = case
    rng = np.random.default_rng(seed)
    n, nu = ab.grid.size, ab.n_inputs
    ctrl = solve(BoxArrays.from_abstraction(ab), target, obstacle)
    assert _same_reports(_box_art(ab, target, obstacle, ctrl)).ok
    bad = _box_art(ab, target, obstacle, _damage(rng, ctrl, n, nu))
    # the verdict on the damaged file is the definition's (value iteration)
    assert _same_reports(bad).ok == _optimal_verdict(
        bad.controller, brute_successors(ab), brute_costs(ab), target, obstacle, nu)
    bad.optimal = False
    _same_reports(bad)
    # safety games on the same abstraction, exact and damaged
    safe = ~obstacle
    sc = solve_safety(BoxArrays.from_abstraction(ab), safe)
    art = _box_art(ab, ctrl=sc)
    art.objective, art.safe, art.value_semantics = "safety", safe, "safety"
    assert _same_reports(art).ok
    A = sc.allowed ^ (rng.random(sc.allowed.shape) < 0.1)
    art.controller = SafetyPolicy(A & safe[:, None])
    _same_reports(art)


@pytest.mark.property
@prop_settings(120)
@given(finite_systems(), st.integers(0, 2**32 - 1))
def test_finite_reports_agree(sys, seed):
    n, nu, lists, cost = sys
    rng = np.random.default_rng(seed)
    target = rng.random(n) < 0.3
    obstacle = (rng.random(n) < 0.1) & ~target
    arr = CsrArrays(n, nu, *to_csr(lists), cost)
    ctrl = solve(arr, target, obstacle)
    assert _same_reports(_csr_art(n, nu, lists, cost, target, obstacle, ctrl)).ok
    bad = _damage(rng, ctrl, n, nu)
    assert _same_reports(_csr_art(n, nu, lists, cost, target, obstacle, bad)).ok == \
        _optimal_verdict(bad, lists, cost, target, obstacle, nu)
    safe = ~obstacle
    sc = solve_safety(arr, safe)
    art = _csr_art(n, nu, lists, cost, ctrl=sc)
    art.objective, art.safe, art.value_semantics = "safety", safe, "safety"
    assert _same_reports(art).ok
    art.controller = SafetyPolicy(sc.allowed ^ (rng.random(sc.allowed.shape) < 0.15))
    _same_reports(art)


def test_a_finite_value_without_a_symbol_is_found():
    # one state with a self-loop: losing (V = inf); a file that claims a
    # finite value there without an input passed every other check
    n, nu, lists, cost = 1, 1, [frozenset({0})], np.array([0.5])
    target = obstacle = np.zeros(1, bool)
    ctrl = solve(CsrArrays(n, nu, *to_csr(lists), cost), target, obstacle)
    assert np.isinf(ctrl.value[0]) and ctrl.input[0] < 0
    bad = copy.deepcopy(ctrl)
    bad.value[0] = 4.0
    rep = _same_reports(_csr_art(n, nu, lists, cost, target, obstacle, bad))
    assert not rep.ok
    assert [v["kind"] for v in rep.as_dict()["violations"]] == [
        "cell without a symbol but a finite value"]


def test_damage_is_found_by_both_engines():
    """A controller with an input that leaves the domain and a value that is
    too large: both engines report both (the reports are not trivially
    equal)."""
    g = make_grid([0], [1], [8], [False])
    nu = 2
    off = np.array([[[-1], [1]]] * 8, dtype=np.int32)  # u=0 left, u=1 right
    ext = np.ones((8, nu, 1), dtype=np.int32)
    ab = BoxAbstraction(grid=g, inputs=np.arange(nu, dtype=float)[:, None],
                        dep_dims=np.array([0]), off_lo=off, ext=ext,
                        valid=np.ones((8, nu), bool), cost_dims=np.array([], dtype=np.int64),
                        cost=np.ones((1, nu)), radius=np.zeros((nu, 1)))
    target = np.zeros(8, bool)
    target[0] = True
    ctrl = solve(BoxArrays.from_abstraction(ab), target, np.zeros(8, bool))
    assert (ctrl.input[1:] == 0).all()
    ctrl.input[7] = 1  # leaves the domain
    ctrl.value[3] = 5.0  # not g + max V (3), and input 0 achieves less
    art = _box_art(ab, target, None, ctrl)
    rep = _same_reports(art)
    kinds = {(v["kind"].split(" ")[0], v["cell"]) for v in rep.violations}
    assert ("chosen", 7) in kinds and ("value", 3) in kinds and ("an", 3) in kinds


# -- choice of engine, robustness ---------------------------------------------
def test_auto_stays_on_numpy_for_small_work(monkeypatch):
    g = make_grid([0, 0], [1, 1], [4, 5], [False, True])
    nu = 3
    ab = BoxAbstraction(grid=g, inputs=np.arange(nu, dtype=float)[:, None],
                        dep_dims=np.array([], dtype=np.int64),
                        off_lo=np.zeros((1, nu, 2), np.int32),
                        ext=np.array([[[2, 3]] * nu], np.int32), valid=np.ones((1, nu), bool),
                        cost_dims=np.array([], dtype=np.int64), cost=np.ones((1, nu)),
                        radius=np.zeros((nu, 2)))
    art = _box_art(ab)
    assert VF.numpy_work(art, 10) == 60.0
    assert VF.choose_engine(art, "auto", 10) == "numpy"
    monkeypatch.setattr(VF, "NUMPY_UP_TO", 59)
    assert VF.choose_engine(art, "auto", 10) == "kernel"
    assert VF.choose_engine(art, "numpy", 10 ** 9) == "numpy"
    with pytest.raises(InputError, match="unknown verify engine 'fast'.*auto, kernel, numpy"):
        VF.verify(art, engine="fast")


def test_kernel_is_robust_to_what_validation_admits():
    """Offsets of +-2^30 (periodic: many periods away; not periodic: far
    outside), extents of counts + 1 (non-periodic, the loader's cap) and at
    the count (periodic), cells and inputs out of range: no crash, the
    definition's answer."""
    big = np.iinfo(np.int32).max // 2
    g = make_grid([0, 0], [1, 1], [5, 7], [True, False])
    nu = 4
    off = np.array([[[big, 0], [-big, -1], [0, 0], [3, -big]]], np.int32)
    ext = np.array([[[5, 1], [5, 8], [1, 8], [2, 1]]], np.int32)
    ab = BoxAbstraction(grid=g, inputs=np.arange(nu, dtype=float)[:, None],
                        dep_dims=np.array([], dtype=np.int64), off_lo=off, ext=ext,
                        valid=np.ones((1, nu), bool), cost_dims=np.array([], dtype=np.int64),
                        cost=np.ones((1, nu)), radius=np.zeros((nu, 2)))
    art = _box_art(ab)
    n = g.size
    rng = np.random.default_rng(0)
    cells, inputs = _random_pairs(rng, n, nu)
    V = _random_values(rng, n)
    _check_engines(art, brute_successors(ab), nu, cells, inputs, V, rng.random(n) < 0.7)
    fail, mx, allok = VF.successor_checks(art, "kernel")(
        np.array([-1, n, 0, 0]), np.array([0, 0, -1, nu]), V, None)
    assert fail.all() and (mx == -np.inf).all() and allok.all()
