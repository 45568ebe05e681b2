"""Sound interval evaluation of expression trees over boxes, vectorized.

Every node of an expression tree (:class:`symctl.expr.Node`) evaluates to an
:class:`Interval`: arrays ``lo``, ``hi`` (float64, one entry per box, numpy
broadcasting) and ``defined`` (bool), with the set-based semantics of IEEE
1788: for every box ``X``

    ``[lo, hi]  ⊇  { f(x) : x ∈ X, f defined at x }``   (exact real values),

and ``defined`` is True only where ``f`` is certainly defined on the whole
box.  ``lo <= hi`` always; an endpoint is never ``nan`` (``nan`` from an
endpoint formula becomes ``-inf`` below, ``+inf`` above).

Rounding
--------
numpy rounds to nearest.  The basic operations ``+ - * /`` and ``sqrt`` are
correctly rounded (IEEE 754), so widening each computed endpoint by one ulp
outwards (``nextafter``) encloses the exact endpoint.  The transcendental
functions of libm (and of the SIMD code numpy dispatches to on some CPUs) are
only accurate to a few ulps; their endpoints are widened by :data:`ULPS`
steps (5: covers SVML's stated 4 ulps and glibc's measured <= 2, plus the
half ulp of the correctly rounded reference).  Decimal literals that are not
doubles (``0.91``) and the constants ``pi`` and ``e`` are enclosed by their
two neighbouring doubles.

Functions
---------
Monotone functions take their endpoints; ``cosh``, even powers and ``abs``
their minimum at 0; ``sin`` and ``cos`` reach ``±1`` where a multiple of
``pi/2`` may lie in the box (decided with a margin of ``1e-15`` relative, so
in doubt the extremum counts as inside; boxes wider than ``2 pi`` or beyond
``|x| > 2**20`` give ``[-1, 1]``); ``tan`` is the whole line (and undefined)
where a pole ``pi/2 + k pi`` may lie in the box; ``atan2`` takes the corners
of boxes away from the origin and the branch cut (the negative x-axis), and
``[-pi, pi]`` otherwise; division by an interval containing 0 gives the
half-lines or the whole line and clears ``defined``; ``x**n`` with an integer
literal ``n`` is the power function (``[-1, 1]**2 = [0, 1]``, not
``[-1, 1]*[-1, 1]``), other powers ``exp(y log x)`` over ``x >= 0``.

Predicates
----------
A comparison over a box is certainly true, certainly false, or undefined
somewhere (an operand undefined); :func:`decide` returns which of the three
values the predicate *may* take at some point of the box, combining ``and``,
``or``, ``not`` in Kleene's three-valued logic.  A set ``{x : P(x)}`` is
inner-approximated by the boxes where ``P`` is certainly true (and defined)
everywhere, outer-approximated by those where it may be true or undefined.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .expr import FUNCTIONS

__all__ = ["Interval", "evaluate", "decide", "certainly", "possibly", "ULPS", "point", "box"]

#: Outward rounding, in ulps, of every function of the expression language
#: (one table: change it here when numpy, libm or the CPU changes; the tests
#: check it against mpmath).  Basic operations and sqrt are correctly rounded.
ULPS = {
    "+": 1, "-": 1, "*": 1, "/": 1, "sqrt": 1,
    "**": 5, "exp": 5, "log": 5, "log10": 5, "sin": 5, "cos": 5, "tan": 5,
    "asin": 5, "acos": 5, "atan": 5, "atan2": 5, "sinh": 5, "cosh": 5, "tanh": 5,
    "hypot": 5,
}

#: Beyond this magnitude sin and cos give [-1, 1] and tan the whole line.
TRIG_CUTOFF = 2.0 ** 20

_INF = np.inf


def _check_subnormals():
    """Outward rounding needs gradual underflow; a library compiled with
    -ffast-math can switch it off for the whole process (FTZ/DAZ)."""
    tiny = np.nextafter(np.float64(0.0), np.float64(1.0))
    if tiny == 0.0 or tiny * np.float64(1.0) == 0.0 or math.nextafter(0.0, 1.0) * 1.0 == 0.0:
        raise RuntimeError("subnormal numbers are flushed to zero in this process (FTZ/DAZ, e.g. "
                           "a library built with -ffast-math): interval bounds would be unsound")


_check_subnormals()


def _down(x, k=1):
    x = np.asarray(x, dtype=np.float64)
    for _ in range(k):
        x = np.nextafter(x, -_INF)
    return np.where(np.isnan(x), -_INF, x)


def _up(x, k=1):
    x = np.asarray(x, dtype=np.float64)
    for _ in range(k):
        x = np.nextafter(x, _INF)
    return np.where(np.isnan(x), _INF, x)


class Interval:
    """Intervals ``[lo, hi]`` (arrays, broadcastable) with a ``defined`` flag.

    Attributes
    ----------
    lo, hi : ndarray, float64
    defined : ndarray, bool
        The function is certainly defined on the whole box.
    """

    __slots__ = ("lo", "hi", "defined")

    def __init__(self, lo, hi, defined=True):
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.defined = np.asarray(defined, dtype=bool)

    def __repr__(self):
        return f"Interval(lo={self.lo!r}, hi={self.hi!r}, defined={self.defined!r})"

    @property
    def mag(self):
        """``max |x|`` over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    @property
    def mig(self):
        """``min |x|`` over the interval."""
        return np.where(self.lo >= 0, self.lo, np.where(self.hi <= 0, -self.hi, 0.0))


def point(x):
    """The thin interval ``[x, x]`` of doubles ``x``."""
    return Interval(x, x, True)


def box(lo, hi):
    """The interval ``[lo, hi]`` of doubles."""
    return Interval(lo, hi, True)


def _hull(a, b):
    return Interval(np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi), a.defined & b.defined)


def _where(mask, a, b):
    return Interval(np.where(mask, a.lo, b.lo), np.where(mask, a.hi, b.hi),
                    np.where(mask, a.defined, b.defined))


# -- arithmetic ---------------------------------------------------------------

def _add(a, b):
    with np.errstate(over="ignore"):  # (a sum beyond the doubles: the bound is +-inf)
        return Interval(_down(a.lo + b.lo), _up(a.hi + b.hi), a.defined & b.defined)


def _sub(a, b):
    with np.errstate(over="ignore"):
        return Interval(_down(a.lo - b.hi), _up(a.hi - b.lo), a.defined & b.defined)


def _neg(a):
    return Interval(-a.hi, -a.lo, a.defined)


def _products(a, b):
    with np.errstate(invalid="ignore", over="ignore"):
        ps = [a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi]
    return [np.where(np.isnan(p), 0.0, p) for p in ps]  # 0 * inf := 0


def _mul(a, b):
    ps = _products(a, b)
    lo = np.minimum(np.minimum(ps[0], ps[1]), np.minimum(ps[2], ps[3]))
    hi = np.maximum(np.maximum(ps[0], ps[1]), np.maximum(ps[2], ps[3]))
    return Interval(_down(lo), _up(hi), a.defined & b.defined)


def _div(a, b):
    with np.errstate(all="ignore"):
        qs = [a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi]
        qlo = [np.where(np.isnan(q), -_INF, q) for q in qs]
        qhi = [np.where(np.isnan(q), _INF, q) for q in qs]
        lo = _down(np.minimum(np.minimum(qlo[0], qlo[1]), np.minimum(qlo[2], qlo[3])))
        hi = _up(np.maximum(np.maximum(qhi[0], qhi[1]), np.maximum(qhi[2], qhi[3])))
        zero_in = (b.lo <= 0) & (b.hi >= 0)
        a_zero = (a.lo == 0) & (a.hi == 0)
        a_nonneg, a_nonpos = a.lo >= 0, a.hi <= 0
        # y in (0, b.hi]
        right = (b.lo == 0) & (b.hi > 0)
        r_lo = np.where(a_nonneg, _down(a.lo / b.hi), -_INF)
        r_hi = np.where(a_nonneg, _INF, np.where(a_nonpos, _up(a.hi / b.hi), _INF))
        # y in [b.lo, 0)
        left = (b.lo < 0) & (b.hi == 0)
        l_lo = np.where(a_nonneg, -_INF, np.where(a_nonpos, _down(a.hi / b.lo), -_INF))
        l_hi = np.where(a_nonneg, _up(a.lo / b.lo), _INF)
        lo = np.where(zero_in, np.where(right, r_lo, np.where(left, l_lo, -_INF)), lo)
        hi = np.where(zero_in, np.where(right, r_hi, np.where(left, l_hi, _INF)), hi)
        interior = (b.lo < 0) & (b.hi > 0)
        lo = np.where(interior & a_zero, 0.0, lo)
        hi = np.where(interior & a_zero, 0.0, hi)
        lo = np.where(np.isnan(lo), -_INF, lo)
        hi = np.where(np.isnan(hi), _INF, hi)
    return Interval(lo, hi, a.defined & b.defined & ~zero_in)


def _pown(a, n):
    """``a**n`` for integer-valued ``n`` (array)."""
    k = ULPS["**"]
    with np.errstate(all="ignore"):
        pl, ph = np.power(a.lo, n), np.power(a.hi, n)
        even = np.mod(n, 2) == 0
        zero_in = (a.lo <= 0) & (a.hi >= 0)
        # n > 0
        lo_p = np.where(even & zero_in, 0.0,
                        np.where(even & (a.hi <= 0), ph, pl))
        hi_p = np.where(even & zero_in, np.maximum(pl, ph),
                        np.where(even & (a.hi <= 0), pl, ph))
        # n < 0: 1 / x**|n|
        pos, neg_ = a.lo > 0, a.hi < 0
        lo_odd = np.where(pos | neg_, ph, np.where(a.lo == 0, ph, -_INF))
        hi_odd = np.where(pos | neg_, pl, np.where(a.hi == 0, pl, _INF))
        lo_even = np.where(pos, ph, np.where(neg_, pl, np.minimum(pl, ph)))
        hi_even = np.where(pos, pl, np.where(neg_, ph, _INF))
        lo_n = np.where(even, lo_even, lo_odd)
        hi_n = np.where(even, hi_even, hi_odd)
        lo = np.where(n > 0, lo_p, np.where(n < 0, lo_n, 1.0))
        hi = np.where(n > 0, hi_p, np.where(n < 0, hi_n, 1.0))
        lo = _down(lo, k)
        hi = _up(hi, k)
        lo = np.where(n == 0, 1.0, np.where(even, np.maximum(lo, 0.0), lo))
        hi = np.where(n == 0, 1.0, hi)
        defined = ~((n < 0) & zero_in)
    return lo, hi, defined


def _pow(a, b):
    k = ULPS["**"]
    with np.errstate(all="ignore"):
        n = b.lo
        thin_int = (b.lo == b.hi) & np.isfinite(n) & (np.floor(n) == n)
        n_safe = np.where(thin_int, n, 2.0)
        plo, phi, pdef = _pown(a, n_safe)
        # general: exp(y log x) over x >= 0 (corners), plus negative bases
        # where y may be an integer
        xl, xh = np.maximum(a.lo, 0.0), np.maximum(a.hi, 0.0)
        cs = [np.power(xl, b.lo), np.power(xl, b.hi), np.power(xh, b.lo), np.power(xh, b.hi)]
        clo = [np.where(np.isnan(c), -_INF, c) for c in cs]
        chi = [np.where(np.isnan(c), _INF, c) for c in cs]
        glo = np.maximum(_down(np.minimum(np.minimum(clo[0], clo[1]), np.minimum(clo[2], clo[3])), k), 0.0)
        ghi = _up(np.maximum(np.maximum(chi[0], chi[1]), np.maximum(chi[2], chi[3])), k)
        neg_base = a.lo < 0
        int_in_y = np.floor(b.hi) >= b.lo
        whole = neg_base & int_in_y
        glo = np.where(whole, -_INF, glo)
        ghi = np.where(whole, _INF, ghi)
        gdef = (a.lo > 0) | ((a.lo >= 0) & (b.lo > 0))
        lo = np.where(thin_int, plo, glo)
        hi = np.where(thin_int, phi, ghi)
        defined = np.where(thin_int, pdef, gdef)
    return Interval(lo, hi, a.defined & b.defined & defined)


def _mod(a, b):
    """Floored modulo ``a - floor(a/b) b`` (the sign of ``b``)."""
    with np.errstate(all="ignore"):
        c = b.lo
        thin = (b.lo == b.hi) & (c != 0) & np.isfinite(c)
        cs = np.where(thin, c, 1.0)
        q = _div(a, point(cs))
        kq = np.floor(q.lo)
        same = thin & (kq == np.floor(q.hi)) & np.isfinite(kq)
        kq = np.where(same, kq, 0.0)
        r = _sub(a, _mul(point(kq), point(cs)))
        rng_lo = np.minimum(np.minimum(b.lo, 0.0), 0.0)
        rng_hi = np.maximum(b.hi, 0.0)
        lo = np.where(same, np.maximum(r.lo, rng_lo), rng_lo)
        hi = np.where(same, np.minimum(r.hi, rng_hi), rng_hi)
        lo = np.minimum(lo, hi)
    zero_in = (b.lo <= 0) & (b.hi >= 0)
    return Interval(lo, hi, a.defined & b.defined & ~zero_in)


# -- elementary functions -------------------------------------------------------

def _increasing(fn, name, clamp_lo=-_INF, clamp_hi=_INF):
    k = ULPS[name]

    def f(a):
        with np.errstate(all="ignore"):
            lo = np.maximum(_down(fn(a.lo), k), clamp_lo)
            hi = np.minimum(_up(fn(a.hi), k), clamp_hi)
        return Interval(lo, np.maximum(lo, hi), a.defined)
    return f


_PI_LO, _PI_HI = float(np.nextafter(np.pi, -_INF)), float(np.nextafter(np.pi, _INF))
_HALF_PI_HI = float(np.nextafter(np.pi / 2, _INF))
_HALF_PI = np.pi / 2


def _sqrt(a):
    with np.errstate(all="ignore"):
        lo = np.maximum(_down(np.sqrt(np.maximum(a.lo, 0.0))), 0.0)
        hi = _up(np.sqrt(np.maximum(a.hi, 0.0)))
    return Interval(lo, hi, a.defined & (a.lo >= 0))


def _logf(fn, name):
    k = ULPS[name]

    def f(a):
        with np.errstate(all="ignore"):
            lo = _down(fn(np.maximum(a.lo, 0.0)), k)
            hi = _up(fn(np.maximum(a.hi, 0.0)), k)
        return Interval(lo, np.maximum(lo, hi), a.defined & (a.lo > 0))
    return f


def _cosh(a):
    k = ULPS["cosh"]
    with np.errstate(all="ignore"):
        cl, ch = np.cosh(a.lo), np.cosh(a.hi)
        zero_in = (a.lo <= 0) & (a.hi >= 0)
        lo = np.where(zero_in, 1.0, np.minimum(cl, ch))
        hi = np.maximum(cl, ch)
        lo = np.maximum(_down(lo, k), 1.0)
        hi = _up(hi, k)
    return Interval(lo, hi, a.defined)


def _asin(a):
    k = ULPS["asin"]
    with np.errstate(all="ignore"):
        lo = np.maximum(_down(np.arcsin(np.clip(a.lo, -1.0, 1.0)), k), -_HALF_PI_HI)
        hi = np.minimum(_up(np.arcsin(np.clip(a.hi, -1.0, 1.0)), k), _HALF_PI_HI)
    return Interval(lo, np.maximum(lo, hi), a.defined & (a.lo >= -1) & (a.hi <= 1))


def _acos(a):
    k = ULPS["acos"]
    with np.errstate(all="ignore"):
        lo = np.maximum(_down(np.arccos(np.clip(a.hi, -1.0, 1.0)), k), 0.0)
        hi = np.minimum(_up(np.arccos(np.clip(a.lo, -1.0, 1.0)), k), _PI_HI)
    return Interval(lo, np.maximum(lo, hi), a.defined & (a.lo >= -1) & (a.hi <= 1))


def _quarter_points(lo, hi):
    """For each residue r in 0..3: whether a point ``(4k + r) pi/2`` may lie
    in ``[lo, hi]`` (in doubt: yes).  Only for finite, moderate endpoints."""
    t_lo = lo / _HALF_PI
    t_hi = hi / _HALF_PI
    # |t computed - t exact| <= |t| * 2.3e-16 (the division and the double pi/2)
    m_lo = t_lo - (np.abs(t_lo) * 1e-15 + 1e-300)
    m_hi = t_hi + (np.abs(t_hi) * 1e-15 + 1e-300)
    c = np.ceil(m_lo)
    out = []
    for r in range(4):
        first = c + np.mod(r - c, 4.0)
        out.append(first <= m_hi)
    return out


def _trig_setup(a):
    finite = np.isfinite(a.lo) & np.isfinite(a.hi)
    wide = ~finite | (a.hi - a.lo >= 2 * np.pi) | (np.maximum(np.abs(a.lo), np.abs(a.hi)) > TRIG_CUTOFF)
    lo = np.where(wide, 0.0, a.lo)
    hi = np.where(wide, 0.0, a.hi)
    return wide, lo, hi


def _sincos(fn, name, r_max, r_min):
    k = ULPS[name]

    def f(a):
        with np.errstate(all="ignore"):
            wide, lo, hi = _trig_setup(a)
            vl, vh = fn(lo), fn(hi)
            rlo = _down(np.minimum(vl, vh), k)
            rhi = _up(np.maximum(vl, vh), k)
            q = _quarter_points(lo, hi)
            rhi = np.where(q[r_max], 1.0, rhi)
            rlo = np.where(q[r_min], -1.0, rlo)
            rlo = np.where(wide, -1.0, np.maximum(rlo, -1.0))
            rhi = np.where(wide, 1.0, np.minimum(rhi, 1.0))
        return Interval(rlo, rhi, a.defined)
    return f


def _tan(a):
    k = ULPS["tan"]
    with np.errstate(all="ignore"):
        wide, lo, hi = _trig_setup(a)
        q = _quarter_points(lo, hi)
        pole = wide | (a.hi - a.lo >= np.pi) | q[1] | q[3]
        rlo = np.where(pole, -_INF, _down(np.tan(lo), k))
        rhi = np.where(pole, _INF, _up(np.tan(hi), k))
    return Interval(rlo, rhi, a.defined & ~pole)


def _atan2(y, x):
    k = ULPS["atan2"]
    with np.errstate(all="ignore"):
        origin = (x.lo <= 0) & (x.hi >= 0) & (y.lo <= 0) & (y.hi >= 0)
        cut = (x.lo < 0) & (y.lo <= 0) & (y.hi >= 0)
        cs = [np.arctan2(y.lo, x.lo), np.arctan2(y.lo, x.hi), np.arctan2(y.hi, x.lo),
              np.arctan2(y.hi, x.hi)]
        clo = [np.where(np.isnan(c), -_INF, c) for c in cs]
        chi = [np.where(np.isnan(c), _INF, c) for c in cs]
        lo = _down(np.minimum(np.minimum(clo[0], clo[1]), np.minimum(clo[2], clo[3])), k)
        hi = _up(np.maximum(np.maximum(chi[0], chi[1]), np.maximum(chi[2], chi[3])), k)
        full = origin | cut
        lo = np.maximum(np.where(full, -_PI_HI, lo), -_PI_HI)
        hi = np.minimum(np.where(full, _PI_HI, hi), _PI_HI)
    return Interval(lo, np.maximum(lo, hi), x.defined & y.defined & ~origin)


def _hypot(a, b):
    k = ULPS["hypot"]
    with np.errstate(all="ignore"):
        lo = np.maximum(_down(np.hypot(a.mig, b.mig), k), 0.0)
        hi = _up(np.hypot(a.mag, b.mag), k)
    return Interval(lo, hi, a.defined & b.defined)


def _abs(a):
    return Interval(a.mig, a.mag, a.defined)


def _nary(fn):
    def f(*args):
        lo, hi, d = args[0].lo, args[0].hi, args[0].defined
        for a in args[1:]:
            lo, hi, d = fn(lo, a.lo), fn(hi, a.hi), d & a.defined
        return Interval(lo, hi, d)
    return f


_min = _nary(np.minimum)
_max = _nary(np.maximum)


def _clip(x, lo, hi):
    return _min(_max(x, lo), hi)


def _monotone_exact(fn):
    def f(a):
        with np.errstate(all="ignore"):
            return Interval(fn(a.lo), fn(a.hi), a.defined)
    return f


def _dmax(a, b, da, db):
    """Clarke derivative of ``max(a, b)``: ``da`` where a > b surely, ``db``
    where b > a surely, else the hull."""
    return _where(a.lo > b.hi, da, _where(b.lo > a.hi, db, _hull(da, db)))


def _dmin(a, b, da, db):
    return _where(a.hi < b.lo, da, _where(b.hi < a.lo, db, _hull(da, db)))


_OPS = {
    "+": _add, "-": _sub, "*": _mul, "/": _div, "**": _pow, "%": _mod, "mod": _mod,
    "neg": _neg, "pos": lambda a: a,
    "sqrt": _sqrt,
    "exp": _increasing(np.exp, "exp", clamp_lo=0.0),
    "log": _logf(np.log, "log"),
    "log10": _logf(np.log10, "log10"),
    "sinh": _increasing(np.sinh, "sinh"),
    "tanh": _increasing(np.tanh, "tanh", -1.0, 1.0),
    "atan": _increasing(np.arctan, "atan", -_HALF_PI_HI, _HALF_PI_HI),
    "cosh": _cosh,
    "asin": _asin,
    "acos": _acos,
    "sin": _sincos(np.sin, "sin", 1, 3),
    "cos": _sincos(np.cos, "cos", 0, 2),
    "tan": _tan,
    "atan2": _atan2,
    "hypot": _hypot,
    "abs": _abs,
    "min": _min,
    "max": _max,
    "clip": _clip,
    "floor": _monotone_exact(np.floor),
    "ceil": _monotone_exact(np.ceil),
    "sign": _monotone_exact(np.sign),
    "dmax": _dmax,
    "dmin": _dmin,
}

assert set(FUNCTIONS) <= set(_OPS), sorted(set(FUNCTIONS) - set(_OPS))


def _constant(node):
    v = node.value
    if node.op == "num" and node.exact:
        return point(v)
    if not math.isfinite(v):
        return point(v)
    return Interval(_down(v), _up(v), True)


def evaluate(tree, env):
    """Interval enclosure of an expression tree over boxes.

    Parameters
    ----------
    tree : symctl.expr.Node
    env : mapping str -> Interval
        The boxes: one interval per ``var`` name (arrays broadcast together).

    Returns
    -------
    Interval
    """
    op = tree.op
    if op in ("num", "const"):
        return _constant(tree)
    if op == "var":
        return env[tree.name]
    fn = _OPS.get(op)
    if fn is None:
        raise ValueError(f"not an arithmetic node: {op!r}")
    return fn(*[evaluate(a, env) for a in tree.args])


_CMP = {
    # op: (may be true, may be false) from the intervals a, b
    "<=": lambda a, b: (a.lo <= b.hi, a.hi > b.lo),
    "<": lambda a, b: (a.lo < b.hi, a.hi >= b.lo),
    ">=": lambda a, b: (a.hi >= b.lo, a.lo < b.hi),
    ">": lambda a, b: (a.hi > b.lo, a.lo <= b.hi),
    "==": lambda a, b: ((a.lo <= b.hi) & (b.lo <= a.hi),
                        ~((a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo))),
    "!=": lambda a, b: (~((a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)),
                        (a.lo <= b.hi) & (b.lo <= a.hi)),
}


def decide(tree, env):
    """Which truth values a predicate may take at some point of each box.

    Pointwise, a comparison is true, false, or undefined (an operand is not
    defined there); ``and``, ``or``, ``not`` follow Kleene's three-valued
    logic.  Over a box this returns over-approximations of the values taken.

    Returns
    -------
    (may_true, may_false, may_undefined) : tuple of ndarray, bool
    """
    op = tree.op
    if op in _CMP:
        a, b = evaluate(tree.args[0], env), evaluate(tree.args[1], env)
        t, f = _CMP[op](a, b)
        u = ~(a.defined & b.defined)
        return np.asarray(t), np.asarray(f), np.asarray(u)
    if op == "not":
        t, f, u = decide(tree.args[0], env)
        return f, t, u
    if op in ("and", "or"):
        parts = [decide(a, env) for a in tree.args]

        def all_(xs):
            return functools.reduce(np.logical_and, xs)

        def any_(xs):
            return functools.reduce(np.logical_or, xs)

        u_any = any_([p[2] for p in parts])
        if op == "and":
            return (all_([p[0] for p in parts]), any_([p[1] for p in parts]),
                    u_any & all_([p[0] | p[2] for p in parts]))
        return (any_([p[0] for p in parts]), all_([p[1] for p in parts]),
                u_any & all_([p[1] | p[2] for p in parts]))
    raise ValueError(f"not a condition node: {op!r}")


def certainly(tree, env):
    """Boxes on which the predicate holds (and is defined) everywhere: bool array
    (inner approximation)."""
    t, f, u = decide(tree, env)
    return t & ~f & ~u


def possibly(tree, env):
    """Boxes on which the predicate may hold or be undefined somewhere: bool
    array (outer approximation)."""
    t, f, u = decide(tree, env)
    return t | u
