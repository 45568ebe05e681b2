"""Soundness of the interval evaluator (symctl.intervals) against an exact oracle.

For every function and operator of the expression language: >= 10^5 points
of random boxes (thin ones, tiny to wide ones, boxes across poles, domain
edges and multiples of pi/2) must have their exact value (mpmath, 200 bits;
tests/mp_oracle.py) inside the computed interval, and a box marked
``defined`` must contain no point outside the function's domain.

numpy shares libm's error with the evaluator, so numpy is never the judge
where it matters: a point is settled by its float64 value only when that
value lies inside the interval by a relative margin of 1e-9 (10^7 ulps, far
beyond any libm error); every other point (near or beyond an endpoint, not
finite, or with a zero coordinate) and a random 2 % of the settled ones go to
mpmath.
"""

from __future__ import annotations

import math
import zlib

import mpmath as mp
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

import mp_oracle as O
from symctl import intervals as I
from symctl.expr import compile_expr, compile_predicate, eval_tree

NAMES = ("x", "y", "z")
POINTS = 100_000
PER_BOX = 50
BOXES = POINTS // PER_BOX


def _boxes(rng, n, kind):
    """Random boxes ``(lo, hi)``, (n,) each."""
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    if kind == "trig":
        # around multiples of pi/2 (k up to 10^6) and anywhere in [-50, 50]
        k = np.floor(10 ** rng.uniform(0, 6, n)) * sign
        c = np.where(rng.random(n) < 0.5, k * (np.pi / 2), rng.uniform(-50, 50, n))
    elif kind == "unit":  # asin, acos: across the domain edges +-1
        c = rng.uniform(-1.3, 1.3, n)
    elif kind == "exp":
        c = rng.uniform(-760, 760, n) * (rng.random(n) < 0.2) + rng.uniform(-30, 30, n)
    elif kind == "pos":  # log, sqrt: around 0 and across it
        c = sign * 10 ** rng.uniform(-8, 4, n) * (rng.random(n) < 0.8)
    elif kind == "small":
        c = rng.uniform(-4, 4, n)
    else:
        c = sign * 10 ** rng.uniform(-3, 3, n) * (rng.random(n) < 0.9)
    w = 10 ** rng.uniform(-12, 2.5, n)
    w = np.where(rng.random(n) < 0.1, 0.0, w)  # thin (point) intervals
    w = np.where(rng.random(n) < 0.1, 10 ** rng.uniform(-1, 0.3, n), w)
    lo = c - w * rng.random(n)
    hi = lo + w
    hi = np.maximum(hi, lo)
    # some boxes end exactly on 0 (division, log, sqrt, atan2, poles of x**-n)
    z = rng.random(n)
    lo = np.where(z < 0.05, 0.0, lo)
    hi = np.where((z >= 0.05) & (z < 0.1), 0.0, hi)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return lo, hi


def _points(rng, lo, hi, m, kind):
    u = rng.random((lo.size, m))
    p = lo[:, None] + u * (hi - lo)[:, None]
    p = np.clip(p, lo[:, None], hi[:, None])
    p[:, 0], p[:, 1] = lo, hi
    if kind == "trig":
        # the doubles nearest to the multiples of pi/2 inside the box, both sides
        k = np.ceil(lo / (np.pi / 2))
        for j, off in enumerate((0, 1, 2)):
            c = (k + off) * (np.pi / 2)
            for s, col in ((-np.inf, 2 + 2 * j), (np.inf, 3 + 2 * j)):
                q = np.nextafter(c, s)
                p[:, col] = np.where((q >= lo) & (q <= hi), q, p[:, col])
    if lo.size:
        zero_in = (lo <= 0) & (hi >= 0)
        p[:, -1] = np.where(zero_in, 0.0, p[:, -1])
    return p


# (expression, box kind per variable)
CASES = [
    ("x + y", "any"), ("x - y", "any"), ("x * y", "any"), ("x / y", "any"),
    ("-x", "any"), ("+x", "any"),
    ("x ** y", "pow"), ("x ** 2", "any"), ("x ** 3", "any"), ("x ** -1", "any"),
    ("x ** -2", "any"), ("x ** 0.5", "pos"), ("x ** (1/3)", "pos"), ("x ** 4", "small"),
    ("x % y", "mod"), ("mod(x, 2.5)", "small"), ("mod(x, -1.5)", "small"), ("mod(x, 2*pi)", "trig"),
    ("sin(x)", "trig"), ("cos(x)", "trig"), ("tan(x)", "trig"),
    ("asin(x)", "unit"), ("acos(x)", "unit"), ("atan(x)", "any"),
    ("atan2(y, x)", "any"),
    ("sinh(x)", "exp"), ("cosh(x)", "exp"), ("tanh(x)", "small"), ("exp(x)", "exp"),
    ("log(x)", "pos"), ("log10(x)", "pos"), ("sqrt(x)", "pos"),
    ("abs(x)", "any"), ("sign(x)", "any"), ("floor(x)", "small"), ("ceil(x)", "small"),
    ("min(x, y)", "any"), ("max(x, y, z)", "any"), ("clip(x, y, z)", "any"),
    ("hypot(x, y)", "any"),
    ("0.91 + x", "any"), ("pi * x", "any"), ("e - x", "any"), ("x / 3", "any"),
]


def _case_boxes(rng, text, kind):
    used = [n for n in NAMES if n in compile_expr(text, NAMES).names]
    out = {}
    for n in used:
        k = kind
        if kind == "pow":
            k = "pos" if n == "x" else "small"
        elif kind == "mod":
            k = "small"
        out[n] = _boxes(rng, BOXES, k)
        if kind == "pow" and n == "y":  # integer exponents too
            lo, hi = out[n]
            ints = rng.random(BOXES) < 0.3
            v = np.round(lo)
            out[n] = (np.where(ints, v, lo), np.where(ints, v, hi))
        if kind == "pow" and n == "x":  # and negative bases
            lo, hi = out[n]
            neg = rng.random(BOXES) < 0.3
            out[n] = (np.where(neg, -hi, lo), np.where(neg, -lo, hi))
    return out


def _check(tree, boxes, rng, kind, m=PER_BOX, predicate=False, per_box=False):
    """Evaluate the tree over the boxes and check sampled points exactly.
    Returns the number of points whose value was decided: inside the
    interval by a float margin, or compared with the exact value (points
    where the function is undefined or the oracle has no value are not
    counted).  With ``per_box``: ``(decided, defined)``, the number decided
    per box and the boxes the evaluator marks defined, (B,) each."""
    env = {n: I.box(lo, hi) for n, (lo, hi) in boxes.items()}
    iv = I.evaluate(tree, env)
    B = next(iter(boxes.values()))[0].size
    lo = np.broadcast_to(iv.lo, (B,))
    hi = np.broadcast_to(iv.hi, (B,))
    dfn = np.broadcast_to(iv.defined, (B,))
    assert not np.isnan(lo).any() and not np.isnan(hi).any(), "nan endpoint"
    assert (lo <= hi).all(), "lo > hi"
    pts = {n: _points(rng, a, b, m, kind) for n, (a, b) in boxes.items()}
    with np.errstate(all="ignore"):
        v = np.broadcast_to(eval_tree(tree, pts), (B, m))
        scale = np.abs(v)
        settled = np.isfinite(v) & (v > lo[:, None] + 1e-9 * scale) & (v < hi[:, None] - 1e-9 * scale)
    for p in pts.values():
        settled &= p != 0
    settled &= rng.random(settled.shape) >= 0.02
    bad = []
    per = settled.sum(axis=1)
    for b, j in zip(*np.nonzero(~settled)):
        env_p = {n: float(p[b, j]) for n, p in pts.items()}
        ex = O.value(tree, env_p)
        if ex is None:
            if dfn[b]:
                bad.append(("undefined point in a box marked defined", b, env_p))
            continue
        if mp.isnan(ex):
            # the oracle only knows that an inner value exceeds every double
            # (it stands for it by inf), e.g. sin(exp(exp(20))): a real number
            # whose exact value it cannot give; nothing to compare
            continue
        per[b] += 1
        if not (mp.mpf(float(lo[b])) <= ex <= mp.mpf(float(hi[b]))):
            bad.append((f"exact {mp.nstr(ex, 20)} outside [{lo[b]!r}, {hi[b]!r}]", b, env_p,
                        {n: (float(a[b]), float(c[b])) for n, (a, c) in boxes.items()}))
        if len(bad) > 5:
            break
    assert not bad, bad
    if per_box:
        return per, np.array(dfn)
    return int(per.sum())


@pytest.mark.property
@pytest.mark.parametrize("text,kind", CASES, ids=[c[0] for c in CASES])
def test_enclosure_contains_exact_values(text, kind):
    rng = np.random.default_rng(zlib.crc32(text.encode()))  # (hash() differs per process)
    tree = compile_expr(text, NAMES).tree
    boxes = _case_boxes(rng, text, kind)
    n = _check(tree, boxes, rng, "trig" if kind == "trig" else kind)
    # (a "pos" box reaches below 0 about half the time, to test the domain
    # marks: about half of its points are undefined there)
    assert n >= POINTS // 4, f"only {n} of {POINTS} points decided"


def test_every_function_is_covered():
    from symctl.expr import FUNCTIONS

    covered = set()
    for text, _ in CASES:
        stack = [compile_expr(text, NAMES).tree]
        while stack:
            t = stack.pop()
            covered.add(t.op)
            stack.extend(t.args)
    assert set(FUNCTIONS) - {"mod"} <= covered  # mod is the % node
    assert {"+", "-", "*", "/", "**", "%", "neg", "pos", "num", "const"} <= covered


@pytest.mark.parametrize("fn", ["sin", "cos", "tan", "tanh", "exp", "atan", "sinh", "cosh", "log"])
def test_point_intervals_hard_cases(fn):
    """Thin intervals at the doubles next to k*pi/2 (k up to 10^6), at +-0,
    subnormals, and glibc's known bad tanh argument."""
    tree = compile_expr(f"{fn}(x)", ["x"]).tree
    k = np.concatenate([np.arange(-40, 41), np.array([10**3, 10**4, 10**5, 10**6, -10**6])])
    c = k * (np.pi / 2)
    xs = np.concatenate([c, np.nextafter(c, -np.inf), np.nextafter(c, np.inf),
                         [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308,
                          float.fromhex("-0x1.0293e870e4420p-2"), 700.0, 709.78, 1e-300]])
    if fn == "log":
        xs = np.abs(xs)
    env = {"x": I.point(xs)}
    iv = I.evaluate(tree, env)
    for i, x in enumerate(xs):
        ex = O.value(tree, {"x": float(x)})
        if ex is None:
            assert not np.broadcast_to(iv.defined, xs.shape)[i]
            continue
        assert mp.mpf(float(iv.lo[i])) <= ex <= mp.mpf(float(iv.hi[i])), (fn, x)


def test_known_enclosures():
    def ev(text, lo, hi):
        iv = I.evaluate(compile_expr(text, ["x"]).tree, {"x": I.box(np.array([lo]), np.array([hi]))})
        return float(iv.lo[0]), float(iv.hi[0]), bool(np.broadcast_to(iv.defined, (1,))[0])

    assert ev("x**2", -1, 1)[:2] == (0.0, pytest.approx(1.0))  # not [-1, 1]
    assert ev("x*x", -1, 1)[0] < -0.99  # dependency: each occurrence independent
    lo, hi, d = ev("1/x", 0, 1)
    assert lo == pytest.approx(1.0) and hi == math.inf and not d
    lo, hi, d = ev("tan(x)", 1.5, 1.6)
    assert (lo, hi, d) == (-math.inf, math.inf, False)
    lo, hi, d = ev("sin(x)", 1.5, 1.6)
    assert hi == 1.0 and d
    lo, hi, d = ev("sqrt(x)", -1, 4)
    assert lo == 0.0 and hi == pytest.approx(2.0) and not d
    lo, hi, d = ev("log(x)", 0, 1)
    assert lo == -math.inf and not d
    # pi and 0.91 are enclosed, not rounded: the real numbers (the doubles
    # nearest them are on one side), checked exactly
    lo, hi, _ = ev("pi + 0*x", 0, 0)
    assert mp.mpf(lo) <= +mp.pi <= mp.mpf(hi) and lo < hi
    lo, hi, _ = ev("0.91 + 0*x", 0, 0)
    assert mp.mpf(lo) <= mp.mpf("0.91") <= mp.mpf(hi) and lo < hi


# -- random composite expressions (hypothesis) --------------------------------

_UN = ["sin", "cos", "atan", "tanh", "exp", "sqrt", "abs", "log", "cosh", "neg"]
_BIN = ["+", "-", "*", "/", "min", "max", "atan2", "hypot", "**2"]


def _expr_text():
    leaf = st.sampled_from(["x", "y", "z", "0.5", "3", "pi", "0.1"])

    def extend(ch):
        un = st.tuples(st.sampled_from(_UN), ch).map(
            lambda t: f"-({t[1]})" if t[0] == "neg" else f"{t[0]}({t[1]})")
        bi = st.tuples(st.sampled_from(_BIN), ch, ch).map(
            lambda t: f"({t[1]})**2" if t[0] == "**2" else
            (f"{t[0]}({t[1]}, {t[2]})" if t[0] in ("min", "max", "atan2", "hypot") else f"({t[1]}) {t[0]} ({t[2]})"))
        return st.one_of(un, bi)

    return st.recursive(leaf, extend, max_leaves=6)


@pytest.mark.property
@settings(max_examples=60, deadline=None)
@given(text=_expr_text(), seed=st.integers(0, 2**31))
def test_random_expressions(text, seed):
    rng = np.random.default_rng(seed)
    tree = compile_expr(text, NAMES).tree
    boxes = {n: _boxes(rng, 40, "small") for n in NAMES}
    m = 20
    per, dfn = _check(tree, boxes, rng, "small", m=m, per_box=True)
    k = int(dfn.sum())
    event("defined on " + ("no box" if k == 0 else "every box" if k == dfn.size else "some boxes"))
    if k == 0:
        # legitimately undefined (nearly) everywhere, e.g. log(-(0.5)),
        # log(x - x), sqrt(-(x*x)): the points that have a value were still
        # checked; there is no floor to require
        return
    # Every point of a box marked defined has a value, so it is decided unless
    # the oracle has no number for it (an inner value beyond every double,
    # sin(exp(exp(exp(x)))) for x > 1.9, say: even four nested exps under a
    # cos leave more than half decided).  A quarter, as in the per-function
    # test above.
    n = int(per[dfn].sum())
    assert n >= k * m // 4, f"only {n} of the {k * m} points of boxes marked defined decided"


# -- predicates ---------------------------------------------------------------

PREDICATES = [
    "x*sin(y) >= -0.91",
    "x**2 + y**2 <= 4 and not (abs(x) < 0.5)",
    "sqrt(x) > y or log(y) < x - 1",
    "0 <= x + y < 1",
    "atan2(y, x) >= 1 or x == y",
    "tan(x) > 1 or y >= 2.5",
    "not (x == y) and x != -2 and x > -2",
    "mod(x, 1) < 0.5 and floor(y) >= -1",
]


@pytest.mark.property
@pytest.mark.parametrize("text", PREDICATES)
def test_predicate_inner_outer_by_sampling(text):
    """Every sample of a cell marked certainly-true satisfies the predicate
    (exactly, mpmath), and no sample of a cell excluded by the outer
    approximation satisfies it or is undefined."""
    pred = compile_predicate(text, ["x", "y"])
    rng = np.random.default_rng(7)
    n = 4000
    cx = rng.uniform(-3, 3, n)
    cy = rng.uniform(-3, 3, n)
    w = 10 ** rng.uniform(-3, 0, n)
    env = {"x": I.box(cx - w, cx + w), "y": I.box(cy - w, cy + w)}
    inner = np.broadcast_to(I.certainly(pred.tree, env), (n,))
    outer = np.broadcast_to(I.possibly(pred.tree, env), (n,))
    assert not (inner & ~outer).any()
    assert inner.any() and (~outer).any()
    m = 25
    px = (cx - w)[:, None] + rng.random((n, m)) * (2 * w)[:, None]
    py = (cy - w)[:, None] + rng.random((n, m)) * (2 * w)[:, None]
    px[:, 0], py[:, 0] = cx - w, cy - w
    px[:, 1], py[:, 1] = cx + w, cy + w
    checked = 0
    with np.errstate(all="ignore"):
        fast = pred({"x": px, "y": py})
    for b in np.flatnonzero(inner | ~outer):
        for j in range(m):
            # float64 says the expected thing far from the boundary; decide
            # exactly where it does not, and for a sample of the rest
            if fast[b, j] == inner[b] and rng.random() > 0.1:
                continue
            t = O.truth(pred.tree, {"x": float(px[b, j]), "y": float(py[b, j])})
            if inner[b]:
                assert t is True, (text, b, px[b, j], py[b, j])
            else:
                assert t is False, (text, b, px[b, j], py[b, j])
            checked += 1
    assert checked > 0
