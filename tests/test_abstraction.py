"""The growth-bound abstraction (symctl.abstraction).

Proves:

* soundness by sampling: for the tiny vehicle (4-D, periodic heading), UAV
  (3-D, x' = u + w) and bicycle (3-D) specs, 10^5 trajectories of the real
  ODE per spec (random cell, random point or corner of the cell, random input,
  random admissible disturbance: piecewise constant changing every substep,
  uniform or bang-bang, or a constant corner of W), integrated by an RK4 20x finer than the
  spec's, end inside the union of the stored successor cells (modulo the
  period in periodic dimensions) -- zero violations;
* a reachable box that exactly touches a cell face includes the neighbour:
  with f = 0 and no disturbance the successors are the 3^d neighbourhood,
  wrapped in periodic dimensions; with a constant drift they are exactly the
  cells the translated closed cell meets;
* leaving the domain (or a non-finite successor) makes the pair fail;
* the growth bound depends on inputs only (state-dependent entries are
  rejected) and the stored radius per input bounds the exact one tightly;
* the factored tables reproduce, cell by cell, the costs at the cell centres.
"""

import math
import zlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import BACKENDS, box_abstractions, brute_successors, kernel_backend, prop_settings
from symctl.abstraction import MARGIN, build_abstraction
from symctl.errors import SpecError, SynthesisError
from symctl.spec import load_spec

FINE = 20          # fine integrator: FINE x the spec's substeps
SAMPLES = 100_000  # per spec


# ---------------------------------------------------------------- helpers
def pair_boxes(ab):
    """Per pair (N, nu): the successor box ``lo`` (unwrapped), ``ext`` and
    whether the pair is usable, from the documented factored form."""
    g = ab.grid
    idx = g.unravel(np.arange(g.size)).T                      # (N, d)
    k = (idx * ab.cls_stride[None, :]).sum(axis=1)            # class of each cell
    lo = idx[:, None, :] + ab.off_lo[k].astype(np.int64)      # (N, nu, d)
    ext = ab.ext[k].astype(np.int64)
    inside = g.periodic | ((lo >= 0) & (lo + ext <= g.counts))
    ok = ab.valid[k] & np.all(inside, axis=2)
    return lo, ext, ok


def integrate_fine(spec, x0, U, uidx, wmode, rng):
    """RK4 with FINE * substeps steps of x' = f(x, u) + w(t), w piecewise
    constant: a new value for each of the spec's substeps (so each RK4 step
    integrates a smooth ODE).  Samples
    are grouped by input so that f sees a single input column per call."""
    d, M = x0.shape
    steps = FINE * spec.substeps
    h = spec.tau / steps
    wmax = np.asarray(spec.disturbance, dtype=np.float64)[:, None]
    order = np.argsort(uidx, kind="stable")
    x = x0[:, order].copy()
    us, wm = uidx[order], wmode[order]
    bounds = np.flatnonzero(np.diff(us)) + 1
    groups = np.split(np.arange(M), bounds)
    const = np.where(rng.random((d, M)) < 0.5, -1.0, 1.0) * wmax
    f = spec.f

    def F(xx, w):
        out = np.empty_like(xx)
        for gi in groups:
            if len(gi):
                s = slice(gi[0], gi[-1] + 1)
                out[:, s] = f(xx[:, s], U[us[gi[0]]][:, None])
        return out + w

    for step in range(steps):
        if step % FINE == 0:   # a new disturbance value for each of the spec's substeps
            r = rng.uniform(-1, 1, (d, M))
            w = np.where(wm == 0, r * wmax, np.where(wm == 1, np.sign(r) * wmax, const))
        k1 = F(x, w)
        k2 = F(x + 0.5 * h * k1, w)
        k3 = F(x + 0.5 * h * k2, w)
        k4 = F(x + h * k3, w)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    out = np.empty_like(x)
    out[:, order] = x
    return out


def check_sound(spec, ab, n_samples, seed):
    """Sample trajectories from usable pairs; return (violations, min slack
    in cells, number of samples)."""
    rng = np.random.default_rng(seed)
    g = ab.grid
    d, nu = g.ndim, ab.n_inputs
    w = g.width
    lo, ext, ok = pair_boxes(ab)
    usable = np.flatnonzero(ok.reshape(-1))
    assert usable.size > 0
    pairs = rng.choice(usable, size=n_samples)
    cells, uidx = pairs // nu, pairs % nu
    j = g.unravel(cells)                                       # (d, M)
    frac = rng.random((d, n_samples))
    corner = rng.random(n_samples) < 0.3                        # cell corners
    frac[:, corner] = (rng.random((d, int(corner.sum()))) < 0.5).astype(float)
    x0 = g.lower[:, None] + (j + frac) * w[:, None]
    wmode = rng.integers(0, 3, n_samples)                       # 0 random, 1 bang-bang, 2 const
    x1 = integrate_fine(spec, x0, ab.inputs, uidx, wmode, rng)
    assert np.all(np.isfinite(x1))

    blo = lo.reshape(-1, d)[pairs].T                            # (d, M)
    bext = ext.reshape(-1, d)[pairs].T
    edge = g.lower[:, None] + blo * w[:, None]
    span = bext * w[:, None]
    t = x1 - edge                                               # position in the union box
    per = g.periodic[:, None]
    P = (g.upper - g.lower)[:, None]
    t = np.where(per, np.mod(t, P), t)
    tol = 1e-12 * (1 + np.abs(x1))
    below = np.where(per, False, t < -tol)
    above = t > span + tol
    if per.any():
        # wrapped: a point just below the box edge shows up near P
        above = np.where(per, (t > span + tol) & (t < P - tol) & (bext < g.counts[:, None]),
                         above)
    bad = np.any(below | above, axis=0)
    # closest approach to the union's faces, in cells (informative)
    dist = np.minimum(t, span - t)
    dist = np.where(per & (t > span), t - P, dist)
    dist = np.where(per & (bext >= g.counts[:, None]), np.inf, dist) / w[:, None]
    return int(bad.sum()), float(dist.min()), n_samples, pairs, x1, bad


SPECS = ["vehicle-small", "uav-small", "bicycle-small"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SPECS)
def test_soundness_by_sampling(name, tiny_abstractions):
    spec, ab = tiny_abstractions(name)
    assert ab.grid.size <= 20_000
    viol, slack, n, pairs, x1, bad = check_sound(spec, ab, SAMPLES, seed=1000 + SPECS.index(name))
    if viol:
        i = int(np.flatnonzero(bad)[0])
        p = int(pairs[i])
        pytest.fail(f"{name}: {viol} of {n} sampled end states leave the successor boxes; "
                    f"first: cell {p // ab.n_inputs}, input {p % ab.n_inputs}, end {x1[:, i]}")
    print(f"{name}: {n} samples, closest approach to a successor face {slack:.3g} cells")


def test_pair_boxes_agree_with_successor_box(tiny_abstractions):
    """The vectorized decoding used by the sampler equals the library's
    ``BoxAbstraction.successor_box`` (and so the documented form)."""
    rng = np.random.default_rng(3)
    for name in SPECS:
        _, ab = tiny_abstractions(name)
        lo, ext, ok = pair_boxes(ab)
        for _ in range(300):
            x = int(rng.integers(ab.grid.size))
            u = int(rng.integers(ab.n_inputs))
            l2, e2, ok2 = ab.successor_box(x, u)
            assert ok2 == ok[x, u]
            np.testing.assert_array_equal(l2, lo[x, u])
            np.testing.assert_array_equal(e2, ext[x, u])


def test_sampler_detects_an_unsound_abstraction(tiny_abstractions):
    """The soundness check has teeth: shrinking every stored box by one cell
    on one side makes it report violations."""
    import copy

    spec, ab = tiny_abstractions("bicycle-small")
    bad_ab = copy.copy(ab)
    bad_ab.ext = np.maximum(ab.ext - 1, 1).astype(np.int32)
    viol, *_ = check_sound(spec, bad_ab, 5_000, seed=5)
    assert viol > 0


def test_dependent_dims_are_those_f_reads(tiny_abstractions):
    for name, dims in [("vehicle-small", [2, 3]), ("uav-small", []), ("bicycle-small", [2])]:
        spec, ab = tiny_abstractions(name)
        assert ab.dep_dims.tolist() == dims == sorted(spec.f_deps)
        n_class = int(np.prod(ab.grid.counts[dims])) if dims else 1
        assert ab.off_lo.shape == ab.ext.shape == (n_class, ab.n_inputs, ab.grid.ndim)
        assert np.all(ab.ext >= 1)
        per = ab.grid.periodic
        assert np.all(ab.ext[:, :, per] <= ab.grid.counts[per])


def test_costs_at_cell_centres(tiny_abstractions):
    from symctl.reference import pair_costs

    spec, ab = tiny_abstractions("vehicle-small")
    g = ab.grid
    nu = ab.n_inputs
    X = np.repeat(g.centers(np.arange(g.size)), nu, axis=1)
    U = np.tile(ab.inputs.T, (1, g.size))
    np.testing.assert_allclose(pair_costs(ab), spec.cost(X, U), rtol=1e-12)
    assert np.all(ab.cost > 0)


# ---------------------------------------------------------------- touching
def _ode_text(states, dynamics, inputs="  - {name: u, values: [0]}\n", growth="{}",
              disturbance=None, tau=0.5, substeps=10):
    s = "symctl: 1\nname: t\nkind: ode\nstates:\n"
    for name, lo, hi, n, per in states:
        s += f"  - {{name: {name}, lower: {lo}, upper: {hi}, cells: {n}, periodic: {str(per).lower()}}}\n"
    s += "inputs:\n" + inputs
    s += f"sampling_time: {tau}\nintegration: {{substeps: {substeps}}}\n"
    s += "dynamics:\n" + "".join(f"  {k}: {v}\n" for k, v in dynamics.items())
    if disturbance:
        s += "disturbance: {" + ", ".join(f"{k}: {v}" for k, v in disturbance.items()) + "}\n"
    s += f"growth_bound: {growth}\ntarget: {{}}\n"
    return s


@pytest.mark.property
@prop_settings(40)
@given(st.integers(1, 3).flatmap(lambda d: st.lists(
    st.tuples(st.integers(-100, 100), st.integers(1, 30), st.integers(1, 6), st.booleans()),
    min_size=d, max_size=d)))
def test_zero_dynamics_gives_the_3d_neighbourhood(dims):
    """f = 0, w = 0: the reachable box is the cell itself, whose closed box
    touches its neighbours: the successors are the 3^d neighbourhood (wrapped
    in periodic dimensions).  At a non-periodic border the pair fails: the
    radius is at least ``width/2 + 2 * MARGIN * width`` (``MARGIN`` inflates
    it at the start and at the end, ``symctl.abstraction``), so the box
    sticks out of the cell by ``2e-10`` cells on every side and meets the
    cell beyond the border face (touching included), outside the domain --
    and "a box that leaves a non-periodic domain makes the pair fail".  The
    rounding of f = 0 is far below that margin."""
    states = [(f"x{i}", lo / 10, lo / 10 + span / 4, n, per)
              for i, (lo, span, n, per) in enumerate(dims)]
    spec = load_spec(_ode_text(states, {f"x{i}": 0 for i in range(len(dims))}))
    ab = build_abstraction(spec)
    g = ab.grid
    succ = brute_successors(ab)
    counts = [s[3] for s in states]
    for x in range(g.size):
        j = np.unravel_index(x, counts)
        at_border = any(not states[i][4] and (j[i] == 0 or j[i] == counts[i] - 1)
                        for i in range(len(states)))
        per_dim = []
        for i, (_, _, _, n, per) in enumerate(states):
            r = range(j[i] - 1, j[i] + 2)
            per_dim.append(sorted({c % n for c in r}) if per else [c for c in r if 0 <= c < n])
        want = {int(np.ravel_multi_index(c, counts)) for c in _product(per_dim)}
        got = succ[x]
        if at_border:
            assert got == frozenset(), (x, sorted(got), "the box leaves the domain")
        else:
            assert got == want, (x, sorted(got), sorted(want))


def _product(lists):
    out = [()]
    for r in lists:
        out = [c + (v,) for c in out for v in r]
    return out


SHIFTS = [-2.0, -1.0, -0.5, 0.0, 0.25, 1.0, 1.5, 3.0]   # in cells per step


def test_constant_drift_successors_and_domain_exits():
    """f = v (constant per input), w = 0, L = 0: the reachable set of cell j
    is the closed cell translated by s = v tau / width cells; its successors
    are the cells m with j + s - 1 <= m <= j + s + 1 (touching included),
    wrapped in the periodic dimension; the pair fails when the translated cell
    leaves the non-periodic domain, and also when it only touches its face:
    the radius exceeds ``width/2`` by at least ``2 * MARGIN * width`` (the
    margin at the start and at the end), far above the rounding of ``v tau``,
    so the box then sticks out of the domain by that much."""
    n, width, tau = 6, 0.25, 0.5
    vals = ", ".join(str(s * width / tau) for s in SHIFTS)
    inputs = f"  - {{name: v1, values: [{vals}]}}\n  - {{name: v2, values: [{vals}]}}\n"
    text = _ode_text([("a", 0, n * width, n, False), ("b", 0, n * width, n, True)],
                     {"a": "v1", "b": "v2"}, inputs=inputs, tau=tau)
    ab = build_abstraction(load_spec(text))
    succ = brute_successors(ab)
    nu = ab.n_inputs
    assert nu == len(SHIFTS) ** 2
    for x in range(n * n):
        ja, jb = divmod(x, n)
        for u in range(nu):
            sa, sb = SHIFTS[u // len(SHIFTS)], SHIFTS[u % len(SHIFTS)]
            got = succ[x * nu + u]
            lo_a, hi_a = ja + sa, ja + sa + 1           # translated cell, in cells
            ma = list(range(math.ceil(lo_a - 1), math.floor(hi_a) + 1))
            mb = sorted({m % n for m in range(math.ceil(jb + sb - 1), math.floor(jb + sb + 1) + 1)})
            want = {a * n + b for a in ma if 0 <= a < n for b in mb}
            if lo_a < 0 or hi_a > n:
                assert got == frozenset(), f"cell {x}, shifts {(sa, sb)}: left the domain"
            elif lo_a == 0 or hi_a == n:
                assert got == frozenset(), f"cell {x}, shifts {(sa, sb)}: margin leaves the domain"
            else:
                assert got == frozenset(want), (x, (sa, sb), sorted(got), sorted(want))


def test_non_finite_successor_fails():
    text = _ode_text([("a", -1, 1, 8, False)], {"a": "sqrt(a) - sqrt(a)"})
    ab = build_abstraction(load_spec(text))
    succ = brute_successors(ab)
    centres = ab.grid.centers(np.arange(8))[0]
    for x in range(8):
        if centres[x] < 0:
            assert succ[x] == frozenset() and not ab.valid[x, 0]
        elif 0 < x < 7:
            assert succ[x] == frozenset({x - 1, x, x + 1})


# ---------------------------------------------------------------- growth bound
@pytest.mark.parametrize("entry", ["a", "abs(b) * u", "q"])
def test_growth_bound_may_depend_on_inputs_only(entry):
    text = _ode_text([("a", 0, 1, 4, False), ("b", 0, 1, 4, False)], {"a": "u * a", "b": "0"},
                     inputs="  - {name: u, values: [-1, 1]}\n",
                     growth=f"{{a: {{a: {entry}}}}}")
    text = text.replace("dynamics:", "define:\n  q: a * u\ndynamics:")
    with pytest.raises(SpecError) as ei:
        load_spec(text)
    assert ei.value.key == "growth_bound.a.a"
    assert "inputs only" in ei.value.message


def test_radius_per_input_bounds_the_exact_growth():
    """L(u) = diag(u) (the exact Jacobian of x' = u x), w = 0.05: the stored
    radius of input u is an upper bound of r0 e^{u tau} + w (e^{u tau} - 1)/u
    with r0 = width / 2, and tight up to the documented margins."""
    us = [-2.0, -0.5, 0.0, 0.75, 1.5]
    tau, width, w = 0.4, 0.125, 0.05
    text = _ode_text([("a", 1, 1 + 8 * width, 8, False)], {"a": "u * a"},
                     inputs=f"  - {{name: u, values: [{', '.join(map(str, us))}]}}\n",
                     growth="{a: {a: u}}", disturbance={"a": w}, tau=tau)
    ab = build_abstraction(load_spec(text))
    assert ab.radius.shape == (len(us), 1)
    for k, u in enumerate(us):
        r0 = width / 2
        phi = tau if u == 0 else math.expm1(u * tau) / u
        exact = r0 * math.exp(u * tau) + w * phi
        assert ab.radius[k, 0] >= exact
        assert ab.radius[k, 0] <= exact * (1 + 1e-9) + 3 * MARGIN * width * math.exp(abs(u) * tau)


def test_positive_cost_required():
    text = _ode_text([("a", -1, 1, 4, False)], {"a": "0"}).replace(
        "target: {}", "target: {}\ncost: a")
    with pytest.raises(SynthesisError, match="positive"):
        build_abstraction(load_spec(text))


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(200)
@given(case=box_abstractions())
def test_count_transitions_equals_brute_force(backend, case):
    """The closed-form count of symctl.synthesis.count_transitions equals the
    number of (cell, input, successor) triples of the non-failing pairs."""
    from symctl.synthesis import count_transitions

    ab = case[0]
    with kernel_backend(backend):
        n = count_transitions(ab)
    assert n == sum(len(s) for s in brute_successors(ab))


@pytest.mark.parametrize("name", ["tiny/vehicle-small.yaml", "tiny/dcdc-small.yaml",
                                  "scots/vehicle.yaml"])
def test_boxes_do_not_depend_on_the_batch_size(name):
    # class_boxes integrates (class, input) pairs in batches of `chunk`; each
    # class is computed elementwise on its own, so every batch size gives the
    # same bits (the default batch is chosen for speed alone)
    from pathlib import Path

    spec = load_spec(Path(__file__).resolve().parents[1] / "specs" / name)
    ref = build_abstraction(spec, chunk=1 << 22)
    nu = ref.n_inputs
    for chunk in (1, nu, 3 * nu + 1, 1 << 10):
        ab = build_abstraction(spec, chunk=chunk)
        for k in ("off_lo", "ext", "valid", "cost", "radius"):
            np.testing.assert_array_equal(getattr(ab, k), getattr(ref, k), err_msg=f"{k} {chunk}")


@st.composite
def affine_specs(draw):
    """Specs whose vector field is affine in the state and reads every state
    (row i always reads x_i: each cell its own class, at least 72 pairs, so
    that the affine path runs): random coefficients, inputs, periodic
    dimensions, disturbances and cell counts."""
    d = draw(st.integers(2, 3))
    coef = st.floats(-1, 1, allow_nan=False).map(lambda v: round(v, 3))
    states, dyn, dist = [], [], []
    for i in range(d):
        n = draw(st.integers(6, 14))
        lo = draw(st.floats(-3, 0).map(lambda v: round(v, 2)))
        per = draw(st.booleans())
        states.append(f"  - {{name: x{i}, lower: {lo}, upper: {lo + n * 0.25}, cells: {n}"
                      + (", periodic: true}" if per else "}"))
        terms = [f"{draw(coef)}*x{j}" for j in range(d) if j == i or draw(st.booleans())]
        terms.append(f"{draw(coef)}*u")
        terms.append(f"{draw(coef)}")
        dyn.append(f"  x{i}: {' + '.join(terms)}")
        if draw(st.booleans()):
            dist.append(f"x{i}: {draw(st.sampled_from([0.001, 0.01, 0.05]))}")
    nu = draw(st.integers(2, 4))
    values = [round(-1 + 2 * k / (nu - 1), 2) for k in range(nu)]
    text = "\n".join([
        "symctl: 1", "name: affine", "states:", *states,
        f"inputs: [{{name: u, values: [{', '.join(map(str, values))}]}}]",
        f"sampling_time: {draw(st.sampled_from([0.1, 0.2, 0.25]))}",
        f"integration: {{substeps: {draw(st.integers(1, 4))}}}",
        "dynamics:", *dyn,
        f"disturbance: {{{', '.join(dist)}}}", "growth_bound: auto",
        "target: [{x0: [0, 0.5]}]"])
    return text


@pytest.mark.property
@pytest.mark.parametrize("backend", BACKENDS)
@prop_settings(120)
@given(text=affine_specs())
def test_affine_kernel_equals_the_numpy_path(backend, text):
    """kernels/affine.py's boxes are the numpy path's, bit for bit (offsets,
    extents, validity), with numba's and the compiled kernels."""
    import symctl.abstraction as A

    spec = load_spec(text)
    old = A.AFFINE_KERNEL
    try:
        A.AFFINE_KERNEL = False
        ref = build_abstraction(spec)
        A.AFFINE_KERNEL = True
        with kernel_backend(backend):
            got = build_abstraction(spec)
    finally:
        A.AFFINE_KERNEL = old
    for k in ("off_lo", "ext", "valid", "radius"):
        np.testing.assert_array_equal(getattr(got, k), getattr(ref, k), err_msg=k)
    # and both sound against the real ODE: sampled trajectories (cell
    # corners, bang-bang and constant disturbances) end in their boxes
    if got.valid.any():
        viol, _, n, *_ = check_sound(spec, got, 2000, seed=zlib.crc32(text.encode()))
        assert viol == 0, f"{viol} of {n} sampled end states leave their successor boxes"


SATURATED = """\
symctl: 1
name: saturated
states:
  - {name: x, lower: -2, upper: 2, cells: 4000}
inputs:
  - {name: u, values: [-0.3, 0, 0.3]}
sampling_time: 0.5
integration: {substeps: 1}
dynamics:
  x: -0.5*x + clip(3*x, -1, 1) + u
growth_bound: auto
target: {}
"""


@pytest.mark.slow
def test_rk4_estimate_outside_its_regime_fails_the_pair(monkeypatch):
    """A kink (``clip``) and one RK4 step of h L = 1.25: the error estimate
    ``2 |x_n - x_2n|`` is 13 times too small at some pairs, and their boxes
    missed the true successors by up to 1.6 cells (found by a soundness fuzz
    of random specs).  Those pairs change by less than 4 times as much from
    n to 2n substeps as from 2n to 4n (RK4_MIN_RATIO): they now fail, and
    trajectories of the real ODE from every sampled pair end in its box.
    With the check off the same sampling finds the misses."""
    import symctl.abstraction as A

    spec = load_spec(SATURATED)
    ab = A.build_abstraction(spec)
    viol, _, n, *_ = check_sound(spec, ab, 60_000, seed=5)
    assert viol == 0, f"{viol} of {n} sampled end states leave their boxes"
    monkeypatch.setattr(A, "RK4_MIN_RATIO", 0.0)
    off = A.build_abstraction(spec)
    assert off.valid.sum() > ab.valid.sum()      # the check dropped pairs
    # (each class is one cell here) and says how many
    assert ab.rk4_unreliable_pairs == int(off.valid.sum() - ab.valid.sum())
    assert off.rk4_unreliable_pairs == 0
    viol_off, *_ = check_sound(spec, off, 60_000, seed=5)
    assert viol_off > 0
