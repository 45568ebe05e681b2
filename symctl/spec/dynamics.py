"""The plant of a ``kind: ode`` spec: state grid, inputs, sampling,
definitions, the vector field ``f(x, u)``, the disturbance, the measurement
error and the growth bound ``L(u)``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..expr import substitute
from .common import MAX_CELLS, show

#: Largest number of input grid points on which growth-bound signs are checked.
GROWTH_CHECK_LIMIT = 10_000_000
_CHUNK = 100_000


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


def parse_states(ctx, data, used):
    """``states:``: a tuple of :class:`StateDim` (names recorded in ``used``)."""
    states_raw = data["states"]
    if not isinstance(states_raw, list) or not states_raw:
        ctx.fail("states", f"expected a non-empty list of state dimensions, got {show(states_raw)}")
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
                    f"width {show(s['width'])} does not divide upper - lower = {span:g} "
                    f"({span:g} / {w:g} = {n:.6g}); use a width that divides the range, or "
                    f"cells: {lo_n} (width {span / lo_n:.6g})",
                )
        periodic = s.get("periodic", False)
        if not isinstance(periodic, bool):
            ctx.fail(f"{p}.periodic", f"expected true or false, got {show(periodic)}")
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
    return tuple(states)


def parse_inputs(ctx, data, used):
    """``inputs:``: a tuple of :class:`InputDim`."""
    inputs_raw = data["inputs"]
    if not isinstance(inputs_raw, list) or not inputs_raw:
        ctx.fail("inputs", f"expected a non-empty list of input dimensions, got {show(inputs_raw)}")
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
                ctx.fail(f"{p}.values", f"expected a non-empty list of numbers, got {show(vals_raw)}")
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
    return tuple(inputs)


def parse_sampling(ctx, data):
    """``(tau, substeps)`` from ``sampling_time`` and ``integration``."""
    tau = ctx.number(data["sampling_time"], "sampling_time", positive=True)
    substeps = 10
    integ = data.get("integration")
    if integ is not None:
        ctx.mapping(integ, "integration", "a mapping {substeps, method}")
        ctx.check_keys(integ, "integration", ("substeps", "method"))
        if "substeps" in integ:
            substeps = ctx.integer(integ["substeps"], "integration.substeps", minimum=1)
        if "method" in integ and integ["method"] != "rk4":
            ctx.fail("integration.method", f"unknown method {show(integ['method'])}; expected: rk4")
    return float(tau), substeps


class Model:
    """States, inputs and definitions: the names expressions may use, the
    states an expression reads through definitions, and evaluation
    environments.

    Attributes
    ----------
    state_names, input_names : list of str
    defines : list of (str, Expr)
        Definitions in order.
    all_names : frozenset of str
    """

    def __init__(self, ctx, data, states, inputs, used):
        self.ctx = ctx
        self.state_names = [s.name for s in states]
        self.input_names = [u.name for u in inputs]
        self.sidx = {n: i for i, n in enumerate(self.state_names)}
        state_names, input_names = self.state_names, self.input_names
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
        self.defines = defines
        def_names = [k for k, _ in defines]
        self.all_names = frozenset(state_names) | frozenset(input_names) | frozenset(def_names)
        # transitive state dependencies of definitions
        self.def_state_deps = {}
        self.def_uses = {}
        for k, ex in defines:
            deps = {n for n in ex.names if n in self.sidx}
            uses = {n for n in ex.names if n in self.def_uses}
            for n in list(uses):
                deps |= self.def_state_deps[n]
                uses |= self.def_uses[n]
            self.def_state_deps[k] = frozenset(deps)
            self.def_uses[k] = frozenset(uses)

    def closure(self, exprs):
        """(state deps as indices, needed definitions in order)."""
        deps, need = set(), set()
        for ex in exprs:
            for n in ex.names:
                if n in self.sidx:
                    deps.add(n)
                elif n in self.def_uses:
                    deps |= self.def_state_deps[n]
                    need.add(n)
                    need |= self.def_uses[n]
        return (
            frozenset(self.sidx[n] for n in deps),
            tuple((k, ex) for k, ex in self.defines if k in need),
        )

    def def_uses_input(self, name):
        """Whether definition ``name`` reads an input (directly or through
        other definitions)."""
        exprs = dict(self.defines)
        todo, seen = [name], set()
        while todo:
            n = todo.pop()
            if n in seen or n not in exprs:
                continue
            seen.add(n)
            if any(v in self.input_names for v in exprs[n].names):
                return True
            todo.extend(exprs[n].names)
        return False

    def inlined_trees(self):
        """Every definition's tree with earlier definitions inlined: dict."""
        out = {}
        for k, ex in self.defines:
            out[k] = substitute(ex.tree, out)
        return out

    def make_env(self, x, u, defs):
        env = {}
        if x is not None:
            for i, sn in enumerate(self.state_names):
                env[sn] = x[i]
        for j, un in enumerate(self.input_names):
            env[un] = u[j]
        for k, ex in defs:
            env[k] = ex.raw(env)
        return env


def parse_dynamics(ctx, data, model):
    """``dynamics:``: one Expr per state, in state order; ``(exprs, f, f_deps)``
    with ``f(x, u) -> (d, M)``."""
    state_names, sidx = model.state_names, model.sidx
    dyn_raw = ctx.mapping(data["dynamics"], "dynamics", "a mapping state -> expression")
    for k in dyn_raw:
        if k not in sidx:
            ctx.fail(f"dynamics.{k}", f"unknown state {show(k)} in dynamics; states: " + ", ".join(state_names))
    dyn = []
    for sn in state_names:
        if sn not in dyn_raw:
            ctx.fail(f"dynamics.{sn}", f"missing dynamics for state '{sn}'; give one expression per state")
        dyn.append(ctx.expr(dyn_raw[sn], model.all_names, f"dynamics.{sn}"))
    f_deps, f_defs = model.closure(dyn)
    d = len(state_names)

    def f(x, u):
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape[1:], u.shape[1:])
        out = np.empty((d,) + shape, dtype=np.float64)
        with np.errstate(all="ignore"):
            env = model.make_env(x, u, f_defs)
            for i, ex in enumerate(dyn):
                out[i] = ex.raw(env)
        return out

    # f at fixed inputs: the definitions that read no state, and every subtree
    # that reads inputs only, evaluated once (their order is kept: a
    # definition that reads no state reads no definition that does)
    u_defs = tuple((k, ex) for k, ex in f_defs if not model.def_state_deps[k])
    x_defs = tuple((k, ex) for k, ex in f_defs if model.def_state_deps[k])

    def f_at_inputs(u):
        u = np.asarray(u, dtype=np.float64)
        with np.errstate(all="ignore"):
            fixed = model.make_env(None, u, u_defs)
        # every subtree that reads inputs only, evaluated once (Expr.staged)
        xd = [(k, ex.staged(fixed)) for k, ex in x_defs]
        dy = [ex.staged(fixed) for ex in dyn]
        ushape = u.shape[1:]

        def fx(x):
            shape = x.shape[1:] if x.shape[1:] == ushape else np.broadcast_shapes(x.shape[1:],
                                                                                     ushape)
            out = np.empty((d,) + shape, dtype=np.float64)
            env = {sn: x[i] for i, sn in enumerate(state_names)}
            for k, g in xd:
                env[k] = g(env)
            for i, g in enumerate(dy):
                out[i] = g(env)
            return out

        return fx

    f.at_inputs = f_at_inputs
    return dyn, f, f_deps


def _input_grid_chunks(inputs):
    """The input grid in chunks of columns ``(m, M)``, row-major over the
    input dimensions; nothing beyond :data:`GROWTH_CHECK_LIMIT` points."""
    n_grid = 1
    for inp in inputs:
        n_grid *= len(inp.values)
    if n_grid > GROWTH_CHECK_LIMIT:
        return
    axes = [np.asarray(inp.values) for inp in inputs]
    sizes = [len(a) for a in axes]
    for start in range(0, n_grid, _CHUNK):
        flat = np.arange(start, min(n_grid, start + _CHUNK))
        idx = np.unravel_index(flat, sizes)
        yield np.stack([axes[j][idx[j]] for j in range(len(axes))])


def parse_growth_bound(ctx, data, model, inputs, plant=None):
    """``growth_bound:`` given entry by entry, or ``auto``: ``L(u) -> (M, d, d)``.

    Entries may depend on inputs only; every entry is evaluated on the input
    grid (up to :data:`GROWTH_CHECK_LIMIT` points) and must be finite, and
    ``>= 0`` off the diagonal.  ``auto`` computes ``L(u)`` from the dynamics
    (:class:`symctl.growth.AutoGrowthBound`; ``plant`` is ``(trees, states,
    tau, disturbance, measurement_error)``), checked on the input grid too;
    ``auto-per-class`` the same per class of cells (in the abstraction).
    """
    state_names, input_names, sidx = model.state_names, model.input_names, model.sidx
    raw = data["growth_bound"]
    if isinstance(raw, str) and raw.strip() in ("auto", "auto-per-class"):
        from ..growth import AutoGrowthBound

        trees, states, tau, dist, z = plant
        gb = AutoGrowthBound(trees, states, input_names, tau, dist, z, source=ctx.source,
                             per_class=raw.strip() == "auto-per-class")
        for ug in _input_grid_chunks(inputs):
            gb(ug)  # raises SpecError with the entry, the input and the box
        return gb
    if isinstance(raw, str):
        ctx.fail("growth_bound", f"expected 'auto', 'auto-per-class' or a mapping row-state -> "
                 f"{{column-state: expression}}, got {show(raw)}")
    gb_raw = ctx.mapping(raw, "growth_bound", "a mapping row-state -> {column-state: expression}")
    gb = []  # (i, j, Expr)
    for r, row in gb_raw.items():
        if r not in sidx:
            ctx.fail(f"growth_bound.{r}", f"unknown state {show(r)}; states: " + ", ".join(state_names))
        if row is None:
            continue
        ctx.mapping(row, f"growth_bound.{r}", "a mapping column-state -> expression")
        for c, v in row.items():
            key = f"growth_bound.{r}.{c}"
            if c not in sidx:
                ctx.fail(key, f"unknown state {show(c)}; states: " + ", ".join(state_names))
            ex = ctx.expr(v, model.all_names, key)
            sdeps, _ = model.closure([ex])
            if sdeps:
                via = sorted(state_names[i] for i in sdeps)
                ctx.fail(
                    key,
                    f"{show(v)} depends on state {', '.join(via)}; L(u) must bound the Jacobian "
                    "over the whole domain, so it may depend on inputs only (and on definitions "
                    "that use inputs only)",
                )
            gb.append((sidx[r], sidx[c], ex))
    _, gb_defs = model.closure([ex for _, _, ex in gb])
    d, m = len(state_names), len(input_names)

    def growth_bound(u):
        u = np.asarray(u, dtype=np.float64)
        shape = u.shape[1:]
        out = np.zeros(shape + (d, d), dtype=np.float64)
        with np.errstate(all="ignore"):
            env = model.make_env(None, u, gb_defs)
            for i, j, ex in gb:
                out[..., i, j] = ex.raw(env)
        return out

    # check the growth bound on the input grid
    if gb:
        n_grid = 1
        for inp in inputs:
            n_grid *= len(inp.values)
        if n_grid <= GROWTH_CHECK_LIMIT:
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
    return growth_bound
