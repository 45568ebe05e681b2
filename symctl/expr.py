"""A small, whitelisted expression language for specs.

Expressions such as ``u1*cos(alpha + x3)/cos(alpha)`` are parsed with Python's
:mod:`ast` module (``mode="eval"``) and then *compiled into nested closures*
that evaluate with numpy on float64 scalars or arrays.  Nothing is ever passed
to ``eval``/``exec``/``compile``: only the node types listed below are
accepted, everything else raises :class:`symctl.errors.ExpressionError`.

Accepted constructs
-------------------
* numeric literals (``3``, ``0.5``, ``1e-3``); ``bool``/``complex``/``str`` are
  rejected;
* the constants ``pi``, ``e``, ``inf``;
* declared names (the ``names`` argument of :func:`compile_expr`);
* binary ``+ - * / ** %`` (``%`` is the floored modulo of :func:`numpy.mod`),
  unary ``+ -``;
* calls of the functions in :data:`FUNCTIONS` by plain name with positional
  arguments only.

Public API: :func:`compile_expr`, :func:`eval_constant`, :class:`Expr`,
:data:`FUNCTIONS`, :data:`CONSTANTS`, :data:`RESERVED`.
"""

from __future__ import annotations

import ast
import math
from typing import Callable, Iterable, Optional

import numpy as np

from .errors import ExpressionError

__all__ = [
    "Expr",
    "Node",
    "Predicate",
    "compile_expr",
    "compile_predicate",
    "eval_tree",
    "substitute",
    "eval_constant",
    "FUNCTIONS",
    "CONSTANTS",
    "RESERVED",
]

#: Named constants usable in every expression.
CONSTANTS = {"pi": math.pi, "e": math.e, "inf": math.inf}


def _min(*args):
    out = args[0]
    for a in args[1:]:
        out = np.minimum(out, a)
    return out


def _max(*args):
    out = args[0]
    for a in args[1:]:
        out = np.maximum(out, a)
    return out


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


#: Whitelisted functions: name -> (implementation, min #args, max #args or None).
FUNCTIONS = {
    "sin": (np.sin, 1, 1),
    "cos": (np.cos, 1, 1),
    "tan": (np.tan, 1, 1),
    "asin": (np.arcsin, 1, 1),
    "acos": (np.arccos, 1, 1),
    "atan": (np.arctan, 1, 1),
    "atan2": (np.arctan2, 2, 2),
    "sinh": (np.sinh, 1, 1),
    "cosh": (np.cosh, 1, 1),
    "tanh": (np.tanh, 1, 1),
    "exp": (np.exp, 1, 1),
    "log": (np.log, 1, 1),
    "log10": (np.log10, 1, 1),
    "sqrt": (np.sqrt, 1, 1),
    "abs": (np.abs, 1, 1),
    "min": (_min, 2, None),
    "max": (_max, 2, None),
    "clip": (_clip, 3, 3),
    "floor": (np.floor, 1, 1),
    "ceil": (np.ceil, 1, 1),
    "mod": (np.mod, 2, 2),
    "hypot": (np.hypot, 2, 2),
    "sign": (np.sign, 1, 1),
}

#: Names a spec may not declare (functions and constants).
RESERVED = frozenset(FUNCTIONS) | frozenset(CONSTANTS)

_BINOPS = {
    ast.Add: (np.add, "+"),
    ast.Sub: (np.subtract, "-"),
    ast.Mult: (np.multiply, "*"),
    ast.Div: (np.divide, "/"),
    ast.Pow: (np.power, "**"),
    ast.Mod: (np.mod, "%"),
}

_UNARYOPS = {
    ast.UAdd: (np.positive, "+"),
    ast.USub: (np.negative, "-"),
}

_MAX_TEXT = 10_000

#: Comparison operators of predicates (``where:``), by AST node type.
_CMPOPS = {
    ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=",
}


class Node:
    """A node of an expression tree (what :mod:`symctl.intervals` and
    :mod:`symctl.derivative` work on).

    Attributes
    ----------
    op : str
        ``"num"`` (a literal: ``value``, ``exact`` tells whether the double
        equals the literal written, ``name`` is the literal's text), ``"const"`` (``name`` in pi, e, inf),
        ``"var"`` (``name``), a binary operator ``+ - * / ** %``, ``"neg"``,
        ``"pos"``, a function name of :data:`FUNCTIONS`; in predicates also a
        comparison ``< <= > >= == !=`` and ``and``, ``or``, ``not``.
    args : tuple of Node
    """

    __slots__ = ("op", "args", "value", "exact", "name")

    def __init__(self, op, args=(), value=None, exact=True, name=None):
        self.op = op
        self.args = tuple(args)
        self.value = value
        self.exact = exact
        self.name = name

    def __repr__(self):
        if self.op == "num":
            return repr(self.value)
        if self.op in ("var", "const"):
            return self.name
        if self.op in ("neg", "pos", "not"):
            return f"{ {'neg': '-', 'pos': '+', 'not': 'not '}[self.op]}({self.args[0]!r})"
        if self.op in _INFIX:
            return "(" + f" {self.op} ".join(repr(a) for a in self.args) + ")"
        return f"{self.op}(" + ", ".join(repr(a) for a in self.args) + ")"

    def names(self):
        """Names of the ``var`` leaves: set of str."""
        out = set()
        stack = [self]
        while stack:
            n = stack.pop()
            if n.op == "var":
                out.add(n.name)
            stack.extend(n.args)
        return out


_INFIX = ("+", "-", "*", "/", "**", "%", "<", "<=", ">", ">=", "==", "!=", "and", "or")


def exact_literal(text, value):
    """Whether the double ``value`` equals the decimal literal ``text``."""
    from fractions import Fraction

    try:
        return Fraction(str(text).replace("_", "")) == Fraction(value)
    except (ValueError, ZeroDivisionError, OverflowError):
        return False


def num_node(v):
    """A literal read as a YAML number: exact when it is an integer or when
    its shortest decimal form equals the double (``0.5`` yes, ``0.1`` no)."""
    v = float(v)
    return Node("num", value=v, exact=(not math.isfinite(v)) or exact_literal(repr(v), v), name=repr(v))

_ALLOWED_HELP = (
    "allowed: numbers, pi, e, inf, declared names, + - * / ** %, unary + -, "
    "and calls " + ", ".join(sorted(FUNCTIONS)) + " with positional arguments"
)


def _short(value, limit=60):
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _arity_text(lo, hi):
    if hi is None:
        return f"at least {lo} arguments"
    if lo == hi:
        return f"{lo} argument" + ("" if lo == 1 else "s")
    return f"{lo} to {hi} arguments"


class Expr:
    """A compiled expression.

    Attributes
    ----------
    text : str
        The source text.
    names : frozenset of str
        Declared names the expression reads directly (constants excluded).
    is_constant : bool
        True when the expression uses no declared name.

    tree : Node
        The expression tree (for interval evaluation and differentiation).

    Calling ``expr(env)`` with ``env`` a mapping name -> float or ndarray
    returns a float or an ndarray (numpy broadcasting of the inputs).  Floating
    point warnings are suppressed: a division by zero gives ``inf``/``nan``,
    which callers check where it matters.
    """

    __slots__ = ("text", "names", "_fn", "_const", "tree")

    def __init__(self, text: str, names: frozenset, fn: Callable, const: Optional[float],
                 tree: Optional[Node] = None):
        self.text = text
        self.names = names
        self._fn = fn
        self._const = const
        self.tree = tree if tree is not None else num_node(const)

    @property
    def is_constant(self) -> bool:
        return self._const is not None

    def constant_value(self) -> float:
        """The value of a constant expression (raises ``ValueError`` otherwise)."""
        if self._const is None:
            raise ValueError(f"expression {self.text!r} is not constant")
        return self._const

    def __call__(self, env=None):
        if self._const is not None:
            return self._const
        with np.errstate(all="ignore"):
            return self._fn(env if env is not None else {})

    def raw(self, env):
        """As calling the expression, without the ``np.errstate`` guard: for
        hot loops whose caller holds one already."""
        if self._const is not None:
            return self._const
        return self._fn(env)

    def staged(self, fixed):
        """A closure ``env -> value`` of this expression in which every
        subtree that reads only names of ``fixed`` (a mapping name -> float
        or array) is evaluated now, from ``fixed``: the same numpy functions
        on the same operands as calling the expression with ``env`` and
        ``fixed`` together, so the same values bit for bit.  For integrators
        that hold the inputs over many evaluations.  Call it under
        ``np.errstate(all="ignore")`` (as :meth:`raw`)."""
        if self._const is not None:
            c = self._const
            return lambda env: c
        with np.errstate(all="ignore"):
            kind, p = _stage(self.tree, fixed)
        if kind == "c":
            return lambda env: p
        if kind == "v":
            return lambda env: env[p]
        return p

    def __repr__(self):
        return f"Expr({self.text!r})"


def _closure(fn, parts):
    """The closure ``env -> fn(children)`` of a node whose children are
    ``parts``, pairs ``(kind, payload)``: ``("c", value)`` a constant,
    ``("v", name)`` a variable, ``("f", closure)`` a subexpression.  One-
    and two-argument nodes read a variable or constant child directly (a
    closure call less per child: the same values)."""
    kinds = "".join(k for k, _ in parts)
    args = [p for _, p in parts]
    if kinds in _DIRECT:
        return _DIRECT[kinds](fn, *args)
    closures = [p if k == "f" else (lambda env, n=p: env[n]) if k == "v" else (lambda env, c=p: c)
                for k, p in parts]
    if len(closures) == 3:
        a, b, c = closures
        return lambda env: fn(a(env), b(env), c(env))
    return lambda env: fn(*[g(env) for g in closures])


#: Closures of one- and two-argument nodes by the kinds of their children
#: (``v``: a variable, read from the environment; ``c``: a constant; ``f``: a
#: closure), each taking ``(fn, *children)``.
_DIRECT = {
    "v": lambda fn, a: (lambda env: fn(env[a])),
    "f": lambda fn, a: (lambda env: fn(a(env))),
    "vv": lambda fn, a, b: (lambda env: fn(env[a], env[b])),
    "vc": lambda fn, a, b: (lambda env: fn(env[a], b)),
    "cv": lambda fn, a, b: (lambda env: fn(a, env[b])),
    "vf": lambda fn, a, b: (lambda env: fn(env[a], b(env))),
    "fv": lambda fn, a, b: (lambda env: fn(a(env), env[b])),
    "cf": lambda fn, a, b: (lambda env: fn(a, b(env))),
    "fc": lambda fn, a, b: (lambda env: fn(a(env), b)),
    "ff": lambda fn, a, b: (lambda env: fn(a(env), b(env))),
}


class _Compiler:
    def __init__(self, text, names, key, source):
        self.text = text
        self.names = names
        self.key = key
        self.source = source
        self.used = set()

    def fail(self, message):
        raise ExpressionError(self.key, message, self.source)

    def seg(self, node):
        s = ast.get_source_segment(self.text, node)
        return s if s is not None else type(node).__name__

    def declared_text(self):
        if not self.names:
            return "no names may be used here, only numbers and pi, e, inf"
        return "declared names: " + ", ".join(sorted(self.names))

    # Each visit returns (closure, constant-or-None, Node).
    def visit(self, node):
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.fail(
                    f"{self.seg(node)!s} is not a number in {self.text!r} "
                    f"(only int/float literals are allowed; {_ALLOWED_HELP})"
                )
            try:
                c = float(v)
            except OverflowError:
                self.fail(f"number {self.seg(node)} is too large in {self.text!r}")
            seg = ast.get_source_segment(self.text, node)
            lit = (seg if seg is not None else repr(v)).replace("_", "")
            exact = exact_literal(lit, c) if not isinstance(v, int) else float(c) == v
            return None, c, Node("num", value=c, exact=exact, name=lit if not isinstance(v, int) else str(v))

        if isinstance(node, ast.Name):
            n = node.id
            if n in self.names:
                self.used.add(n)
                return (lambda env, n=n: env[n]), None, Node("var", name=n)
            if n in CONSTANTS:
                return None, CONSTANTS[n], Node("const", name=n, value=CONSTANTS[n])
            if n in FUNCTIONS:
                self.fail(f"function '{n}' used without a call in {self.text!r}")
            self.fail(f"unknown name '{n}' in {self.text!r}; {self.declared_text()}")

        if isinstance(node, ast.BinOp):
            op = _BINOPS.get(type(node.op))
            if op is None:
                self.fail(
                    f"operator in '{self.seg(node)}' is not allowed in {self.text!r}; "
                    "allowed operators: + - * / ** %"
                )
            fn = op[0]
            return self.combine(fn, [node.left, node.right], op[1])

        if isinstance(node, ast.UnaryOp):
            op = _UNARYOPS.get(type(node.op))
            if op is None:
                self.fail(
                    f"unary operator in '{self.seg(node)}' is not allowed in {self.text!r}; "
                    "allowed: unary + and -"
                )
            return self.combine(op[0], [node.operand], "neg" if op[1] == "-" else "pos")

        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                self.fail(
                    f"call '{self.seg(node)}' is not allowed in {self.text!r}; only "
                    "whitelisted functions called by plain name: " + ", ".join(sorted(FUNCTIONS))
                )
            fname = node.func.id
            if fname not in FUNCTIONS:
                self.fail(
                    f"unknown function '{fname}' in {self.text!r}; allowed functions: "
                    + ", ".join(sorted(FUNCTIONS))
                )
            if node.keywords:
                self.fail(
                    f"keyword arguments are not allowed in '{self.seg(node)}' "
                    f"(in {self.text!r}); pass arguments by position"
                )
            if any(isinstance(a, ast.Starred) for a in node.args):
                self.fail(f"starred arguments are not allowed in '{self.seg(node)}' (in {self.text!r})")
            impl, lo, hi = FUNCTIONS[fname]
            nargs = len(node.args)
            if nargs < lo or (hi is not None and nargs > hi):
                self.fail(
                    f"function '{fname}' takes {_arity_text(lo, hi)}, got {nargs} "
                    f"in '{self.seg(node)}' (in {self.text!r})"
                )
            return self.combine(impl, node.args, fname)

        what = {
            ast.Attribute: "attribute access",
            ast.Subscript: "subscripts",
            ast.Lambda: "lambda",
            ast.IfExp: "conditional expressions",
            ast.Compare: "comparisons",
            ast.BoolOp: "boolean operators",
            ast.Tuple: "tuples",
            ast.List: "lists",
            ast.Dict: "dicts",
            ast.Set: "sets",
            ast.JoinedStr: "strings",
            ast.NamedExpr: "assignments",
        }.get(type(node), type(node).__name__)
        self.fail(f"{what} not allowed: '{self.seg(node)}' in {self.text!r}; {_ALLOWED_HELP}")

    def combine(self, fn, children, op):
        parts = [self.visit(c) for c in children]
        tree = Node(op, [t for _, _, t in parts])
        if all(c is not None for _, c, _ in parts):
            with np.errstate(all="ignore"):
                val = fn(*[c for _, c, _ in parts])
            return None, float(val), tree
        return _closure(fn, [("c", c) if f is None else ("v", t.name) if t.op == "var"
                             else ("f", f) for f, c, t in parts]), None, tree

    # -- predicates (``where:``) ---------------------------------------------
    def visit_bool(self, node):
        """A predicate: comparisons of expressions joined by and/or/not."""
        if isinstance(node, ast.BoolOp):
            op = "and" if isinstance(node.op, ast.And) else "or"
            return Node(op, [self.visit_bool(v) for v in node.values])
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return Node("not", [self.visit_bool(node.operand)])
        if isinstance(node, ast.Compare):
            sides = [node.left] + list(node.comparators)
            trees = [self.visit(x)[2] for x in sides]
            cmps = []
            for k, op in enumerate(node.ops):
                sym = _CMPOPS.get(type(op))
                if sym is None:
                    self.fail(f"comparison in '{self.seg(node)}' is not allowed in {self.text!r}; "
                              "allowed: < <= > >= == !=")
                cmps.append(Node(sym, [trees[k], trees[k + 1]]))
            return cmps[0] if len(cmps) == 1 else Node("and", cmps)
        self.fail(f"expected a condition (a comparison such as 'x1*sin(x2) >= -0.91', "
                  f"joined by and, or, not), got '{self.seg(node)}' in {self.text!r}")


def compile_expr(text, names: Iterable[str] = (), key: str = "", source: Optional[str] = None,
                 predicate: bool = False) -> Expr:
    """Compile an expression.

    Parameters
    ----------
    text : str, int or float
        The expression text; a number (e.g. a YAML number) is a constant.
    names : collection of str
        Declared names the expression may use.
    key : str
        Key path for error messages (e.g. ``"dynamics.x1"``).
    source : str, optional
        Spec file name for error messages.
    predicate : bool
        Internal: parse a condition (see :func:`compile_predicate`).

    Raises
    ------
    ExpressionError
        On a syntax error or any construct outside the whitelist.
    """
    names = frozenset(names)
    if isinstance(text, bool):
        raise ExpressionError(
            key, f"expected a number or an expression, got the boolean {text!r}", source
        )
    if isinstance(text, (int, float, np.integer, np.floating)):
        try:
            c = float(text)
        except OverflowError:
            raise ExpressionError(key, f"number {_short(text)} is too large", source) from None
        tree = Node("num", value=c, exact=True, name=str(int(text))) \
            if isinstance(text, (int, np.integer)) and float(c) == text else num_node(c)
        return Expr(repr(text), frozenset(), None, c, tree)
    if not isinstance(text, str):
        raise ExpressionError(
            key, f"expected a number or an expression string, got {_short(text)}", source
        )
    if len(text) > _MAX_TEXT:
        raise ExpressionError(key, f"expression is too long ({len(text)} characters)", source)
    clean = text.replace("\r", " ").replace("\n", " ").replace("\t", " ").strip()
    if not clean:
        raise ExpressionError(key, "empty expression; expected a number or an expression", source)
    try:
        tree = ast.parse(clean, mode="eval")
    except SyntaxError as exc:
        where = f" at column {exc.offset}" if exc.offset else ""
        raise ExpressionError(
            key, f"cannot parse expression {text!r}{where}: {exc.msg}", source
        ) from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(key, f"cannot parse expression {_short(text)}", source) from None
    comp = _Compiler(clean, names, key, source)
    try:
        if predicate:
            return comp, comp.visit_bool(tree.body)
        fn, const, node = comp.visit(tree.body)
    except RecursionError:
        raise ExpressionError(key, f"expression is nested too deeply: {_short(text)}", source) from None
    return Expr(text, frozenset(comp.used), fn, const, node)


class Predicate:
    """A compiled condition of a set entry (``where: x1*sin(x2) >= -0.91``).

    Attributes
    ----------
    text : str
    names : frozenset of str
        Declared names it reads.
    tree : Node
        Comparisons (``< <= > >= == !=``) of expression trees, joined by
        ``and``, ``or``, ``not``.

    Calling ``pred(env)`` evaluates it pointwise in float64 (``bool`` array);
    a comparison with an undefined (``nan``) side is false there.  Sound
    per-cell decisions use :func:`symctl.intervals.decide` instead.
    """

    __slots__ = ("text", "names", "tree")

    def __init__(self, text, names, tree):
        self.text = text
        self.names = names
        self.tree = tree

    def __call__(self, env):
        with np.errstate(all="ignore"):
            return np.asarray(eval_tree(self.tree, env), dtype=bool)

    def __repr__(self):
        return f"Predicate({self.text!r})"


def compile_predicate(text, names: Iterable[str] = (), key: str = "",
                      source: Optional[str] = None) -> Predicate:
    """Compile a condition: comparisons of expressions of the expression
    language, joined by ``and``, ``or``, ``not`` (chains ``0 <= x <= 1`` mean
    ``and``).

    Raises
    ------
    ExpressionError
        On a syntax error, a construct outside the whitelist, or a top level
        that is not a condition.
    """
    if not isinstance(text, str):
        raise ExpressionError(key, f"expected a condition (a string such as 'x1 >= 0'), got "
                              f"{_short(text)}", source)
    comp, tree = compile_expr(text, names, key, source, predicate=True)
    return Predicate(text, frozenset(comp.used), tree)


_TREE_FUNCS = {
    "+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "**": np.power,
    "%": np.mod, "neg": np.negative, "pos": np.positive,
    "<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal,
    "==": np.equal, "!=": np.not_equal,
}


def _stage(node, fixed):
    """``(kind, payload)`` of :func:`Expr.staged`: ``("c", value)`` for a
    subtree that reads only names in ``fixed`` (evaluated now), ``("v",
    name)`` for another variable, ``("f", closure)`` otherwise."""
    op = node.op
    if op == "num" or op == "const":
        return "c", node.value
    if op == "var":
        if node.name in fixed:
            return "c", fixed[node.name]
        return "v", node.name
    parts = [_stage(a, fixed) for a in node.args]
    fn = _TREE_FUNCS.get(op)
    if fn is None:
        fn = FUNCTIONS[op][0]
    if all(k == "c" for k, _ in parts):
        return "c", fn(*[p for _, p in parts])
    return "f", _closure(fn, parts)


def eval_tree(node, env):
    """Evaluate an expression or predicate tree pointwise in float64.

    ``env`` maps the ``var`` names to floats or arrays (numpy broadcasting).
    Nodes made by :mod:`symctl.derivative` (``dmax``, ``dmin``) are
    understood too.
    """
    op = node.op
    if op == "num" or op == "const":
        return node.value
    if op == "var":
        return env[node.name]
    args = [eval_tree(a, env) for a in node.args]
    if op == "and":
        out = args[0]
        for a in args[1:]:
            out = np.logical_and(out, a)
        return out
    if op == "or":
        out = args[0]
        for a in args[1:]:
            out = np.logical_or(out, a)
        return out
    if op == "not":
        return np.logical_not(args[0])
    if op == "dmax":  # derivative of max(a, b): da where a >= b, else db
        return np.where(args[0] >= args[1], args[2], args[3])
    if op == "dmin":
        return np.where(args[0] <= args[1], args[2], args[3])
    fn = _TREE_FUNCS.get(op)
    if fn is None:
        fn = FUNCTIONS[op][0]
    return fn(*args)


def substitute(node, trees):
    """``node`` with every ``var`` leaf named in ``trees`` replaced by its
    tree (definitions inlined): Node."""
    if node.op == "var" and node.name in trees:
        return trees[node.name]
    if not node.args:
        return node
    return Node(node.op, [substitute(a, trees) for a in node.args], node.value, node.exact, node.name)


def eval_constant(value, key: str = "", source: Optional[str] = None) -> float:
    """Read a numeric spec field: a YAML number or a constant expression string.

    ``"2*pi"``, ``"-7*pi/16"``, ``"1e-3"`` (which PyYAML reads as a string) and
    ``"inf"`` are accepted; booleans are not.  The result may be ``+-inf`` (the
    caller checks finiteness where required) but never ``nan``.
    """
    if value is None:
        raise ExpressionError(key, "expected a number, got nothing (null)", source)
    if isinstance(value, bool):
        raise ExpressionError(key, f"expected a number, got the boolean {value!r}", source)
    if not isinstance(value, (int, float, str, np.integer, np.floating)):
        raise ExpressionError(
            key, f"expected a number or a constant expression, got {_short(value)}", source
        )
    ex = compile_expr(value, (), key, source)
    v = ex.constant_value()
    if math.isnan(v):
        raise ExpressionError(key, f"{_short(value)} evaluates to nan; expected a number", source)
    return v
