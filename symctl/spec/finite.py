"""``kind: finite``: an explicit finite transition system (states, inputs,
successor lists), e.g. the paper's Fig. 3 example."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .common import common, show
from .objectives import allowed_keys, check_objective_keys
from .sets import target_key

FINITE_KEYS = (
    "symctl", "name", "description", "kind", "objective", "states", "inputs", "transitions",
    "targets", "target", "safe", "obstacles", "cost",
)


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
        ``targets`` is all false for ``objective: safety``.
    safe : ndarray (n_states,), bool, or None
        ``objective: safety``: the safe states (``None`` otherwise).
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
    objective: str = "reach-avoid"
    safe: Optional[np.ndarray] = None
    kind: str = field(default="finite", init=False)

    @property
    def n_states(self):
        return len(self.state_names)

    @property
    def n_inputs(self):
        return len(self.input_names)



class _Names:
    """Resolves references (ints or names) to indices."""

    def __init__(self, ctx, raw, key, what):
        self.ctx, self.what = ctx, what
        if isinstance(raw, bool):
            ctx.fail(key, f"expected a positive integer or a list of names, got {show(raw)}")
        if isinstance(raw, (int, np.integer)):
            if raw < 1:
                ctx.fail(key, f"expected a positive number of {what}s, got {show(raw)}")
            if raw > 10**7:
                ctx.fail(key, f"{raw} {what}s is more than an explicit system may have here "
                         "(10^7); use kind: ode for large systems")
            names = [str(i) for i in range(int(raw))]
            self.by_index = True
        elif isinstance(raw, list) and raw:
            names = []
            for i, n in enumerate(raw):
                if isinstance(n, bool) or not isinstance(n, (str, int)):
                    ctx.fail(f"{key}[{i}]", f"expected a {what} name (string or integer), got {show(n)}")
                s = str(n)
                if not s.strip():
                    ctx.fail(f"{key}[{i}]", f"empty {what} name")
                if s in names:
                    ctx.fail(f"{key}[{i}]", f"duplicate {what} name {s!r}")
                names.append(s)
            # ints may be read as indices only when no name looks like an integer
            self.by_index = not any(_is_int_text(s) for s in names)
        else:
            ctx.fail(key, f"expected a positive integer or a non-empty list of {what} names, got {show(raw)}")
        self.names = tuple(names)
        self.index = {n: i for i, n in enumerate(names)}

    def __call__(self, ref, key):
        if isinstance(ref, bool) or not isinstance(ref, (str, int, np.integer)):
            self.ctx.fail(key, f"expected a {self.what} (name or index), got {show(ref)}")
        s = str(ref)
        if s in self.index:
            return self.index[s]
        if self.by_index and isinstance(ref, (int, np.integer)) and 0 <= ref < len(self.names):
            return int(ref)
        shown = ", ".join(self.names[:20]) + (", ..." if len(self.names) > 20 else "")
        self.ctx.fail(key, f"unknown {self.what} {show(ref)}; {self.what}s: {shown}")


def _is_int_text(s):
    try:
        int(s)
        return True
    except ValueError:
        return False


def load_finite(ctx, data, text, objective="reach-avoid"):
    """Parse and validate a ``kind: finite`` spec (``data``, read from ``text``)."""
    check_objective_keys(ctx, data, objective)
    ctx.check_keys(data, "", allowed_keys(FINITE_KEYS, objective), ("name", "states", "inputs", "transitions"))
    safety = objective == "safety"
    tkey = None if safety else target_key(data, ctx)
    if safety and "safe" not in data:
        ctx.fail("safe", "missing required key 'safe' in spec (objective: safety stays in these "
                 "states forever)")
    name, desc = common(ctx, data)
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
            ctx.fail(key, f"expected a list of states, got {show(raw)}")
        if required and not raw:
            ctx.fail(key, "expected a non-empty list of states, got []")
        for i, r in enumerate(raw):
            mask[S(r, f"{key}[{i}]")] = True
        return mask

    if safety:
        targets = np.zeros(N, dtype=bool)
        safe = state_set(data["safe"], "safe", True)
    else:
        targets = state_set(data[tkey], tkey, True)
        safe = None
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
        objective=objective,
        safe=safe,
    )
