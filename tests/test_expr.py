"""Tests of the whitelisted expression compiler (symctl.expr)."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symctl.errors import ExpressionError, SpecError
from symctl.expr import FUNCTIONS, compile_expr, eval_constant

NAMES = ("x", "y", "z")

# (expression, the same formula in numpy)
CASES = [
    ("x + y*z", lambda x, y, z: x + y * z),
    ("x - y - z", lambda x, y, z: x - y - z),
    ("-x**2", lambda x, y, z: -(x**2)),
    ("+x / (1 + y**2)", lambda x, y, z: x / (1 + y**2)),
    ("2**-1 * x", lambda x, y, z: 0.5 * x),
    ("x % 3", lambda x, y, z: np.mod(x, 3)),
    ("mod(x, 2.5)", lambda x, y, z: np.mod(x, 2.5)),
    ("sin(x)*cos(y) + tan(z/10)", lambda x, y, z: np.sin(x) * np.cos(y) + np.tan(z / 10)),
    ("asin(sin(x)) + acos(cos(y))", lambda x, y, z: np.arcsin(np.sin(x)) + np.arccos(np.cos(y))),
    ("atan(x) + atan2(y, z)", lambda x, y, z: np.arctan(x) + np.arctan2(y, z)),
    ("sinh(x/10) + cosh(y/10) - tanh(z)", lambda x, y, z: np.sinh(x / 10) + np.cosh(y / 10) - np.tanh(z)),
    ("exp(-x**2) + log(1 + y**2) + log10(1 + z**2)",
     lambda x, y, z: np.exp(-x**2) + np.log(1 + y**2) + np.log10(1 + z**2)),
    ("sqrt(x**2 + y**2) - hypot(x, y)", lambda x, y, z: np.sqrt(x**2 + y**2) - np.hypot(x, y)),
    ("abs(x) * sign(y)", lambda x, y, z: np.abs(x) * np.sign(y)),
    ("min(x, y) + max(x, y, z)", lambda x, y, z: np.minimum(x, y) + np.maximum(np.maximum(x, y), z)),
    ("clip(x, -1, 1)", lambda x, y, z: np.clip(x, -1, 1)),
    ("floor(x) + ceil(y)", lambda x, y, z: np.floor(x) + np.ceil(y)),
    ("pi*x + e*y - 2*pi", lambda x, y, z: math.pi * x + math.e * y - 2 * math.pi),
    ("x*cos(atan(tan(y)/2) + z)/cos(atan(tan(y)/2))",
     lambda x, y, z: x * np.cos(np.arctan(np.tan(y) / 2) + z) / np.cos(np.arctan(np.tan(y) / 2))),
    ("abs(x)*sqrt(tan(y)**2/4 + 1)", lambda x, y, z: np.abs(x) * np.sqrt(np.tan(y) ** 2 / 4 + 1)),
]

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
arrays = st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=8)


@pytest.mark.property
@pytest.mark.parametrize("text,ref", CASES, ids=[c[0] for c in CASES])
@settings(max_examples=40, deadline=None)
@given(rows=arrays)
def test_values_match_numpy(text, ref, rows):
    a = np.array(rows, dtype=np.float64).T
    env = dict(zip(NAMES, a))
    ex = compile_expr(text, NAMES, "k")
    got = np.broadcast_to(ex(env), a.shape[1:])
    with np.errstate(all="ignore"):
        want = np.broadcast_to(ref(*a), a.shape[1:])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, equal_nan=True)
    # scalars give scalars
    with np.errstate(all="ignore"):
        want0 = ref(*a[:, 0])
    np.testing.assert_allclose(ex({n: float(a[i, 0]) for i, n in enumerate(NAMES)}), want0,
                               rtol=1e-12, atol=1e-12, equal_nan=True)


# Random expression trees: build the text and the numpy function side by side.
_UNARY = {
    "sin": np.sin, "cos": np.cos, "atan": np.arctan, "tanh": np.tanh, "abs": np.abs,
    "exp": lambda v: np.exp(np.clip(v, -20, 20)), "floor": np.floor, "sign": np.sign,
}


def _leaf():
    return st.one_of(
        st.sampled_from(NAMES).map(lambda n: (n, lambda env, n=n: env[n])),
        st.floats(0.125, 8, allow_nan=False).map(lambda c: (repr(c), lambda env, c=c: c)),
    )


def _extend(children):
    binop = st.tuples(st.sampled_from(["+", "-", "*"]), children, children).map(
        lambda t: (
            f"({t[1][0]} {t[0]} {t[2][0]})",
            {"+": lambda a, b: lambda env: a(env) + b(env),
             "-": lambda a, b: lambda env: a(env) - b(env),
             "*": lambda a, b: lambda env: a(env) * b(env)}[t[0]](t[1][1], t[2][1]),
        )
    )
    unary = st.tuples(st.sampled_from(sorted(_UNARY)), children).map(
        lambda t: (
            f"exp(clip({t[1][0]}, -20, 20))" if t[0] == "exp" else f"{t[0]}({t[1][0]})",
            (lambda g, h: lambda env: g(h(env)))(_UNARY[t[0]], t[1][1]),
        )
    )
    neg = children.map(lambda c: (f"-{c[0]}", (lambda h: lambda env: -h(env))(c[1])))
    mx = st.tuples(children, children).map(
        lambda t: (f"max({t[0][0]}, {t[1][0]})",
                   (lambda a, b: lambda env: np.maximum(a(env), b(env)))(t[0][1], t[1][1])))
    return st.one_of(binop, unary, neg, mx)


trees = st.recursive(_leaf(), _extend, max_leaves=12)


@pytest.mark.property
@settings(max_examples=150, deadline=None)
@given(tree=trees, rows=arrays)
def test_random_trees_match_numpy(tree, rows):
    text, ref = tree
    a = np.array(rows, dtype=np.float64).T
    env = dict(zip(NAMES, a))
    ex = compile_expr(text, NAMES, "k")
    with np.errstate(all="ignore"):
        want = np.broadcast_to(ref(env), a.shape[1:])
    got = np.broadcast_to(ex(env), a.shape[1:])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, equal_nan=True)
    # the names read are those written: the identifiers of the text that are
    # names (the others are function names: exp, max, clip, ...; constants
    # are decimal literals)
    written = set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", text)) & set(NAMES)
    assert ex.names == written, (text, sorted(ex.names))


@pytest.mark.property
@settings(max_examples=150, deadline=None)
@given(tree=trees, rows=arrays, fixed=st.sets(st.sampled_from(NAMES)))
def test_staged_equals_the_expression_bit_for_bit(tree, rows, fixed):
    """``Expr.staged(fixed)`` (the subtrees that read only the ``fixed``
    names evaluated once) gives the values of the expression itself, bit for
    bit, for every subset of names held fixed."""
    text, _ = tree
    a = np.array(rows, dtype=np.float64).T
    env = dict(zip(NAMES, a))
    ex = compile_expr(text, NAMES, "k")
    want = np.broadcast_to(ex(env), a.shape[1:])
    g = ex.staged({n: env[n] for n in fixed})
    with np.errstate(all="ignore"):
        got = np.broadcast_to(g({n: v for n, v in env.items() if n not in fixed}), a.shape[1:])
    assert np.array_equal(got, want, equal_nan=True)


def test_names_and_constants():
    ex = compile_expr("u1*cos(alpha + x3) + pi", ["u1", "alpha", "x3", "x1"], "k")
    assert ex.names == frozenset({"u1", "alpha", "x3"})
    assert not ex.is_constant
    with pytest.raises(ValueError):
        ex.constant_value()
    c = compile_expr("2*pi + sqrt(4)", ["x"], "k")
    assert c.is_constant and c.names == frozenset()
    assert c.constant_value() == pytest.approx(2 * math.pi + 2)
    assert c({}) == c.constant_value()
    assert compile_expr(3, (), "k").constant_value() == 3.0
    assert compile_expr(0.5, (), "k").is_constant
    assert compile_expr("x", ["x"], "k").text == "x"


def test_constant_in_expression_broadcasts():
    ex = compile_expr("x*0 + 1", ["x"], "k")
    np.testing.assert_array_equal(ex({"x": np.zeros(3)}), np.ones(3))


def test_eval_constant():
    assert eval_constant("1e-3") == 0.001
    assert eval_constant("2*pi") == 2 * math.pi
    assert eval_constant("-7*pi/16") == -7 * math.pi / 16
    assert eval_constant(5) == 5.0 and isinstance(eval_constant(5), float)
    assert eval_constant(" 0.25 ") == 0.25
    assert eval_constant("-inf") == -math.inf
    assert eval_constant("max(1, 2, 3)") == 3.0
    for bad in (True, False, None, [1], {"a": 1}, "x", "", "inf - inf", "1 <"):
        with pytest.raises(ExpressionError):
            eval_constant(bad, "sampling_time")


def test_division_by_zero_gives_inf_not_exception():
    ex = compile_expr("1/x", ["x"], "k")
    assert ex({"x": 0.0}) == math.inf
    assert compile_expr("1/0", (), "k").constant_value() == math.inf


FORBIDDEN = [
    ("__import__('os')", "__import__"),
    ("__import__('os').system('ls')", "system"),
    ("x.real", "x.real"),
    ("x[0]", "x[0]"),
    ("lambda: 1", "lambda"),
    ("x if y else z", "x if y else z"),
    ("x < y", "x < y"),
    ("x and y", "x and y"),
    ("'str'", "str"),
    ("sin(x=1)", "keyword"),
    ("foo(x)", "foo"),
    ("x5*2", "x5"),
    ("sin(x, y)", "sin"),
    ("atan2(x)", "atan2"),
    ("min(x)", "min"),
    ("clip(x, 1)", "clip"),
    ("True + x", "True"),
    ("1j", "1j"),
    ("(x, y)", "(x, y)"),
    ("[x]", "[x]"),
    ("x // 2", "x // 2"),
    ("x @ y", "x @ y"),
    ("~x", "~x"),
    ("not x", "not x"),
    ("sin", "sin"),
    ("sin(*x)", "*"),
    ("(lambda: 1)()", "lambda"),
    ("(x := 1)", "x := 1"),
    ("f'{x}'", "f'{x}'"),
    ("x +", "x +"),
    ("x y", "x y"),
    ("", "empty"),
]


@pytest.mark.parametrize("text,mention", FORBIDDEN, ids=[f[0] or "empty" for f in FORBIDDEN])
def test_forbidden_constructs(text, mention):
    with pytest.raises(ExpressionError) as ei:
        compile_expr(text, NAMES, "dynamics.x1", source="s.yaml")
    err = ei.value
    assert isinstance(err, SpecError)
    assert err.key == "dynamics.x1" and err.source == "s.yaml"
    assert mention in err.message, err.message


def test_unknown_name_lists_declared():
    with pytest.raises(ExpressionError) as ei:
        compile_expr("x5*2", ["x1", "x2", "u1"], "k")
    assert ei.value.message == "unknown name 'x5' in 'x5*2'; declared names: u1, x1, x2"


def test_non_string_input_rejected():
    for bad in (True, None, [1, 2], {"a": 1}, 1 + 2j):
        with pytest.raises(ExpressionError):
            compile_expr(bad, NAMES, "k")


def test_every_function_is_callable():
    x = np.linspace(0.1, 0.9, 5)
    for name, (_, lo, _) in FUNCTIONS.items():
        args = ", ".join(["x"] * lo)
        out = compile_expr(f"{name}({args})", ["x"], "k")({"x": x})
        assert np.shape(out) == (5,) and np.all(np.isfinite(out)), name


def test_no_eval_in_module():
    """The compiler never hands source text to eval/exec/compile."""
    import ast
    import inspect

    import symctl.expr as m

    tree = ast.parse(inspect.getsource(m))
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not called & {"eval", "exec", "compile", "__import__"}


# -- trees and predicates -----------------------------------------------------

from symctl.expr import compile_predicate, eval_tree  # noqa: E402


@pytest.mark.parametrize("text,ref", CASES, ids=[c[0] for c in CASES])
def test_tree_evaluates_like_the_closures(text, ref):
    rng = np.random.default_rng(3)
    a = rng.uniform(-5, 5, (3, 50))
    env = dict(zip(NAMES, a))
    ex = compile_expr(text, NAMES, "k")
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(np.broadcast_to(eval_tree(ex.tree, env), (50,)),
                                      np.broadcast_to(ex(env), (50,)))


def test_literals_know_whether_they_are_doubles():
    t = compile_expr("0.5 + 0.91 + 3 + 1e-3 + 0.25", NAMES).tree
    lits = []
    stack = [t]
    while stack:
        n = stack.pop()
        if n.op == "num":
            lits.append((n.name, n.exact))
        stack.extend(n.args)
    assert dict(lits) == {"0.5": True, "0.91": False, "3": True, "1e-3": False, "0.25": True}


def test_predicates_pointwise():
    p = compile_predicate("0 <= x < 1 and not y > 2 or z == 5", NAMES)
    env = {"x": np.array([0.5, 1.0, 0.5, 7.0]), "y": np.array([1.0, 1.0, 3.0, 9.0]),
           "z": np.array([0.0, 0.0, 0.0, 5.0])}
    assert p(env).tolist() == [True, False, False, True]
    assert p.names == frozenset(NAMES)


@pytest.mark.parametrize("text,needle", [
    ("x + 1", "expected a condition"),
    ("x > 1 and y", "expected a condition"),
    ("(x > 1) + 2 > 0", "comparisons not allowed"),
    ("x is y", "not allowed"),
    ("x in y", "not allowed"),
    ("w > 0", "unknown name 'w'"),
    ("x >", "cannot parse"),
])
def test_bad_predicates(text, needle):
    with pytest.raises(ExpressionError) as ei:
        compile_predicate(text, NAMES, "target[0].where")
    assert needle in str(ei.value)
    assert ei.value.key == "target[0].where"
