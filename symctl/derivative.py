"""Symbolic partial derivatives of expression trees (:class:`symctl.expr.Node`).

The usual rules (sum, product, quotient, chain rule with a table of outer
derivatives) and a few simplifications (``0 + e``, ``1 * e``, ``0 * e``,
``e ** 1``, constant exponents) keep the trees small.  Definitions must be
inlined first (:func:`symctl.expr.substitute`).

Non-smooth but Lipschitz functions get a generalized (Clarke) derivative,
which is what a growth bound needs: ``abs(u)' = sign(u) u'`` (over a box
containing 0 the interval of ``sign`` is ``[-1, 1]``), ``max(a, b)'`` is
``a'`` where ``a > b`` for sure, ``b'`` where ``b > a``, and the hull of both
otherwise (the node ``dmax``; ``dmin`` likewise).  The discontinuous
functions ``floor``, ``ceil``, ``sign`` and ``mod`` (``%``) have no such
derivative: :class:`NotDifferentiable` when they depend on the variable.
"""

from __future__ import annotations

from .expr import Node

__all__ = ["diff", "depends", "NotDifferentiable", "DISCONTINUOUS"]

#: Functions without a derivative usable in a growth bound.
DISCONTINUOUS = frozenset({"floor", "ceil", "sign", "mod", "%"})


class NotDifferentiable(ValueError):
    """A discontinuous function of the variable: ``node`` is the offending
    subtree."""

    def __init__(self, node, var):
        super().__init__(f"{node!r} is not differentiable (not even Lipschitz) in {var}")
        self.node = node
        self.var = var


def _num(v):
    return Node("num", value=float(v), exact=True, name=repr(float(v)))


ZERO, ONE, TWO = _num(0), _num(1), _num(2)


def _is(node, v):
    return node.op == "num" and node.exact and node.value == v


def depends(node, var):
    """Whether the tree reads the variable ``var``."""
    if node.op == "var":
        return node.name == var
    return any(depends(a, var) for a in node.args)


# -- smart constructors -------------------------------------------------------

def add(a, b):
    if _is(a, 0):
        return b
    if _is(b, 0):
        return a
    return Node("+", [a, b])


def sub(a, b):
    if _is(b, 0):
        return a
    if _is(a, 0):
        return neg(b)
    return Node("-", [a, b])


def neg(a):
    if _is(a, 0):
        return a
    if a.op == "neg":
        return a.args[0]
    return Node("neg", [a])


def mul(a, b):
    if _is(a, 0) or _is(b, 0):
        return ZERO
    if _is(a, 1):
        return b
    if _is(b, 1):
        return a
    return Node("*", [a, b])


def div(a, b):
    if _is(a, 0):
        return ZERO
    if _is(b, 1):
        return a
    return Node("/", [a, b])


def power(a, b):
    if _is(b, 1):
        return a
    if _is(b, 0):
        return ONE
    return Node("**", [a, b])


def call(fn, *args):
    return Node(fn, args)


def _minus_one(b):
    """``b - 1`` for an exponent, folded for integer literals."""
    if b.op == "num" and b.exact and float(b.value).is_integer() and abs(b.value) < 2**52:
        return _num(b.value - 1)
    return sub(b, ONE)


# -- the rules ----------------------------------------------------------------

def diff(node, var):
    """The partial derivative of ``node`` with respect to the variable ``var``.

    Raises
    ------
    NotDifferentiable
        Where a discontinuous function (floor, ceil, sign, mod) depends on ``var``.
    """
    if not depends(node, var):
        return ZERO
    op, a = node.op, node.args
    if op == "var":
        return ONE
    if op in DISCONTINUOUS:
        raise NotDifferentiable(node, var)
    d = [diff(x, var) for x in a] if op not in ("min", "max", "clip") else None
    if op == "+":
        return add(d[0], d[1])
    if op == "-":
        return sub(d[0], d[1])
    if op == "neg":
        return neg(d[0])
    if op == "pos":
        return d[0]
    if op == "*":
        return add(mul(d[0], a[1]), mul(a[0], d[1]))
    if op == "/":
        if _is(d[1], 0):
            return div(d[0], a[1])
        return sub(div(d[0], a[1]), div(mul(a[0], d[1]), power(a[1], TWO)))
    if op == "**":
        base, ex = a
        if not depends(ex, var):
            return mul(mul(ex, power(base, _minus_one(ex))), d[0])
        # u^v (v' log u + v u'/u), for u > 0
        return mul(node, add(mul(d[1], call("log", base)), div(mul(ex, d[0]), base)))
    if op in ("min", "max"):
        kind = "dmin" if op == "min" else "dmax"
        m, dm = a[0], diff(a[0], var)
        for c in a[1:]:
            dc = diff(c, var)
            dm = dm if (_is(dm, 0) and _is(dc, 0)) else Node(kind, [m, c, dm, dc])
            m = Node(op, [m, c])
        return dm
    if op == "clip":
        x, lo, hi = a
        return diff(Node("min", [Node("max", [x, lo]), hi]), var)
    u, du = a[0], d[0]
    if op == "sin":
        return mul(call("cos", u), du)
    if op == "cos":
        return neg(mul(call("sin", u), du))
    if op == "tan":
        return mul(add(ONE, power(call("tan", u), TWO)), du)
    if op == "asin":
        return div(du, call("sqrt", sub(ONE, power(u, TWO))))
    if op == "acos":
        return neg(div(du, call("sqrt", sub(ONE, power(u, TWO)))))
    if op == "atan":
        return div(du, add(ONE, power(u, TWO)))
    if op == "atan2":
        y, x = a
        dy, dx = d
        return div(sub(mul(x, dy), mul(y, dx)), add(power(x, TWO), power(y, TWO)))
    if op == "sinh":
        return mul(call("cosh", u), du)
    if op == "cosh":
        return mul(call("sinh", u), du)
    if op == "tanh":
        return mul(sub(ONE, power(call("tanh", u), TWO)), du)
    if op == "exp":
        return mul(call("exp", u), du)
    if op == "log":
        return div(du, u)
    if op == "log10":
        return div(du, mul(u, call("log", _num(10))))
    if op == "sqrt":
        return div(du, mul(TWO, call("sqrt", u)))
    if op == "abs":
        return mul(call("sign", u), du)
    if op == "hypot":
        x, y = a
        return div(add(mul(x, d[0]), mul(y, d[1])), call("hypot", x, y))
    raise NotDifferentiable(node, var)  # pragma: no cover  (every function is listed)
