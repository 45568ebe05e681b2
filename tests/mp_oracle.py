"""The exact oracle of the interval tests: expression trees evaluated with
mpmath at 200 bits (a double converts to mpf exactly; decimal literals are
read from their text, pi and e are mpmath's).  ``None`` means undefined
(outside the function's domain), the three-valued predicates give
``True``/``False``/``None``.

Independent of numpy and libm: this is what the sound enclosures of
:mod:`symctl.intervals` are compared with.
"""

from __future__ import annotations

import mpmath as mp

mp.mp.prec = 200


def _mod(a, b):
    if b == 0:
        return None
    return a - mp.floor(a / b) * b


def _pow(a, b):
    if a == 0:
        if b < 0:
            return None
        return mp.mpf(1) if b == 0 else mp.mpf(0)
    if a < 0 and b != mp.floor(b):
        return None
    if abs(a) != 1 and abs(mp.log(abs(a), 2) * b) > HUGE:  # beyond every double
        big = (mp.log(abs(a), 2) * b) > 0
        sign = -1 if (a < 0 and int(b) % 2) else 1
        return sign * mp.inf if big else mp.mpf(0)
    return mp.power(a, b)


def _dom(cond, fn):
    return lambda *a: fn(*a) if cond(*a) else None


#: Beyond this magnitude of the argument, exp, sinh and cosh are infinite
#: (or 0) for every double; mpmath would try to build numbers with
#: astronomically many digits (exp(exp(60)) has 10^26 of them).
HUGE = 1e6


def _exp_like(fn, sign_of_inf):
    def f(a):
        if abs(a) > HUGE:
            s = sign_of_inf(a)
            return mp.mpf(0) if s == 0 else s * mp.inf
        return fn(a)
    return f


FUNCS = {
    "+": lambda a, b: a + b,
    "-": lambda a, b: a - b,
    "*": lambda a, b: a * b,
    "/": lambda a, b: None if b == 0 else a / b,
    "**": _pow,
    "%": _mod,
    "mod": _mod,
    "neg": lambda a: -a,
    "pos": lambda a: a,
    "sin": mp.sin, "cos": mp.cos, "tan": mp.tan,
    "asin": _dom(lambda a: -1 <= a <= 1, mp.asin),
    "acos": _dom(lambda a: -1 <= a <= 1, mp.acos),
    "atan": mp.atan,
    "atan2": lambda y, x: None if (x == 0 and y == 0) else mp.atan2(y, x),
    "sinh": _exp_like(mp.sinh, lambda a: 1 if a > 0 else -1),
    "cosh": _exp_like(mp.cosh, lambda a: 1),
    "tanh": lambda a: mp.sign(a) if abs(a) > HUGE else mp.tanh(a),
    "exp": _exp_like(mp.exp, lambda a: 1 if a > 0 else 0),
    "log": _dom(lambda a: a > 0, mp.log),
    "log10": _dom(lambda a: a > 0, lambda a: mp.log(a, 10)),
    "sqrt": _dom(lambda a: a >= 0, mp.sqrt),
    "abs": mp.fabs,
    "sign": mp.sign,
    "floor": mp.floor,
    "ceil": mp.ceil,
    "min": lambda *a: min(a),
    "max": lambda *a: max(a),
    "clip": lambda x, lo, hi: min(max(x, lo), hi),
    "hypot": mp.hypot,
}

CMPS = {
    "<": lambda a, b: a < b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b,
}


def value(node, env):
    """Exact value of an expression tree at a point ``env`` (name -> float or
    mpf), or None where undefined."""
    op = node.op
    if op == "num":
        return mp.mpf(node.name) if node.name is not None else mp.mpf(node.value)
    if op == "const":
        return {"pi": mp.pi, "e": mp.e, "inf": mp.inf}[node.name]
    if op == "var":
        return mp.mpf(env[node.name])
    args = [value(a, env) for a in node.args]
    if op == "dmax":
        a, b, da, db = args
        if a is None or b is None:
            return None
        return da if a >= b else db
    if op == "dmin":
        a, b, da, db = args
        if a is None or b is None:
            return None
        return da if a <= b else db
    if any(a is None for a in args):
        return None
    return FUNCS[op](*args)


def truth(node, env):
    """Kleene value of a predicate tree at a point: True, False or None."""
    op = node.op
    if op in CMPS:
        a, b = value(node.args[0], env), value(node.args[1], env)
        if a is None or b is None:
            return None
        return CMPS[op](a, b)
    if op == "not":
        t = truth(node.args[0], env)
        return None if t is None else not t
    vals = [truth(a, env) for a in node.args]
    if op == "and":
        if any(v is False for v in vals):
            return False
        return None if any(v is None for v in vals) else True
    if op == "or":
        if any(v is True for v in vals):
            return True
        return None if any(v is None for v in vals) else False
    raise ValueError(op)
