"""Numerical integration of the nominal ODE and of the growth bound.

Two quantities make a growth-bound abstraction (SCOTS's "GB" method):

* the nominal successor ``phi(tau; c, u)`` of a cell centre ``c``, by a
  fixed-step RK4 with ``substeps`` steps (:func:`rk4`; the input held, so
  :func:`at_inputs` evaluates the parts of ``f`` that read no state once);
* the radius ``r(tau)`` of the reachable box, the solution of the linear
  comparison system ``r' = L(u) r + w``, ``r(0) = r0`` (:func:`growth_radius`).

``growth_radius`` computes an *upper bound* of ``r(tau)``: with
``A = [[L, w], [0, 0]]``, ``r(tau) = (exp(tau A) [r0; 1])[:d]``.  ``A`` is
Metzler (off-diagonal entries are >= 0), so ``A + s I`` is entrywise
non-negative for ``s = max(0, -min diag A)`` and
``exp(tau A) = exp(-s tau) exp(tau (A + s I))``.  The exponential of a
non-negative matrix is bounded from above entrywise by a truncated Taylor sum
plus a bound of its remainder, and products of entrywise upper bounds of
non-negative matrices are upper bounds of the product: scaling and squaring
keeps the bound.  (An RK4 solution of ``r' = L r + w`` is a Taylor truncation
from *below* when ``L >= 0``, i.e. slightly unsound.)
"""

from __future__ import annotations

import math

import numpy as np


def at_inputs(f, u):
    """``x -> f(x, u)`` for inputs ``u`` held over many evaluations: a spec's
    ``f`` (``f.at_inputs``) evaluates every part that reads no state once
    (the same values bit for bit); call it under ``np.errstate(all="ignore")``."""
    at = getattr(f, "at_inputs", None)
    return at(u) if at is not None else (lambda x: f(x, u))


def rk4(f, x0, u, tau, substeps):
    """Fixed-step classical Runge-Kutta.

    Parameters
    ----------
    f : callable
        ``f(x, u) -> (d, M)`` for ``x`` (d, M) and ``u`` (m, M); for a
        spec's ``f`` (``f.at_inputs``) every part that reads no state is
        evaluated once for the held ``u``.
    x0 : ndarray (d, M), float64
    u : ndarray (m, M), float64
        Held constant over ``[0, tau]`` (zero-order hold).
    tau : float
    substeps : int

    Returns
    -------
    ndarray (d, M), float64
        The state after ``tau``.
    """
    h = tau / substeps
    x = np.array(x0, dtype=np.float64, copy=True)
    fx = at_inputs(f, u)
    with np.errstate(all="ignore"):
        for _ in range(substeps):
            k1 = fx(x)
            k2 = fx(x + (0.5 * h) * k1)
            k3 = fx(x + (0.5 * h) * k2)
            k4 = fx(x + h * k3)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _expm_upper_nonneg(B, shift=0.0):
    """Entrywise upper bound of ``exp(B - shift I)`` for an entrywise
    non-negative square matrix ``B`` (float64) and ``shift >= 0``: by scaling
    and squaring, ``exp(B - shift I) = (exp(M) e^(-shift / 2^q))^(2^q)`` with
    ``M = B / 2^q``; the factor ``e^(-shift / 2^q)`` is applied before the
    squarings (an upper bound of a non-negative matrix squares to an upper
    bound of its square), so a stiff matrix whose ``exp(B)`` alone would
    overflow gets a finite bound when ``exp(B - shift I)`` is moderate."""
    n = B.shape[0]
    norm = float(np.abs(B).sum(axis=1).max()) if n else 0.0  # infinity norm
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    M = B / (2.0 ** squarings)
    mnorm = norm / (2.0 ** squarings)  # <= 0.5
    K = 18
    term = np.eye(n)
    E = np.eye(n)
    for k in range(1, K + 1):
        term = term @ M / k
        E = E + term
    # remainder sum_{k>K} M^k/k!: every entry <= ||M||^{K+1}/(K+1)! * e^{||M||}
    tail = mnorm ** (K + 1) / math.factorial(K + 1) * math.exp(mnorm)
    E = E + tail
    E = E * (1.0 + 1e-14)  # rounding of the sums
    if shift:
        E = E * (math.exp(-shift / 2.0 ** squarings) * (1.0 + 1e-15))
    for _ in range(squarings):
        E = (E @ E) * (1.0 + 1e-14)
    return E


def growth_radius(L, r0, w, tau):
    """Upper bound of the solution of ``r' = L r + w`` at ``tau``.

    Parameters
    ----------
    L : ndarray (d, d), float64
        Metzler matrix (off-diagonal >= 0).
    r0 : ndarray (d,), float64, >= 0
    w : ndarray (d,), float64, >= 0
    tau : float, > 0

    Returns
    -------
    ndarray (d,), float64
    """
    d = L.shape[0]
    A = np.zeros((d + 1, d + 1))
    A[:d, :d] = L
    A[:d, d] = w
    off = A - np.diag(np.diag(A))
    if (off < 0).any():
        raise ValueError("growth bound has a negative off-diagonal entry")
    s = max(0.0, -float(np.diag(A).min()))
    B = tau * (A + s * np.eye(d + 1))
    with np.errstate(over="ignore", invalid="ignore"):
        E = _expm_upper_nonneg(B) * math.exp(-s * tau) * (1.0 + 1e-14)
        if s > 0 and not np.all(np.isfinite(E)):
            # exp(B) overflows although exp(L tau) may be moderate (a stiff
            # L): the shift goes in before the squarings
            E = _expm_upper_nonneg(B, s * tau) * (1.0 + 1e-14)
        v = np.concatenate([np.asarray(r0, dtype=np.float64), [1.0]])
        out = (E @ v)[:d] + _underflow_slack(A[None], v[None])[0]
    # a bound beyond the doubles is no bound: +inf (never NaN, from inf * 0)
    return np.where(np.isnan(out), np.inf, out)


#: Added to an entry of a growth radius that the exact solution makes
#: positive: it covers what underflow may lose below the normal range
#: (each operation's error there is at most 2**-1075), and leaves every radius
#: above about 2**-940 bit for bit as it was (it is far below half an ulp).
_TINY = 2.0 ** -1000


def _underflow_slack(A, v):
    """(P, d) float64: :data:`_TINY` where ``(exp(A tau) v)_i`` is positive
    (some ``j`` with ``v_j > 0`` reaches ``i`` along the positive entries of
    ``A``, the ``w`` column included), else 0, for a stack ``A`` (P, d+1,
    d+1) and ``v`` (P, d+1).  Without it a disturbance bound below the
    normal range could give a radius of 0 (as ``w tau`` underflows), below
    the exact one."""
    P, n, _ = A.shape
    edge = (A > 0) & ~np.eye(n, dtype=bool)[None]
    reach = v > 0
    for _ in range(n):
        nxt = reach | np.any(edge & reach[:, None, :], axis=2)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    return np.where(reach[:, :n - 1], _TINY, 0.0)


def _expm_upper_nonneg_batch(B, shift=None):
    """:func:`_expm_upper_nonneg` for a stack ``B`` (P, n, n) of entrywise
    non-negative matrices.  Each matrix gets the number of squarings its own
    norm asks for, so its bound does not depend on the other matrices of the
    stack (a block of a decomposed grid computes the same bits as the whole
    grid, :mod:`symctl.blocks`)."""
    P, n, _ = B.shape
    norms = np.abs(B).sum(axis=2).max(axis=1) if P else np.zeros(0)
    with np.errstate(divide="ignore"):
        sq = np.where(norms > 0.5, np.ceil(np.log2(np.maximum(norms, 0.5))) + 1, 0)
    sq = np.maximum(sq, 0).astype(np.int64)
    E = np.empty((P, n, n))
    for squarings in np.unique(sq):
        sel = np.flatnonzero(sq == squarings)
        E[sel] = _expm_squarings(B[sel], norms[sel], int(squarings),
                                 None if shift is None else shift[sel])
    return E


def _expm_squarings(B, norms, squarings, shift=None):
    """The bound of :func:`_expm_upper_nonneg_batch` with a given number of
    squarings (``shift`` (P,): as in :func:`_expm_upper_nonneg`)."""
    P, n, _ = B.shape
    M = B / (2.0 ** squarings)
    mnorm = norms / (2.0 ** squarings)
    K = 18
    term = np.broadcast_to(np.eye(n), (P, n, n)).copy()
    E = term.copy()
    for k in range(1, K + 1):
        term = np.matmul(term, M) / k
        E = E + term
    tail = mnorm ** (K + 1) / math.factorial(K + 1) * np.exp(mnorm)
    E = E + tail[:, None, None]
    E = E * (1.0 + 1e-14)
    if shift is not None:
        E = E * (np.exp(-shift / 2.0 ** squarings) * (1.0 + 1e-15))[:, None, None]
    for _ in range(squarings):
        E = np.matmul(E, E) * (1.0 + 1e-14)
    return E


def growth_radius_batch(L, r0, w, tau):
    """:func:`growth_radius` for many matrices at once.

    Parameters
    ----------
    L : ndarray (P, d, d), float64
        Metzler matrices.
    r0 : ndarray (d,) or (P, d), float64, >= 0
    w : ndarray (d,), float64, >= 0
    tau : float, > 0

    Returns
    -------
    ndarray (P, d), float64
        Upper bounds of ``r(tau)``, one row per matrix.
    """
    L = np.asarray(L, dtype=np.float64)
    P, d, _ = L.shape
    A = np.zeros((P, d + 1, d + 1))
    A[:, :d, :d] = L
    A[:, :d, d] = np.asarray(w, dtype=np.float64)
    off = A - A * np.eye(d + 1)[None]
    if (off < 0).any():
        raise ValueError("growth bound has a negative off-diagonal entry")
    diag = np.diagonal(A, axis1=1, axis2=2)
    s = np.maximum(0.0, -diag.min(axis=1))
    B = tau * (A + s[:, None, None] * np.eye(d + 1)[None])
    with np.errstate(over="ignore", invalid="ignore"):
        E = _expm_upper_nonneg_batch(B) * np.exp(-s * tau)[:, None, None] * (1.0 + 1e-14)
        redo = np.flatnonzero((s > 0) & ~np.all(np.isfinite(E), axis=(1, 2)))
        if redo.size:  # stiff matrices (see growth_radius)
            E[redo] = _expm_upper_nonneg_batch(B[redo], s[redo] * tau) * (1.0 + 1e-14)
    v = np.concatenate([np.broadcast_to(np.asarray(r0, dtype=np.float64), (P, d)),
                        np.ones((P, 1))], axis=1)
    # E v, summed in one fixed order per row (elementwise operations only:
    # einsum's order depends on the stack's size, and a block of a decomposed
    # grid must compute the same bits as the whole grid)
    with np.errstate(over="ignore", invalid="ignore"):
        out = E[:, :d, 0] * v[:, 0:1]
        for j in range(1, d + 1):
            out = out + E[:, :d, j] * v[:, j:j + 1]
        out = out + _underflow_slack(A, v)
    return np.where(np.isnan(out), np.inf, out)
