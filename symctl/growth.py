"""``growth_bound: auto``: the growth-bound matrix ``L(u)`` from the dynamics.

For every input ``u`` of the grid:

1. **A-priori enclosure.**  ``X0`` is the domain inflated by the measurement
   error ``z`` (and a hair more, ``1e-9`` cells: the abstraction's own
   margin), the set of all initial states of all cells.  A box ``B`` with

       X0 + [0, tau] * (F(B, u) + W)  ⊆  B,

   ``F`` the interval extension of ``f`` and ``W = [-w, w]`` the disturbance,
   contains every solution from ``X0`` on ``[0, tau]`` (Picard-Lindelöf: the
   integral operator maps the continuous functions into ``B`` to themselves,
   so the solution, unique for Lipschitz ``f``, stays in ``B``; Nedialkov,
   Jackson and Corliss, Appl. Math. Comput. 105, 1999, Lemma 1).  ``B``
   starts at ``X0`` and grows (hull with the left-hand side, inflated by 10 %
   of its width) until the inclusion holds, at most :data:`MAX_ITER` times.
   ``B`` is not clipped to the domain: a solution may leave it between two
   sampling instants, and the bound must hold where it runs.

2. **Jacobian bound.**  The partial derivatives ``df_i/dx_j`` (symbolic,
   :mod:`symctl.derivative`) are evaluated by interval arithmetic over ``B``:

       L_ii(u) = sup_B df_i/dx_i,      L_ij(u) = sup_B |df_i/dx_j|  (i != j),

   which is the matrix SCOTS's growth bound needs (its helper computes the
   same over the same kind of enclosure).

Where no derivative reads a state (a vector field affine in the state, as
the DC-DC converter's), the Jacobian is the same over every box, so step 1
is skipped and the derivatives are evaluated over ``X0`` (the enclosure is
still computed when asked for, :meth:`AutoGrowthBound.enclosure`).

Both steps are vectorized over the inputs.  A box on which ``f`` or a
derivative is not defined, or is not finite, is a spec error naming the
entry, the input and the box.
"""

from __future__ import annotations

import numpy as np

from . import intervals as I
from .derivative import NotDifferentiable, depends, diff
from .errors import SpecError

#: Growth steps of the a-priori enclosure before giving up.
MAX_ITER = 40

#: Inflation of the domain, in cells, on top of the measurement error.
DOMAIN_MARGIN = 1e-9


def derivatives(trees, state_names, key_of=None, source=None):
    """All partial derivatives ``df_i/dx_j`` of the dynamics trees
    (definitions inlined): dict ``(i, j) -> Node`` without the zero ones.

    Raises
    ------
    SpecError
        Where ``f_i`` uses a discontinuous function of a state.
    """
    out = {}
    for i, t in enumerate(trees):
        for j, x in enumerate(state_names):
            try:
                dt = diff(t, x)
            except NotDifferentiable as exc:
                key = key_of(i) if key_of else f"dynamics.{state_names[i]}"
                raise SpecError(key, f"growth_bound: auto needs a differentiable vector field, but "
                                f"{exc.node!r} is discontinuous in {x} (floor, ceil, sign and mod "
                                "are allowed only on inputs); give growth_bound explicitly",
                                source) from None
            if not (dt.op == "num" and dt.exact and dt.value == 0):
                out[(i, j)] = dt
    return out


class AutoGrowthBound:
    """``L(u)`` computed from the dynamics (``growth_bound: auto``).

    Calling it with ``u`` of shape ``(m, M)`` returns ``(M, d, d)`` (the
    contract of :attr:`symctl.spec.OdeSpec.growth_bound`); :meth:`enclosure`
    gives the a-priori boxes ``B`` it used.
    """

    auto = True

    def __init__(self, trees, states, input_names, tau, disturbance, measurement_error,
                 source=None, per_class=False):
        #: ``growth_bound: auto-per-class``: the abstraction asks :meth:`bound`
        #: per class of cells and input instead of calling the object per input.
        self.per_class = bool(per_class)
        self.trees = list(trees)
        self.state_names = [s.name for s in states]
        self.input_names = list(input_names)
        self.tau = float(tau)
        self.w = np.asarray(disturbance, dtype=np.float64)
        self.z = np.asarray(measurement_error, dtype=np.float64)
        lower = np.array([s.lower for s in states], dtype=np.float64)
        upper = np.array([s.upper for s in states], dtype=np.float64)
        width = (upper - lower) / np.array([s.count for s in states], dtype=np.float64)
        pad = self.z + DOMAIN_MARGIN * width
        self.x0_lo = I._down(lower - pad, 2)
        self.x0_hi = I._up(upper + pad, 2)
        self.source = source
        self.derivs = derivatives(self.trees, self.state_names, source=source)
        #: Whether the Jacobian reads no state (a vector field affine in the
        #: state): then ``L`` is the same over every enclosure, and calling
        #: the object skips the a-priori enclosure (:meth:`_constant`).
        self.state_free = not any(depends(t, x) for t in self.derivs.values()
                                  for x in self.state_names)
        self._cache = {}

    # -- evaluation ---------------------------------------------------------
    def _env(self, lo, hi, u):
        env = {n: I.box(lo[:, i], hi[:, i]) for i, n in enumerate(self.state_names)}
        for j, n in enumerate(self.input_names):
            env[n] = I.point(u[j])
        return env

    def _fail(self, message):
        raise SpecError("growth_bound", f"auto: {message}", self.source)

    def _at(self, u, k, lo, hi):
        at = ", ".join(f"{n}={u[q, k]:g}" for q, n in enumerate(self.input_names))
        box = ", ".join(f"{n} [{lo[k, i]:.6g}, {hi[k, i]:.6g}]" for i, n in enumerate(self.state_names))
        return f"at input {at} over the box {box}"

    def enclosure(self, u):
        """A-priori enclosure of all solutions on ``[0, tau]``: ``(lo, hi)``,
        each ``(M, d)``."""
        return self._compute(u)[1]

    def __call__(self, u):
        if self.state_free:
            return self._constant(u)
        return self._compute(u)[0]

    def _constant(self, u):
        """``L(u)`` of a Jacobian that reads no state: its interval over any
        box is its value, so it is evaluated over the (inflated) domain
        without the a-priori enclosure's iteration (whose only other product,
        the check that the vector field is defined, is made here over the
        domain: an affine field is defined everywhere or nowhere in x)."""
        u = np.asarray(u, dtype=np.float64)
        m = u.shape[0]
        shape = u.shape[1:]
        uf = u.reshape(m, -1)
        M, d = uf.shape[1], len(self.state_names)
        lo, hi = np.broadcast_to(self.x0_lo, (M, d)), np.broadcast_to(self.x0_hi, (M, d))
        env = self._env(lo, hi, uf)
        for i, t in enumerate(self.trees):
            self._defined(i, I.evaluate(t, env), np.ones(M, dtype=bool), uf, lo, hi)
        return self._jacobian_bound(env, uf, lo, hi).reshape(shape + (d, d))

    def _defined(self, i, F, where, uf, lo, hi):
        """Fail unless ``f_i``'s interval ``F`` is defined on every box
        ``where`` (M,) bool selects."""
        bad = ~np.broadcast_to(F.defined, where.shape) & where
        if bad.any():
            k = int(np.argmax(bad))
            self._fail(f"dynamics.{self.state_names[i]} is not defined everywhere "
                       f"{self._at(uf, k, lo, hi)}")

    def _compute(self, u):
        u = np.asarray(u, dtype=np.float64)
        key = (u.shape, u.tobytes())
        if key in self._cache:
            return self._cache[key]
        m = u.shape[0]
        shape = u.shape[1:]
        uf = u.reshape(m, -1)
        M, d = uf.shape[1], len(self.state_names)
        L, lo, hi = self.bound(np.broadcast_to(self.x0_lo, (M, d)), np.broadcast_to(self.x0_hi, (M, d)), uf)
        out = (L.reshape(shape + (d, d)), (lo.reshape(shape + (d,)), hi.reshape(shape + (d,))))
        self._cache = {key: out}
        return out

    def initial_boxes(self, centres, radius):
        """Initial sets of classes of cells (``per_class``): the cells'
        extent ``centres ± radius`` in the dimensions ``f`` reads (given as
        columns of ``centres`` (P, d)), the whole inflated domain in the others
        (``radius`` (d,) infinite there).  Returns ``(lo, hi)`` (P, d),
        rounded outward and clipped to :attr:`x0_lo`, :attr:`x0_hi`."""
        lo = np.where(np.isfinite(radius), I._down(centres - radius, 2), self.x0_lo)
        hi = np.where(np.isfinite(radius), I._up(centres + radius, 2), self.x0_hi)
        return np.maximum(lo, self.x0_lo), np.minimum(hi, self.x0_hi)

    def bound(self, x0l, x0h, uf):
        """``L`` for the initial boxes ``[x0l, x0h]`` (M, d) and the inputs
        ``uf`` (m, M): ``(L (M, d, d), lo (M, d), hi (M, d))``, ``[lo, hi]``
        the a-priori enclosures."""
        M, d = x0l.shape
        lo, hi = np.array(x0l, dtype=np.float64), np.array(x0h, dtype=np.float64)
        done = np.zeros(M, dtype=bool)
        step = I.box(0.0, self.tau)
        for _ in range(MAX_ITER):
            env = self._env(lo, hi, uf)
            clo, chi = np.empty((M, d)), np.empty((M, d))
            for i, t in enumerate(self.trees):
                F = I.evaluate(t, env)
                self._defined(i, F, ~done, uf, lo, hi)
                Fw = I._add(F, I.box(-self.w[i], self.w[i]))
                C = I._add(I.box(x0l[:, i], x0h[:, i]), I._mul(step, Fw))
                clo[:, i] = np.broadcast_to(C.lo, (M,))
                chi[:, i] = np.broadcast_to(C.hi, (M,))
            in_lo, in_hi = clo >= lo, chi <= hi
            done |= np.all(in_lo & in_hi, axis=1)
            if done.all():
                break
            # grow the faces that C crosses, by a tenth of their excursion
            # beyond X0 (epsilon-inflation); the others stay
            tiny = 1e-12 * (1 + np.abs(clo) + np.abs(chi))
            lo = np.where(~done[:, None] & ~in_lo, clo - 0.1 * (x0l - clo) - tiny, lo)
            hi = np.where(~done[:, None] & ~in_hi, chi + 0.1 * (chi - x0h) + tiny, hi)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                break
        if not done.all():
            k = int(np.argmax(~done))
            self._fail("cannot enclose the solutions from the domain over one sampling period "
                       f"{self._at(uf, k, lo, hi)}: the vector field grows too fast there; "
                       "shorten sampling_time or give growth_bound explicitly")
        return self._jacobian_bound(self._env(lo, hi, uf), uf, lo, hi), lo, hi

    def _jacobian_bound(self, env, uf, lo, hi):
        """``L`` (M, d, d) from the derivative trees over the boxes of
        ``env``: the upper bound of the diagonal entries, the magnitude of
        the others."""
        M, d = lo.shape
        L = np.zeros((M, d, d))
        for (i, j), t in self.derivs.items():
            D = I.evaluate(t, env)
            dl = np.broadcast_to(D.lo, (M,))
            dh = np.broadcast_to(D.hi, (M,))
            val = dh if i == j else np.maximum(np.abs(dl), np.abs(dh))
            bad = ~np.broadcast_to(D.defined, (M,)) | ~np.isfinite(val)
            if bad.any():
                k = int(np.argmax(bad))
                what = "not defined everywhere" if not np.broadcast_to(D.defined, (M,))[k] \
                    else "unbounded"
                self._fail(f"d({self.state_names[i]}')/d{self.state_names[j]} = {t!r} is {what} "
                           f"{self._at(uf, k, lo, hi)}; give growth_bound explicitly")
            L[:, i, j] = val
        return L
