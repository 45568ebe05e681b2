"""Specifications: the YAML description of a control problem.

Two kinds of spec exist (see ``docs/spec-format.md``):

* ``kind: ode`` -- a nonlinear ODE with disturbance on a uniform grid, which
  symctl abstracts with a growth bound;
* ``kind: finite`` -- an explicit finite transition system (states, inputs,
  successor lists), e.g. the paper's Fig. 3 example.

``load_spec`` parses and validates a spec and returns an :class:`OdeSpec` or a
:class:`FiniteSpec`.  Every mistake raises :class:`symctl.errors.SpecError`
naming the key path, the bad value and what was expected.
"""

from __future__ import annotations

import difflib
import keyword
import math
import os
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import yaml

from .errors import ExpressionError, SpecError  # noqa: F401  (re-exported for callers)
from .expr import RESERVED, compile_expr, eval_constant

SPEC_FORMAT_VERSION = 1

#: Largest grid (or finite system) symctl accepts: flat cell indices are int32.
MAX_CELLS = 2**31 - 1


@dataclass(frozen=True)
class StateDim:
    """One state dimension of the grid: ``count`` cells of width
    ``(upper - lower) / count`` over ``[lower, upper]``; a periodic dimension
    has period ``upper - lower``."""

    name: str
    lower: float
    upper: float
    count: int
    periodic: bool = False

    @property
    def width(self) -> float:
        return (self.upper - self.lower) / self.count


@dataclass(frozen=True)
class InputDim:
    """One input dimension: the finite list of values the controller may pick."""

    name: str
    values: tuple


@dataclass(frozen=True)
class Box:
    """An axis-aligned closed box in state coordinates.

    ``bounds[i] == (lo, hi)``; an unbounded dimension is ``(-inf, inf)``.
    In a periodic dimension ``lo`` may exceed the grid's upper bound or the
    interval may wrap; it is read modulo the period.
    """

    bounds: tuple

    def __post_init__(self):
        object.__setattr__(self, "bounds", tuple((float(a), float(b)) for a, b in self.bounds))


@dataclass
class OdeSpec:
    """A validated ``kind: ode`` spec.

    Attributes
    ----------
    f : callable
        ``f(x, u) -> ndarray (d, M)`` for ``x`` of shape ``(d, M)`` and ``u``
        of shape ``(m, M)``, float64; vectorized over the last axis.
    f_deps : frozenset of int
        State dimensions that ``f`` reads (through definitions too).
    growth_bound : callable
        ``L(u) -> ndarray (M, d, d)`` for ``u`` of shape ``(m, M)``; entry
        ``[k, i, j]`` bounds ``df_i/dx_j`` (``sup`` on the diagonal, ``sup |.|``
        off it) over the whole domain.  Depends on inputs only.
    cost : callable
        ``g(x, u) -> ndarray (M,)``: running cost per step, positive.
    cost_deps : frozenset of int
        State dimensions that the cost reads.
    cost_constant : float or None
        The cost's value when it is a constant expression (then ``cost`` is
        still callable), else ``None``.
    """

    name: str
    text: str
    source: Optional[str]
    states: tuple
    inputs: tuple
    tau: float
    substeps: int
    disturbance: np.ndarray
    f: Callable
    f_deps: frozenset
    growth_bound: Callable
    cost: Callable
    cost_deps: frozenset
    cost_constant: Optional[float]
    targets: tuple
    obstacles: tuple
    description: str = ""
    kind: str = field(default="ode", init=False)

    @property
    def state_names(self):
        return [s.name for s in self.states]

    @property
    def input_names(self):
        return [u.name for u in self.inputs]


@dataclass
class FiniteSpec:
    """A validated ``kind: finite`` spec: an explicit transition system.

    Attributes
    ----------
    succ_ptr : ndarray (n_states * n_inputs + 1,), int64
        CSR offsets: successors of pair ``p = x * n_inputs + u`` are
        ``succ[succ_ptr[p]:succ_ptr[p + 1]]``; an empty list means the input is
        not available at ``x``.
    succ : ndarray (n_transitions,), int32
    cost : ndarray (n_states * n_inputs,), float64, positive
    targets, obstacles : ndarray (n_states,), bool
    """

    name: str
    text: str
    source: Optional[str]
    state_names: tuple
    input_names: tuple
    succ_ptr: np.ndarray
    succ: np.ndarray
    cost: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray
    description: str = ""
    kind: str = field(default="finite", init=False)

    @property
    def n_states(self):
        return len(self.state_names)

    @property
    def n_inputs(self):
        return len(self.input_names)


# ---------------------------------------------------------------------------
# The parser
# ---------------------------------------------------------------------------

_ODE_KEYS = (
    "symctl", "name", "description", "kind", "states", "inputs", "sampling_time",
    "integration", "define", "dynamics", "disturbance", "growth_bound", "target",
    "targets", "obstacles", "cost",
)
_FINITE_KEYS = (
    "symctl", "name", "description", "kind", "states", "inputs", "transitions",
    "targets", "target", "obstacles", "cost",
)
_KINDS = ("ode", "finite")
#: Hints for keys people commonly use by other names.
_KEY_HINTS = {
    "tau": "sampling_time",
    "dt": "sampling_time",
    "period": "sampling_time",
    "defines": "define",
    "definitions": "define",
    "obstacle": "obstacles",
    "growth": "growth_bound",
    "L": "growth_bound",
    "w": "disturbance",
    "n": "cells",
    "count": "cells",
    "step": "width",
    "min": "lower",
    "max": "upper",
    "num": "points",
}
#: Largest number of input grid points on which growth-bound signs are checked.
_GROWTH_CHECK_LIMIT = 10_000_000
_CHUNK = 100_000


def _show(value, limit=60):
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _join(path, key):
    return f"{path}.{key}" if path else str(key)


class _Ctx:
    """Carries the source name for errors."""

    def __init__(self, source):
        self.source = source

    def fail(self, key, message):
        raise SpecError(key, message, self.source)

    # -- generic helpers ----------------------------------------------------
    def mapping(self, value, key, what="a mapping"):
        if not isinstance(value, dict):
            self.fail(key, f"expected {what}, got {_show(value)}")
        return value

    def check_keys(self, mapping, path, allowed, required=(), where=None):
        where = where or (f"'{path}'" if path else "spec")
        for k in mapping:
            if k not in allowed:
                hint = ";"
                close = difflib.get_close_matches(str(k), [str(a) for a in allowed], n=1, cutoff=0.6)
                if close:
                    hint = f"; did you mean '{close[0]}'?"
                elif str(k) in _KEY_HINTS and _KEY_HINTS[str(k)] in allowed:
                    hint = f"; did you mean '{_KEY_HINTS[str(k)]}'?"
                self.fail(
                    _join(path, k),
                    f"unknown key {_show(k)} in {where}{hint} expected one of: "
                    + ", ".join(allowed),
                )
        for k in required:
            if k not in mapping:
                self.fail(_join(path, k), f"missing required key '{k}' in {where}")

    def number(self, value, key, *, finite=True, positive=False, nonneg=False):
        try:
            v = eval_constant(value, key, self.source)
        except ExpressionError as exc:
            if exc.message.startswith("expected"):
                raise
            raise ExpressionError(
                key, f"expected a number or a constant expression, got {_show(value)}: {exc.message}",
                self.source,
            ) from None
        if finite and not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {_show(value)} = {v}")
        if positive and not v > 0:
            self.fail(key, f"expected a number > 0, got {_show(value)}")
        if nonneg and not v >= 0:
            self.fail(key, f"expected a number >= 0, got {_show(value)}")
        return v

    def integer(self, value, key, minimum=None):
        ok = False
        if isinstance(value, bool):
            ok = False
        elif isinstance(value, (int, np.integer)):
            ok = True
        elif isinstance(value, float) and value.is_integer() and abs(value) < 2**62:
            ok = True
        if not ok:
            self.fail(key, f"expected an integer, got {_show(value)}")
        v = int(value)
        if minimum is not None and v < minimum:
            self.fail(key, f"expected an integer >= {minimum}, got {_show(value)}")
        return v

    def string(self, value, key, what="a string"):
        if not isinstance(value, str):
            self.fail(key, f"expected {what}, got {_show(value)}")
        return value

    def identifier(self, value, key, used):
        if not isinstance(value, str) or not value.isidentifier() or keyword.iskeyword(value):
            self.fail(
                key,
                f"expected a name (letters, digits, underscore; not starting with a digit; "
                f"not a Python keyword), got {_show(value)}",
            )
        if value in RESERVED:
            self.fail(
                key,
                f"name {value!r} is reserved (a function or constant of the expression "
                "language: " + ", ".join(sorted(RESERVED)) + ")",
            )
        if value in used:
            self.fail(key, f"duplicate name {value!r}; already used by {used[value]}")
        used[value] = key
        return value

    def expr(self, value, names, key):
        if value is None:
            self.fail(key, "expected an expression, got nothing (null)")
        return compile_expr(value, names, key, self.source)


# -- reading the text -------------------------------------------------------

class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that rejects duplicate mapping keys."""


def _construct_mapping(loader, node, deep=False):
    loader.flatten_mapping(node)
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"unhashable key {_show(key)}", key_node.start_mark
            ) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark,
                f"duplicate key {_show(key)}", key_node.start_mark,
            )
        seen[key] = True
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping
)


def _read(path_or_text, source):
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        text = path_or_text
    elif isinstance(path_or_text, (str, os.PathLike)):
        path = os.fspath(path_or_text)
        if source is None:
            source = path
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            raise SpecError("", f"spec file not found: {path!r}", source) from None
        except IsADirectoryError:
            raise SpecError("", f"spec path is a directory, not a file: {path!r}", source) from None
        except UnicodeDecodeError as exc:
            raise SpecError("", f"spec file is not valid UTF-8 text: {exc}", source) from None
        except OSError as exc:
            raise SpecError("", f"cannot read spec file {path!r}: {exc.strerror or exc}", source) from None
    else:
        raise SpecError("", f"expected a spec file path or YAML text, got {_show(path_or_text)}", source)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        problem = " ".join(str(problem).split())  # one line
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise SpecError("", f"invalid YAML{where}: {problem}", source) from None
    return text, data, source


def load_spec(path_or_text, source=None):
    """Parse and validate a spec; return :class:`OdeSpec` or :class:`FiniteSpec`.

    Parameters
    ----------
    path_or_text : str or os.PathLike
        A file path, or YAML text when it contains a newline.
    source : str, optional
        Name used in error messages (defaults to the path).

    Raises
    ------
    SpecError
        On any mistake, naming the key path, the bad value and what was expected.
    """
    text, data, source = _read(path_or_text, source)
    ctx = _Ctx(source)
    if data is None:
        ctx.fail("", "the spec is empty; expected a mapping of keys (name, states, ...)")
    if not isinstance(data, dict):
        ctx.fail("", f"the top level of a spec must be a mapping of keys, got {type(data).__name__} {_show(data)}")
    if "symctl" in data:
        v = data["symctl"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != SPEC_FORMAT_VERSION:
            ctx.fail(
                "symctl",
                f"unsupported spec format version {_show(v)}; this symctl reads version "
                f"{SPEC_FORMAT_VERSION}",
            )
    kind = data.get("kind", "ode")
    if kind not in _KINDS:
        ctx.fail("kind", f"unknown kind {_show(kind)}; expected one of: " + ", ".join(_KINDS))
    if kind == "ode":
        return _load_ode(ctx, data, text)
    return _load_finite(ctx, data, text)


def _common(ctx, data):
    name = ctx.string(data["name"], "name", "a non-empty string")
    if not name.strip():
        ctx.fail("name", "expected a non-empty string")
    desc = data.get("description", "")
    if desc is None:
        desc = ""
    desc = ctx.string(desc, "description")
    return name, desc


def _target_key(data, ctx, required=True):
    if "target" in data and "targets" in data:
        ctx.fail("targets", "give either 'target' or 'targets', not both")
    key = "targets" if "targets" in data else "target"
    if key not in data and required:
        ctx.fail("target", "missing required key 'target' in spec")
    return key


# -- kind: ode --------------------------------------------------------------

def _load_ode(ctx, data, text):
    ctx.check_keys(data, "", _ODE_KEYS, ("name", "states", "inputs", "sampling_time", "dynamics", "growth_bound"))
    tkey = _target_key(data, ctx)
    name, desc = _common(ctx, data)
    used = {}

    # states
    states_raw = data["states"]
    if not isinstance(states_raw, list) or not states_raw:
        ctx.fail("states", f"expected a non-empty list of state dimensions, got {_show(states_raw)}")
    states = []
    for i, s in enumerate(states_raw):
        p = f"states[{i}]"
        ctx.mapping(s, p, "a mapping {name, lower, upper, width or cells, periodic}")
        ctx.check_keys(s, p, ("name", "lower", "upper", "width", "cells", "periodic"), ("name", "lower", "upper"))
        sname = ctx.identifier(s["name"], f"{p}.name", used)
        lo = ctx.number(s["lower"], f"{p}.lower")
        hi = ctx.number(s["upper"], f"{p}.upper")
        if not lo < hi:
            ctx.fail(f"{p}.upper", f"expected upper > lower, got lower={lo:g}, upper={hi:g}")
        if ("width" in s) == ("cells" in s):
            ctx.fail(p, "give exactly one of 'width' or 'cells'" + (", not both" if "width" in s else ""))
        if "cells" in s:
            count = ctx.integer(s["cells"], f"{p}.cells", minimum=1)
        else:
            w = ctx.number(s["width"], f"{p}.width", positive=True)
            span = hi - lo
            n = span / w
            count = int(round(n))
            if count < 1 or abs(count * w - span) > 1e-9 * span:
                lo_n = max(1, int(math.floor(n)))
                ctx.fail(
                    f"{p}.width",
                    f"width {_show(s['width'])} does not divide upper - lower = {span:g} "
                    f"({span:g} / {w:g} = {n:.6g}); use a width that divides the range, or "
                    f"cells: {lo_n} (width {span / lo_n:.6g})",
                )
        periodic = s.get("periodic", False)
        if not isinstance(periodic, bool):
            ctx.fail(f"{p}.periodic", f"expected true or false, got {_show(periodic)}")
        if count > MAX_CELLS:
            ctx.fail(f"{p}.cells" if "cells" in s else f"{p}.width",
                     f"{count} cells along {sname}: more than symctl's limit of {MAX_CELLS}")
        states.append(StateDim(sname, float(lo), float(hi), count, periodic))
    total = math.prod(st.count for st in states)
    if total > MAX_CELLS:
        ctx.fail("states", f"the grid has {total:.3g} cells "
                 f"({' x '.join(str(st.count) for st in states)}), more than symctl's limit of "
                 f"{MAX_CELLS:.3g}; use wider cells")
    states = tuple(states)
    state_names = [s.name for s in states]
    sidx = {n: i for i, n in enumerate(state_names)}

    # inputs
    inputs_raw = data["inputs"]
    if not isinstance(inputs_raw, list) or not inputs_raw:
        ctx.fail("inputs", f"expected a non-empty list of input dimensions, got {_show(inputs_raw)}")
    inputs = []
    for i, u in enumerate(inputs_raw):
        p = f"inputs[{i}]"
        ctx.mapping(u, p, "a mapping {name, lower, upper, points} or {name, values}")
        ctx.check_keys(u, p, ("name", "lower", "upper", "points", "values"), ("name",))
        uname = ctx.identifier(u["name"], f"{p}.name", used)
        if "values" in u:
            extra = [k for k in ("lower", "upper", "points") if k in u]
            if extra:
                ctx.fail(f"{p}.{extra[0]}", "give either 'values' or 'lower', 'upper', 'points', not both")
            vals_raw = u["values"]
            if not isinstance(vals_raw, list) or not vals_raw:
                ctx.fail(f"{p}.values", f"expected a non-empty list of numbers, got {_show(vals_raw)}")
            vals = []
            for j, v in enumerate(vals_raw):
                x = ctx.number(v, f"{p}.values[{j}]")
                if x in vals:
                    ctx.fail(f"{p}.values[{j}]", f"duplicate input value {x:g}")
                vals.append(x)
        else:
            missing = [k for k in ("lower", "upper", "points") if k not in u]
            if missing:
                ctx.fail(
                    f"{p}.{missing[0]}",
                    f"missing '{missing[0]}': an input needs either 'values: [...]' or "
                    "'lower', 'upper' and 'points'",
                )
            lo = ctx.number(u["lower"], f"{p}.lower")
            hi = ctx.number(u["upper"], f"{p}.upper")
            pts = ctx.integer(u["points"], f"{p}.points", minimum=1)
            if pts == 1:
                if lo != hi:
                    ctx.fail(f"{p}.points", "points: 1 needs lower == upper; for a single value use values: [v]")
                vals = [lo]
            else:
                if not lo < hi:
                    ctx.fail(f"{p}.upper", f"expected upper > lower, got lower={lo:g}, upper={hi:g}")
                vals = [float(v) for v in np.linspace(lo, hi, pts)]
        inputs.append(InputDim(uname, tuple(float(v) for v in vals)))
    inputs = tuple(inputs)
    input_names = [u.name for u in inputs]

    # sampling time, integration
    tau = ctx.number(data["sampling_time"], "sampling_time", positive=True)
    substeps = 10
    integ = data.get("integration")
    if integ is not None:
        ctx.mapping(integ, "integration", "a mapping {substeps, method}")
        ctx.check_keys(integ, "integration", ("substeps", "method"))
        if "substeps" in integ:
            substeps = ctx.integer(integ["substeps"], "integration.substeps", minimum=1)
        if "method" in integ and integ["method"] != "rk4":
            ctx.fail("integration.method", f"unknown method {_show(integ['method'])}; expected: rk4")

    # definitions
    defines = []  # (name, Expr)
    d_raw = data.get("define")
    if d_raw is not None:
        ctx.mapping(d_raw, "define", "a mapping name -> expression")
        all_def = [k for k in d_raw]
        for k in all_def:
            ctx.identifier(k, f"define.{k}", used)
        base = set(state_names) | set(input_names)
        for pos, (k, v) in enumerate(d_raw.items()):
            key = f"define.{k}"
            ex = ctx.expr(v, base | set(all_def), key)
            later = sorted(ex.names & set(all_def[pos:]))
            if later:
                ctx.fail(
                    key,
                    f"{k!r} uses {', '.join(repr(n) for n in later)}, which is defined at or after "
                    f"it; definitions are evaluated in order and may only use states, inputs and "
                    f"earlier definitions",
                )
            defines.append((k, ex))
    def_names = [k for k, _ in defines]
    all_names = frozenset(state_names) | frozenset(input_names) | frozenset(def_names)

    # transitive state dependencies of definitions
    def_state_deps = {}
    def_uses = {}
    for k, ex in defines:
        deps = {n for n in ex.names if n in sidx}
        uses = {n for n in ex.names if n in def_uses}
        for n in list(uses):
            deps |= def_state_deps[n]
            uses |= def_uses[n]
        def_state_deps[k] = frozenset(deps)
        def_uses[k] = frozenset(uses)

    def closure(exprs):
        """(state deps as indices, needed definitions in order)."""
        deps, need = set(), set()
        for ex in exprs:
            for n in ex.names:
                if n in sidx:
                    deps.add(n)
                elif n in def_uses:
                    deps |= def_state_deps[n]
                    need.add(n)
                    need |= def_uses[n]
        return (
            frozenset(sidx[n] for n in deps),
            tuple((k, ex) for k, ex in defines if k in need),
        )

    # dynamics
    dyn_raw = ctx.mapping(data["dynamics"], "dynamics", "a mapping state -> expression")
    for k in dyn_raw:
        if k not in sidx:
            ctx.fail(f"dynamics.{k}", f"unknown state {_show(k)} in dynamics; states: " + ", ".join(state_names))
    dyn = []
    for sn in state_names:
        if sn not in dyn_raw:
            ctx.fail(f"dynamics.{sn}", f"missing dynamics for state '{sn}'; give one expression per state")
        dyn.append(ctx.expr(dyn_raw[sn], all_names, f"dynamics.{sn}"))
    f_deps, f_defs = closure(dyn)

    # disturbance
    dist = np.zeros(len(states), dtype=np.float64)
    dist_raw = data.get("disturbance")
    if dist_raw is not None:
        ctx.mapping(dist_raw, "disturbance", "a mapping state -> half-width >= 0")
        for k, v in dist_raw.items():
            if k not in sidx:
                ctx.fail(f"disturbance.{k}", f"unknown state {_show(k)}; states: " + ", ".join(state_names))
            dist[sidx[k]] = ctx.number(v, f"disturbance.{k}", nonneg=True)

    # growth bound
    gb_raw = ctx.mapping(data["growth_bound"], "growth_bound", "a mapping row-state -> {column-state: expression}")
    gb = []  # (i, j, Expr)
    for r, row in gb_raw.items():
        if r not in sidx:
            ctx.fail(f"growth_bound.{r}", f"unknown state {_show(r)}; states: " + ", ".join(state_names))
        if row is None:
            continue
        ctx.mapping(row, f"growth_bound.{r}", "a mapping column-state -> expression")
        for c, v in row.items():
            key = f"growth_bound.{r}.{c}"
            if c not in sidx:
                ctx.fail(key, f"unknown state {_show(c)}; states: " + ", ".join(state_names))
            ex = ctx.expr(v, all_names, key)
            sdeps, _ = closure([ex])
            if sdeps:
                via = sorted(state_names[i] for i in sdeps)
                ctx.fail(
                    key,
                    f"{_show(v)} depends on state {', '.join(via)}; L(u) must bound the Jacobian "
                    "over the whole domain, so it may depend on inputs only (and on definitions "
                    "that use inputs only)",
                )
            gb.append((sidx[r], sidx[c], ex))
    _, gb_defs = closure([ex for _, _, ex in gb])

    d, m = len(states), len(inputs)

    def make_env(x, u, defs):
        env = {}
        if x is not None:
            for i, sn in enumerate(state_names):
                env[sn] = x[i]
        for j, un in enumerate(input_names):
            env[un] = u[j]
        for k, ex in defs:
            env[k] = ex.raw(env)
        return env

    def f(x, u):
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape[1:], u.shape[1:])
        out = np.empty((d,) + shape, dtype=np.float64)
        with np.errstate(all="ignore"):
            env = make_env(x, u, f_defs)
            for i, ex in enumerate(dyn):
                out[i] = ex.raw(env)
        return out

    def growth_bound(u):
        u = np.asarray(u, dtype=np.float64)
        shape = u.shape[1:]
        out = np.zeros(shape + (d, d), dtype=np.float64)
        with np.errstate(all="ignore"):
            env = make_env(None, u, gb_defs)
            for i, j, ex in gb:
                out[..., i, j] = ex.raw(env)
        return out

    # check the growth bound on the input grid
    if gb:
        n_grid = 1
        for inp in inputs:
            n_grid *= len(inp.values)
        if n_grid <= _GROWTH_CHECK_LIMIT:
            axes = [np.asarray(inp.values) for inp in inputs]
            sizes = [len(a) for a in axes]
            for start in range(0, n_grid, _CHUNK):
                flat = np.arange(start, min(n_grid, start + _CHUNK))
                idx = np.unravel_index(flat, sizes)
                ug = np.stack([axes[j][idx[j]] for j in range(m)])
                L = growth_bound(ug)
                for i, j, ex in gb:
                    col = L[:, i, j]
                    bad = ~np.isfinite(col)
                    if i != j:
                        bad |= col < 0
                    if bad.any():
                        k = int(np.argmax(bad))
                        at = ", ".join(f"{n}={ug[q, k]:g}" for q, n in enumerate(input_names))
                        what = "not finite" if not np.isfinite(col[k]) else "negative"
                        extra = (
                            "; off-diagonal entries bound |df_i/dx_j| and must be >= 0"
                            if what == "negative" else ""
                        )
                        ctx.fail(
                            f"growth_bound.{state_names[i]}.{state_names[j]}",
                            f"{ex.text!r} is {what} ({col[k]:g}) at input {at}{extra}",
                        )

    # cost
    cost_raw = data.get("cost", 1)
    cost_ex = ctx.expr(cost_raw, all_names, "cost")
    cost_deps, cost_defs = closure([cost_ex])
    cost_constant = None
    if cost_ex.is_constant:
        cost_constant = cost_ex.constant_value()
        if not (math.isfinite(cost_constant) and cost_constant > 0):
            ctx.fail("cost", f"the cost must be finite and > 0, got {_show(cost_raw)} = {cost_constant:g}")

    def cost(x, u):
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape[1:], u.shape[1:])
        out = np.empty(shape, dtype=np.float64)
        with np.errstate(all="ignore"):
            env = make_env(x, u, cost_defs)
            out[...] = cost_ex.raw(env)
        return out

    # boxes
    targets = _boxes(ctx, data[tkey], tkey, state_names, required=True)
    obstacles = _boxes(ctx, data.get("obstacles"), "obstacles", state_names, required=False)

    return OdeSpec(
        name=name,
        text=text,
        source=ctx.source,
        states=states,
        inputs=inputs,
        tau=float(tau),
        substeps=substeps,
        disturbance=dist,
        f=f,
        f_deps=f_deps,
        growth_bound=growth_bound,
        cost=cost,
        cost_deps=cost_deps,
        cost_constant=cost_constant,
        targets=targets,
        obstacles=obstacles,
        description=desc,
    )


_UNBOUNDED = ("R", "all")


def _boxes(ctx, raw, key, state_names, required):
    if raw is None:
        if required:
            ctx.fail(key, "expected a non-empty list of boxes")
        return ()
    if isinstance(raw, dict):
        items = [(key, raw)]
    elif isinstance(raw, list):
        if not raw and required:
            ctx.fail(key, "expected a non-empty list of boxes, got []")
        items = [(f"{key}[{i}]", b) for i, b in enumerate(raw)]
    else:
        ctx.fail(key, f"expected a list of boxes (mappings state -> [lo, hi]), got {_show(raw)}")
    out = []
    for p, b in items:
        ctx.mapping(b, p, "a box: a mapping state -> [lo, hi] or 'R'")
        bounds = [(-math.inf, math.inf)] * len(state_names)
        for k, v in b.items():
            kp = f"{p}.{k}"
            if k not in state_names:
                close = difflib.get_close_matches(str(k), state_names, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ";"
                ctx.fail(kp, f"unknown state {_show(k)} in box{hint} states: " + ", ".join(state_names))
            if isinstance(v, str) and v.strip() in _UNBOUNDED:
                continue
            if not isinstance(v, list) or len(v) != 2:
                ctx.fail(kp, f"expected [lo, hi] (two numbers) or 'R', got {_show(v)}")
            lo = ctx.number(v[0], kp, finite=False)
            hi = ctx.number(v[1], kp, finite=False)
            if lo > hi:
                ctx.fail(kp, f"empty interval: lo = {lo:g} > hi = {hi:g} in {_show(v)}")
            if lo == math.inf or hi == -math.inf:
                ctx.fail(kp, f"interval {_show(v)} is empty")
            bounds[state_names.index(k)] = (lo, hi)
        out.append(Box(bounds=tuple(bounds)))
    return tuple(out)


# -- kind: finite -----------------------------------------------------------

class _Names:
    """Resolves references (ints or names) to indices."""

    def __init__(self, ctx, raw, key, what):
        self.ctx, self.what = ctx, what
        if isinstance(raw, bool):
            ctx.fail(key, f"expected a positive integer or a list of names, got {_show(raw)}")
        if isinstance(raw, (int, np.integer)):
            if raw < 1:
                ctx.fail(key, f"expected a positive number of {what}s, got {_show(raw)}")
            if raw > 10**7:
                ctx.fail(key, f"{raw} {what}s is more than an explicit system may have here "
                         "(10^7); use kind: ode for large systems")
            names = [str(i) for i in range(int(raw))]
            self.by_index = True
        elif isinstance(raw, list) and raw:
            names = []
            for i, n in enumerate(raw):
                if isinstance(n, bool) or not isinstance(n, (str, int)):
                    ctx.fail(f"{key}[{i}]", f"expected a {what} name (string or integer), got {_show(n)}")
                s = str(n)
                if not s.strip():
                    ctx.fail(f"{key}[{i}]", f"empty {what} name")
                if s in names:
                    ctx.fail(f"{key}[{i}]", f"duplicate {what} name {s!r}")
                names.append(s)
            # ints may be read as indices only when no name looks like an integer
            self.by_index = not any(_is_int_text(s) for s in names)
        else:
            ctx.fail(key, f"expected a positive integer or a non-empty list of {what} names, got {_show(raw)}")
        self.names = tuple(names)
        self.index = {n: i for i, n in enumerate(names)}

    def __call__(self, ref, key):
        if isinstance(ref, bool) or not isinstance(ref, (str, int, np.integer)):
            self.ctx.fail(key, f"expected a {self.what} (name or index), got {_show(ref)}")
        s = str(ref)
        if s in self.index:
            return self.index[s]
        if self.by_index and isinstance(ref, (int, np.integer)) and 0 <= ref < len(self.names):
            return int(ref)
        shown = ", ".join(self.names[:20]) + (", ..." if len(self.names) > 20 else "")
        self.ctx.fail(key, f"unknown {self.what} {_show(ref)}; {self.what}s: {shown}")


def _is_int_text(s):
    try:
        int(s)
        return True
    except ValueError:
        return False


def _load_finite(ctx, data, text):
    ctx.check_keys(data, "", _FINITE_KEYS, ("name", "states", "inputs", "transitions"))
    tkey = _target_key(data, ctx)
    name, desc = _common(ctx, data)
    S = _Names(ctx, data["states"], "states", "state")
    U = _Names(ctx, data["inputs"], "inputs", "input")
    N, nu = len(S.names), len(U.names)

    succ_lists = [None] * (N * nu)
    tr = data["transitions"]
    ctx.mapping(tr, "transitions", "a mapping state -> {input: [successor states]}")
    seen_x = {}
    for xr, row in tr.items():
        kx = f"transitions.{xr}"
        x = S(xr, kx)
        if x in seen_x:
            ctx.fail(kx, f"state {S.names[x]!r} given twice (also as {seen_x[x]!r})")
        seen_x[x] = xr
        if row is None:
            continue
        ctx.mapping(row, kx, "a mapping input -> [successor states]")
        seen_u = {}
        for ur, lst in row.items():
            ku = f"{kx}.{ur}"
            uu = U(ur, ku)
            if uu in seen_u:
                ctx.fail(ku, f"input {U.names[uu]!r} given twice (also as {seen_u[uu]!r})")
            seen_u[uu] = ur
            if not isinstance(lst, list):
                lst = [lst]
            if not lst:
                ctx.fail(ku, "empty successor list; omit the input to make it unavailable at this state")
            succ_lists[x * nu + uu] = sorted({S(y, f"{ku}[{k}]") for k, y in enumerate(lst)})

    ptr = np.zeros(N * nu + 1, dtype=np.int64)
    for p, lst in enumerate(succ_lists):
        ptr[p + 1] = ptr[p] + (len(lst) if lst else 0)
    succ = np.empty(int(ptr[-1]), dtype=np.int32)
    for p, lst in enumerate(succ_lists):
        if lst:
            succ[ptr[p]:ptr[p + 1]] = lst

    def state_set(raw, key, required):
        mask = np.zeros(N, dtype=bool)
        if raw is None:
            if required:
                ctx.fail(key, "expected a non-empty list of states")
            return mask
        if not isinstance(raw, list):
            ctx.fail(key, f"expected a list of states, got {_show(raw)}")
        if required and not raw:
            ctx.fail(key, "expected a non-empty list of states, got []")
        for i, r in enumerate(raw):
            mask[S(r, f"{key}[{i}]")] = True
        return mask

    targets = state_set(data[tkey], tkey, True)
    obstacles = state_set(data.get("obstacles"), "obstacles", False)

    cost = np.ones(N * nu, dtype=np.float64)
    c_raw = data.get("cost")
    if c_raw is not None:
        if isinstance(c_raw, dict):
            for xr, row in c_raw.items():
                kx = f"cost.{xr}"
                x = S(xr, kx)
                ctx.mapping(row, kx, "a mapping input -> cost")
                for ur, v in row.items():
                    ku = f"{kx}.{ur}"
                    cost[x * nu + U(ur, ku)] = ctx.number(v, ku, positive=True)
        else:
            cost[:] = ctx.number(c_raw, "cost", positive=True)

    return FiniteSpec(
        name=name,
        text=text,
        source=ctx.source,
        state_names=S.names,
        input_names=U.names,
        succ_ptr=ptr,
        succ=succ,
        cost=cost,
        targets=targets,
        obstacles=obstacles,
        description=desc,
    )


def parse_boxes(raw, state_names, key="boxes", source=None):
    """Boxes written as in a spec (a list of mappings ``state -> [lo, hi]``
    or ``'R'``, or a single mapping), e.g. from a YAML file of obstacles.

    Returns
    -------
    tuple of Box

    Raises
    ------
    SpecError
    """
    return _boxes(_Ctx(source), raw, key, list(state_names), required=True)
