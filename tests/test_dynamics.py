"""Integration of the nominal ODE and of the growth bound (symctl.dynamics).

Proves:

* ``growth_radius(L, r0, w, tau)`` is an upper bound of the exact solution of
  ``r' = L r + w``, ``r(0) = r0`` -- against the closed form for diagonal
  ``L`` and against a fine-step RK4 (10^4 steps) for random Metzler ``L``
  -- and a tight one (within 1e-6 relative);
* it rejects a negative off-diagonal entry;
* ``rk4`` converges at 4th order (on x' = -x and on a rotation) and is
  vectorized over columns.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import prop_settings
from symctl.dynamics import growth_radius, rk4

FINE_STEPS = 10_000


#: extended precision where the platform has it (x86: 64-bit mantissa), so that
#: the rounding of 10^4 steps (~1e-12 relative in float64) stays far below the
#: ~1e-14 relative margin that growth_radius adds.
XF = np.longdouble
EXTENDED = np.finfo(XF).eps < 1e-18
#: relative accuracy of the reference, all error sources included
REF_REL = 1e-15 if EXTENDED else 5e-12


def rk4_linear_reference(L, r0, w, tau, steps=FINE_STEPS):
    """RK4 with ``steps`` steps of the affine system r' = L r + w, written out
    (independent of symctl.dynamics.rk4): its one-step map is the degree-4
    Taylor polynomial of exp(hA) on the augmented state [r; 1].  Truncation:
    (h ||A||)^5 / 120 <= 1e-19 per step."""
    d = L.shape[0]
    A = np.zeros((d + 1, d + 1), dtype=XF)
    A[:d, :d] = L
    A[:d, d] = w
    hA = (XF(tau) / steps) * A
    step = np.eye(d + 1, dtype=XF)
    term = np.eye(d + 1, dtype=XF)
    for k in range(1, 5):
        term = term @ hA / k
        step = step + term
    v = np.concatenate([np.asarray(r0, dtype=XF), [XF(1)]])
    for _ in range(steps):
        v = step @ v
    return v[:d]


def closed_form_diagonal(l, r0, w, tau):
    """Exact r(tau) for diagonal L = diag(l): r0 e^{l tau} + w (e^{l tau} - 1) / l."""
    out = np.empty_like(r0)
    for i in range(len(l)):
        x = l[i] * tau
        if abs(x) < 1e-6:   # (e^x - 1) / l by its series (no 0/0, no denormals)
            phi = tau * (1 + x / 2 + x * x / 6)
        else:
            phi = math.expm1(x) / l[i]
        out[i] = r0[i] * math.exp(x) + w[i] * phi
    return out


@st.composite
def metzler_problems(draw, max_dim=4):
    d = draw(st.integers(1, max_dim))
    diag = st.floats(-3.0, 3.0)
    off = st.one_of(st.just(0.0), st.floats(0.0, 2.0))
    L = np.zeros((d, d))
    for i in range(d):
        for j in range(d):
            L[i, j] = draw(diag) if i == j else draw(off)
    r0 = np.array([draw(st.one_of(st.just(0.0), st.floats(0.0, 2.0))) for _ in range(d)])
    w = np.array([draw(st.one_of(st.just(0.0), st.floats(0.0, 0.5))) for _ in range(d)])
    tau = draw(st.floats(0.01, 1.0))
    return L, r0, w, tau


@pytest.mark.property
@prop_settings(150)
@given(metzler_problems())
def test_growth_radius_bounds_fine_rk4_and_is_tight(problem):
    L, r0, w, tau = problem
    r = growth_radius(L, r0, w, tau).astype(XF)
    ref = rk4_linear_reference(L, r0, w, tau)
    scale = 1.0 + float(np.abs(ref).max())
    # all entries of the RK4 step map are >= 0 (Metzler, h small): no
    # cancellation, the reference is accurate to REF_REL per component
    assert np.all(r >= ref * (1 - REF_REL)), (r - ref) / np.maximum(ref, 1e-300)
    assert np.all(r <= ref * (1 + 1e-6) + 1e-12 * scale), (r, ref)


@pytest.mark.property
@prop_settings(300)
@given(st.integers(1, 5).flatmap(lambda d: st.tuples(
    st.lists(st.floats(-5.0, 5.0), min_size=d, max_size=d),
    st.lists(st.floats(0.0, 3.0), min_size=d, max_size=d),
    st.lists(st.floats(0.0, 1.0), min_size=d, max_size=d),
    st.floats(1e-3, 2.0))))
def test_growth_radius_diagonal_closed_form(problem):
    l, r0, w, tau = (np.array(v, dtype=float) if isinstance(v, list) else v for v in problem)
    r = growth_radius(np.diag(l), r0, w, tau)
    exact = closed_form_diagonal(l, r0, w, tau)
    # an upper bound, not merely close: exact <= r
    assert np.all(r >= exact), (r, exact)
    # tight; where the exact radius is 0 the bound of the Taylor remainder
    # leaves an absolute slack far below any cell width
    assert np.all(r <= exact * (1 + 1e-6) + 1e-12 * (1 + exact.max())), (r, exact)


def test_growth_radius_is_an_upper_bound_below_the_normal_range():
    """A disturbance bound of the smallest subnormal: ``w tau`` underflows to
    0 in float64, but the radius stays an upper bound of the exact one
    (found by the property test above), and a radius with no disturbance
    and no growth stays exactly 0."""
    from symctl.dynamics import growth_radius_batch

    w = np.array([5e-324])
    exact = np.array([5e-324], dtype=XF) * XF(0.5)
    assert exact[0] > 0
    assert growth_radius(np.zeros((1, 1)), np.zeros(1), w, 0.5).astype(XF)[0] >= exact[0]
    assert growth_radius_batch(np.zeros((2, 1, 1)), np.zeros(1), w, 0.5).astype(XF).min() >= \
        exact[0]
    assert growth_radius(np.zeros((1, 1)), np.zeros(1), np.zeros(1), 0.5)[0] == 0.0
    # coupled: the second state's disturbance reaches the first through L
    L = np.array([[0.0, 1.0], [0.0, 0.0]])
    r = growth_radius(L, np.zeros(2), np.array([0.0, 5e-324]), 0.5)
    assert np.all(r > 0)


def test_growth_radius_known_cases():
    # L = 0: r = r0 + w tau
    np.testing.assert_allclose(growth_radius(np.zeros((2, 2)), np.array([0.1, 0.2]),
                                             np.array([0.5, 0.0]), 0.3),
                               [0.1 + 0.15, 0.2], rtol=1e-12)
    # nilpotent coupling (the vehicle's growth bound): r1' = a r3, r3' = 0
    a = 1.7
    L = np.array([[0.0, 0.0, a], [0.0, 0.0, a], [0.0, 0.0, 0.0]])
    r0 = np.array([0.1, 0.1, 0.1])
    r = growth_radius(L, r0, np.zeros(3), 0.3)
    np.testing.assert_allclose(r, [0.1 + a * 0.1 * 0.3] * 2 + [0.1], rtol=1e-12)
    assert np.all(r >= [0.1 + a * 0.1 * 0.3] * 2 + [0.1])
    # large L (many squarings) stays an upper bound and tight
    L = np.array([[4.0, 1.0], [0.5, -2.0]])
    r = growth_radius(L, np.array([1.0, 1.0]), np.array([0.1, 0.2]), 2.0)
    ref = rk4_linear_reference(L, np.array([1.0, 1.0]), np.array([0.1, 0.2]), 2.0, 40_000)
    assert np.all(r >= ref * (1 - REF_REL)) and np.all(r <= ref * (1 + 1e-6))


def test_growth_radius_is_monotone_in_r0_and_w():
    L = np.array([[0.3, 0.2], [0.1, -0.5]])
    base = growth_radius(L, np.array([0.1, 0.1]), np.array([0.01, 0.01]), 0.5)
    assert np.all(growth_radius(L, np.array([0.2, 0.1]), np.array([0.01, 0.01]), 0.5) >= base)
    assert np.all(growth_radius(L, np.array([0.1, 0.1]), np.array([0.02, 0.01]), 0.5) >= base)


@pytest.mark.parametrize("L", [
    np.array([[0.0, -0.1], [0.0, 0.0]]),
    np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1e-9, 0.0, 1.0]]),
])
def test_growth_radius_rejects_negative_off_diagonal(L):
    d = L.shape[0]
    with pytest.raises(ValueError, match="negative off-diagonal"):
        growth_radius(L, np.ones(d), np.zeros(d), 0.1)


def test_growth_radius_accepts_negative_diagonal():
    r = growth_radius(np.array([[-1.0]]), np.array([1.0]), np.array([0.0]), 1.0)
    assert math.exp(-1.0) <= r[0] <= math.exp(-1.0) * (1 + 1e-9)


# ---------------------------------------------------------------- rk4
def _decay(x, u):
    return -x


def _rotation(x, u):
    # x' = u * J x, a rotation with angular speed u (per column)
    return np.stack([-u[0] * x[1], u[0] * x[0]])


@pytest.mark.parametrize("f, x0, u, exact", [
    (_decay, np.array([[1.0], [2.0]]), np.zeros((1, 1)),
     lambda t: np.array([[math.exp(-t)], [2 * math.exp(-t)]])),
    (_rotation, np.array([[1.0], [0.0]]), np.array([[1.5]]),
     lambda t: np.array([[math.cos(1.5 * t)], [math.sin(1.5 * t)]])),
])
def test_rk4_fourth_order(f, x0, u, exact):
    tau = 2.0
    errs = []
    for n in (4, 8, 16, 32, 64):
        errs.append(np.abs(rk4(f, x0, u, tau, n) - exact(tau)).max())
    orders = [math.log2(errs[k] / errs[k + 1]) for k in range(len(errs) - 1)]
    # the observed order approaches 4 from the asymptotic regime on
    assert all(3.7 <= p <= 4.4 for p in orders[1:]), orders
    assert errs[-1] < 1e-6


def test_rk4_vectorized_over_columns_and_does_not_modify_x0():
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(2, 50))
    u = rng.uniform(-2, 2, size=(1, 50))
    keep = x0.copy()
    all_at_once = rk4(_rotation, x0, u, 0.7, 13)
    np.testing.assert_array_equal(x0, keep)
    for m in range(50):
        one = rk4(_rotation, x0[:, m:m + 1], u[:, m:m + 1], 0.7, 13)
        np.testing.assert_allclose(one[:, 0], all_at_once[:, m], rtol=1e-15, atol=1e-15)
    # a rotation keeps the norm (RK4 to its accuracy)
    np.testing.assert_allclose(np.linalg.norm(all_at_once, axis=0), np.linalg.norm(x0, axis=0),
                               rtol=1e-6)


@st.composite
def stiff_problems(draw):
    """Metzler matrices whose entries reach 1e3, with sampling times up to
    10 s: ``exp((L + s I) tau)`` of the shifted matrix overflows the doubles
    although ``exp(L tau)`` may be moderate (fast decay and strong coupling)."""
    d = draw(st.integers(1, 3))
    scale = draw(st.sampled_from([1.0, 30.0, 300.0, 1000.0]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    off = rng.uniform(0, scale, (d, d)) * (rng.random((d, d)) < 0.7)
    np.fill_diagonal(off, 0.0)
    # the diagonal: below minus the row's coupling (decay) or above (growth)
    diag = -off.sum(axis=1) - rng.uniform(-0.5, 2.0, d) * scale * rng.random(d)
    L = off + np.diag(diag)
    tau = float(draw(st.sampled_from([0.01, 0.1, 1.0, 10.0])))
    r0 = rng.uniform(0, 1, d)
    w = rng.uniform(0, 1, d) * (rng.random(d) < 0.5)
    return L, r0, w, tau


def _exact_radius(L, r0, w, tau):
    """r(tau) of r' = L r + w exactly (mpmath's expm of the augmented matrix
    at 60 digits), as mpmath numbers."""
    import mpmath as mp

    d = L.shape[0]
    with mp.workdps(60):
        A = mp.zeros(d + 1, d + 1)
        for i in range(d):
            for j in range(d):
                A[i, j] = mp.mpf(float(L[i, j]))
            A[i, d] = mp.mpf(float(w[i]))
        E = mp.expm(A * mp.mpf(tau))
        v = [mp.mpf(float(x)) for x in r0] + [mp.mpf(1)]
        return [mp.fsum(E[i, j] * v[j] for j in range(d + 1)) for i in range(d)]


@pytest.mark.property
@prop_settings(150)
@given(problem=stiff_problems())
def test_growth_radius_of_stiff_matrices_is_a_finite_upper_bound(problem):
    """Never NaN; an upper bound of the exact solution; finite wherever the
    exact solution is below 1e300 (a stiff L whose shifted exponential
    overflows used to give NaN, from inf * 0, and a crash in the
    abstraction); the batch version agrees."""
    import mpmath as mp

    from symctl.dynamics import growth_radius_batch

    L, r0, w, tau = problem
    r = growth_radius(L, r0, w, tau)
    rb = growth_radius_batch(L[None], r0, w, tau)[0]
    exact = _exact_radius(L, r0, w, tau)
    for got in (r, rb):
        assert not np.isnan(got).any()
        for i, e in enumerate(exact):
            assert mp.mpf(float(got[i])) >= e, (i, got[i], e)
            if e < 1e300:
                assert np.isfinite(got[i]), (i, e)


def test_a_stiff_coupled_pair_has_a_finite_radius():
    """x' = -100 x + 100 y, y' = 100 x - 100 y over 10 s: exp(L tau) is
    about [[1/2, 1/2], [1/2, 1/2]], while the shifted exp((L + 100 I) tau)
    is about e^1000."""
    L = np.array([[-100.0, 100.0], [100.0, -100.0]])
    r = growth_radius(L, np.array([0.05, 0.05]), np.zeros(2), 10.0)
    assert np.all(np.isfinite(r)) and np.all(r >= 0.05) and np.all(r < 0.0501)
