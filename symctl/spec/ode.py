"""``kind: ode``: a nonlinear ODE with disturbance on a uniform grid, which
symctl abstracts with a growth bound.  :func:`load_ode` assembles an
:class:`OdeSpec` from the parts in :mod:`.dynamics` and :mod:`.sets`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from ..expr import substitute
from .common import common, show
from .dynamics import Model, parse_dynamics, parse_growth_bound, parse_inputs, parse_sampling, parse_states
from .objectives import allowed_keys, check_objective_keys
from .sets import parse_sets, target_key

ODE_KEYS = (
    "symctl", "name", "description", "kind", "objective", "states", "inputs", "sampling_time",
    "integration", "define", "dynamics", "disturbance", "measurement_error", "growth_bound",
    "target", "targets", "safe", "obstacles", "cost",
)


@dataclass
class OdeSpec:
    """A validated ``kind: ode`` spec.

    Attributes
    ----------
    f : callable
        ``f(x, u) -> ndarray (d, M)`` for ``x`` of shape ``(d, M)`` and ``u``
        of shape ``(m, M)``, float64; vectorized over the last axis.
        ``f.at_inputs(u)`` returns ``fx`` with ``fx(x) == f(x, u)`` bit for
        bit: every definition and subexpression that reads no state is
        evaluated once, for an integrator that holds ``u`` over many stages
        (call ``fx`` under ``np.errstate(all="ignore")``, as ``f``
        evaluates).
    f_deps : frozenset of int
        State dimensions that ``f`` reads (through definitions too).
    growth_bound : callable
        ``L(u) -> ndarray (M, d, d)`` for ``u`` of shape ``(m, M)``; entry
        ``[k, i, j]`` bounds ``df_i/dx_j`` (``sup`` on the diagonal, ``sup |.|``
        off it) over the whole domain.  Depends on inputs only.  With
        ``growth_bound: auto`` a :class:`symctl.growth.AutoGrowthBound`.
    dynamics_trees : list of Node
        ``f_i`` as expression trees, definitions inlined.
    cost : callable
        ``g(x, u) -> ndarray (M,)``: running cost per step, positive.
    cost_deps : frozenset of int
        State dimensions that the cost reads.
    cost_constant : float or None
        The cost's value when it is a constant expression (then ``cost`` is
        still callable), else ``None``.
    targets, obstacles : tuple of Box
        Entries of the sets (boxes, possibly with a ``where`` condition);
        ``targets`` is empty for ``objective: safety``.
    safe : tuple of Box
        ``objective: safety``: the entries of the safe set (empty otherwise).
    measurement_error : ndarray (d,), float64
        Bound ``z`` of the measurement error per state (0: exact state).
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
    objective: str = "reach-avoid"
    measurement_error: Optional[np.ndarray] = None
    dynamics_trees: Optional[list] = None
    safe: tuple = ()
    kind: str = field(default="ode", init=False)

    def __post_init__(self):
        if self.measurement_error is None:
            self.measurement_error = np.zeros(len(self.states))

    @property
    def state_names(self):
        return [s.name for s in self.states]

    @property
    def input_names(self):
        return [u.name for u in self.inputs]


def load_ode(ctx, data, text, objective="reach-avoid"):
    """Parse and validate a ``kind: ode`` spec (``data``, read from ``text``)."""
    check_objective_keys(ctx, data, objective)
    ctx.check_keys(data, "", allowed_keys(ODE_KEYS, objective),
                   ("name", "states", "inputs", "sampling_time", "dynamics", "growth_bound"))
    safety = objective == "safety"
    tkey = None if safety else target_key(data, ctx)
    if safety and "safe" not in data:
        ctx.fail("safe", "missing required key 'safe' in spec (objective: safety stays in this "
                 "set forever)")
    name, desc = common(ctx, data)
    used = {}
    states = parse_states(ctx, data, used)
    inputs = parse_inputs(ctx, data, used)
    tau, substeps = parse_sampling(ctx, data)
    model = Model(ctx, data, states, inputs, used)
    state_names = model.state_names
    dyn, f, f_deps = parse_dynamics(ctx, data, model)
    dist = ctx.per_state(data.get("disturbance"), "disturbance", state_names, "half-width")
    z = ctx.per_state(data.get("measurement_error"), "measurement_error", state_names, "bound")
    trees = [substitute(ex.tree, model.inlined_trees()) for ex in dyn]
    growth_bound = parse_growth_bound(ctx, data, model, inputs, (trees, states, tau, dist, z))

    # cost
    cost_raw = data.get("cost", 1)
    cost_ex = ctx.expr(cost_raw, model.all_names, "cost")
    cost_deps, cost_defs = model.closure([cost_ex])
    cost_constant = None
    if cost_ex.is_constant:
        cost_constant = cost_ex.constant_value()
        if not (math.isfinite(cost_constant) and cost_constant > 0):
            ctx.fail("cost", f"the cost must be finite and > 0, got {show(cost_raw)} = {cost_constant:g}")

    def cost(x, u):
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape[1:], u.shape[1:])
        out = np.empty(shape, dtype=np.float64)
        with np.errstate(all="ignore"):
            env = model.make_env(x, u, cost_defs)
            out[...] = cost_ex.raw(env)
        return out

    # sets
    if safety:
        targets = ()
        safe = parse_sets(ctx, data["safe"], "safe", state_names, required=True, model=model)
    else:
        targets = parse_sets(ctx, data[tkey], tkey, state_names, required=True, model=model)
        safe = ()
    obstacles = parse_sets(ctx, data.get("obstacles"), "obstacles", state_names, required=False,
                           model=model)

    return OdeSpec(
        name=name,
        text=text,
        source=ctx.source,
        states=states,
        inputs=inputs,
        tau=tau,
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
        objective=objective,
        measurement_error=z,
        dynamics_trees=trees,
        safe=safe,
    )
