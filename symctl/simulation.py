"""Closed-loop simulation of the real ODE under a symbolic controller.

At every sampling instant the state's cell is looked up and its input is held
for ``tau`` (zero-order hold) while the spec's ODE, with an admissible
disturbance ``w(t)`` in ``W``, is integrated by a fine RK4.  A run stops at a
target cell, at a cell without a control symbol, when it leaves the domain,
when it enters an obstacle cell, or after ``steps`` steps.  Obstacles can be
inserted into the operating controller at given steps.

A safety controller (``objective: safety``) allows several inputs per cell;
the run picks by the **input rule**: keep the input applied last while the
(measured) cell allows it, else take the allowed input with the smallest
index (at the first step: the smallest allowed index).  Keeping the input
avoids needless switching (chattering between allowed inputs).  Such runs
have no target: they stop at ``steps`` with the outcome ``safe``, or earlier
when the true state leaves the spec's safe set (``unsafe``: checked on the
state itself, pointwise, not on cells), enters an obstacle cell, leaves the
domain, or reaches a cell without an allowed input.

With a measurement error ``z`` (the spec's ``measurement_error``) the
controller does not see the state ``x`` but a measurement ``x + e`` with
``|e_i| <= z_i`` (drawn per sampling instant: uniform, a random corner of the
error box, or none): the input, the target test and the cost follow the
measured cell, while obstacle hits and domain exits are judged on the true
state.  The abstraction accounts for ``z`` (initial radius ``width/2 + z``,
successor boxes inflated by ``z``, targets shrunk and obstacles grown by
``z``), so the guarantee holds for every such measurement: the true state's
cell is always a successor of the measured cell's pair.

Many runs are simulated at once (vectorized over runs).  The cost of a run is
the running cost of the abstraction (the cost of each visited cell and
applied input), so the controller's guarantee reads: a run from cell ``c``
reaches the target with cost at most ``V(c)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .dynamics import at_inputs
from .errors import InputError
from .insertion import insert, obstacle_cells
from .sets import contains
from .solver import NO_INPUT, TARGET

DISTURBANCES = ("random", "none", "worst-corner")

#: Measurement noise models (used when the controller has a measurement error).
MEASUREMENTS = ("random", "worst-corner", "none")

#: Outcomes of a run and the ``mode`` column of the CSV.
RUNNING, REACHED, NO_SYMBOL, LOST, EXITED, HIT, MAX_STEPS = (
    "running", "target", "no-symbol", "lost-symbol", "domain-exit", "obstacle-hit", "max-steps")
#: Outcomes of a run under a safety controller: it stayed in the safe set for
#: all ``steps``, or its true state left the safe set.
SAFE, UNSAFE = "safe", "unsafe"


@dataclass
class Injection:
    """An obstacle inserted into the operating controller before ``step``."""

    step: int
    boxes: tuple
    mode: str = "stopgap"
    latency_s: float = None
    report: dict = None


@dataclass
class Trajectories:
    """Result of :func:`simulate`.

    Attributes
    ----------
    states : ndarray (T + 1, M, d), float64
        The true states; ``nan`` after a run stopped.
    measured : ndarray (T + 1, M, d), float64
        What the controller saw (``states`` plus the measurement error).
    inputs : ndarray (T, M, m), float64
    cells : ndarray (T + 1, M), int64 (-1 outside the domain or after the stop)
    outcome : list of str, length M
    steps : ndarray (M,), int64
        Number of steps each run took.
    cost : ndarray (M,), float64
        Accumulated running cost of the abstraction.
    bound : ndarray (M,), float64
        ``V`` of the initial cell: the guaranteed upper bound of ``cost``.
    injected_at : list of int
    switches : ndarray (M,), int64
        How often each run changed its input (the input rule of a safety
        controller keeps it while allowed).
    objective : str
    """

    states: np.ndarray
    inputs: np.ndarray
    cells: np.ndarray
    outcome: list
    steps: np.ndarray
    cost: np.ndarray
    bound: np.ndarray
    injections: list = field(default_factory=list)
    measured: np.ndarray = None
    switches: np.ndarray = None
    objective: str = "reach-avoid"


def _disturbance(kind, w, shape, rng):
    if kind == "none" or not np.any(w):
        return np.zeros(shape)
    if kind == "random":
        return rng.uniform(-1.0, 1.0, size=shape) * w[:, None]
    # worst-corner: a corner of W
    return np.where(rng.random(shape) < 0.5, -1.0, 1.0) * w[:, None]


def _noise(kind, z, shape, rng):
    """Measurement errors ``e`` with ``|e_i| <= z_i``: (M, d)."""
    if kind == "none" or not np.any(z):
        return np.zeros(shape)
    if kind == "random":
        return rng.uniform(-1.0, 1.0, size=shape) * z[None, :]
    return np.where(rng.random(shape) < 0.5, -1.0, 1.0) * z[None, :]


def simulate(art, spec, x0, steps=300, disturbance="random", seed=None, injections=(),
             substeps=None, on_injection=None, measurement="random", record=True):
    """Simulate the closed loop from the initial states ``x0``.

    Parameters
    ----------
    art : Artifact
        An ODE controller; it is patched in memory by ``injections``.
    spec : OdeSpec
        The spec the controller was synthesized from (its ODE).
    x0 : array_like (M, d)
    steps : int
    disturbance : {"random", "none", "worst-corner"}
        ``random``: ``w`` uniform in ``W``, piecewise constant over each
        integration substep; ``worst-corner``: a random corner of ``W`` per
        sampling period; ``none``: ``w = 0``.
    seed : int, optional
    injections : sequence of Injection
    substeps : int, optional
        RK4 substeps per sampling period (default: twice the spec's).
    on_injection : callable, optional
        ``on_injection(injection, art)`` after each insertion (``--persist``).
    measurement : {"random", "worst-corner", "none"}
        The measurement error the controller sees when the artifact has one
        (``z > 0``): uniform in ``[-z, z]``, a random corner ``±z``, or 0;
        drawn anew at every sampling instant.
    record : bool
        Keep the trajectories (``states``, ``measured``, ``inputs``,
        ``cells``).  ``False`` keeps only what :func:`summary` reads (per run:
        outcome, steps, cost, bound, switches): memory in proportion to the
        runs, not to runs x steps; the runs themselves, and every random
        draw, are the same.

    Returns
    -------
    Trajectories
        Without ``record`` its trajectory arrays are ``None``.
    """
    if art.kind != "ode":
        raise InputError("simulate needs a controller of an ODE spec (kind: ode)")
    if disturbance not in DISTURBANCES:
        raise InputError(f"unknown disturbance {disturbance!r}; expected one of: "
                         + ", ".join(DISTURBANCES))
    if measurement not in MEASUREMENTS:
        raise InputError(f"unknown measurement noise {measurement!r}; expected one of: "
                         + ", ".join(MEASUREMENTS))
    rng = np.random.default_rng(seed)
    g = art.grid
    ab = art.abstraction
    X = np.array(np.atleast_2d(x0), dtype=np.float64)
    M, d = X.shape
    if d != g.ndim:
        raise InputError(f"initial states have {d} coordinates, the controller has {g.ndim} "
                         f"({', '.join(art.state_names)})")
    U = ab.inputs
    m = U.shape[1]
    n_sub = int(substeps or 2 * spec.substeps)
    h = spec.tau / n_sub
    w = np.asarray(spec.disturbance, dtype=np.float64)
    z = np.asarray(ab.measurement_error, dtype=np.float64)
    per = g.periodic
    period = g.upper - g.lower
    ccls_stride = ab.cost_stride
    inj = sorted(injections, key=lambda i: i.step)
    safety = bool(getattr(art, "safety", False))
    cur = np.full(M, -1, dtype=np.int64)  # the input applied last (safety input rule)
    switches = np.zeros(M, dtype=np.int64)

    # the time axes grow as the runs go on (doubling, at most steps + 1 rows):
    # a Monte Carlo batch whose runs end early never holds steps + 1 rows
    # (the vehicle's runs end by step 45 of the default 300)
    cap = min(steps + 1, 64) if record else 1
    states = np.full((cap, M, d), np.nan)
    measured = np.full((cap, M, d), np.nan)
    inputs = np.full((cap, M, m), np.nan)
    cells = np.full((cap, M), -1, dtype=np.int64)
    row = (lambda t: t) if record else (lambda t: 0)  # (without record: one scratch row)

    def grown(a, fill, rows):
        out = np.full((rows,) + a.shape[1:], fill, dtype=a.dtype)
        out[:a.shape[0]] = a
        return out
    outcome = np.array([RUNNING] * M, dtype=object)
    nsteps = np.zeros(M, dtype=np.int64)
    cost = np.zeros(M)
    active = np.ones(M, dtype=bool)
    def measure(X, e):
        Xm = X + e
        if per.any():
            Xm[:, per] = g.lower[per] + np.mod(Xm[:, per] - g.lower[per], period[per])
        return Xm

    # the first measurement and the guarantee V of its cell (before any injection)
    e0 = _noise(measurement, z, X.shape, rng)
    cm0 = g.locate(measure(X, e0))
    bound = np.where(cm0 >= 0, art.controller.value[np.maximum(cm0, 0)], np.inf)
    states[0] = X
    next_inj = 0
    for t in range(steps + 1):
        if record and t + 1 >= cap and cap < steps + 1:
            cap = min(steps + 1, 2 * cap)
            states, measured = grown(states, np.nan, cap), grown(measured, np.nan, cap)
            inputs, cells = grown(inputs, np.nan, cap), grown(cells, -1, cap)
        injected = False
        new_cells = None
        while next_inj < len(inj) and inj[next_inj].step <= t:
            injected = True
            ij = inj[next_inj]
            t0 = time.perf_counter()
            mask = obstacle_cells(art, ij.boxes)
            new_cells = mask if new_cells is None else new_cells | mask
            rep = insert(art, mask, ij.mode)
            ij.latency_s = time.perf_counter() - t0
            ij.report = rep.as_dict()
            if on_injection is not None:
                on_injection(ij, art)
            next_inj += 1
        inp = art.controller.input
        c = g.locate(X)
        c_safe = np.maximum(c, 0)
        cells[row(t), active] = c[active]
        # what the controller sees
        Xm = measure(X, e0 if t == 0 else _noise(measurement, z, X.shape, rng))
        measured[row(t), active] = Xm[active]
        cm = g.locate(Xm) if np.any(z) else c
        cm_safe = np.maximum(cm, 0)
        if injected:
            # runs whose cell lost its symbol, or whose true state lies in the
            # new obstacle (it appeared on top of them; with a measurement
            # error the measured cell can still have a symbol): the patch
            # gives them no guarantee; they are counted, not hidden
            lost = active & (((cm >= 0) & (inp[cm_safe] == NO_INPUT))
                             | ((c >= 0) & new_cells[c_safe]))
            outcome[lost] = LOST
            active &= ~lost
        exited = active & (c < 0)
        hit = active & ~exited & art.obstacle[c_safe]
        if safety:
            # the true state against the spec's safe set, pointwise
            reached = active & ~exited & ~hit & ~contains(g, spec.safe, X)
            outcome[reached] = UNSAFE
        else:
            reached = active & ~exited & ~hit & (cm >= 0) & (inp[cm_safe] == TARGET)
            outcome[reached] = REACHED
        nosym = active & ~exited & ~hit & ~reached & ((cm < 0) | (inp[cm_safe] == NO_INPUT))
        outcome[exited] = EXITED
        outcome[hit] = HIT
        outcome[nosym] = NO_SYMBOL
        active &= ~(exited | hit | reached | nosym)
        if t == steps or not active.any():
            outcome[active] = SAFE if safety else MAX_STEPS
            break
        idx = np.flatnonzero(active)
        cu = inp[cm[idx]]
        if safety:
            # keep the input applied last while the cell allows it
            prev = cur[idx]
            keep = (prev >= 0) & art.controller.allowed[cm[idx], np.maximum(prev, 0)]
            cu = np.where(keep, prev, cu)
            switches[idx] += (prev >= 0) & (cu != prev)
            cur[idx] = cu
        u = U[cu]  # (A, m)
        inputs[row(t), idx] = u
        j = g.unravel(cm[idx])
        cost[idx] += ab.cost[(j * ccls_stride[:, None]).sum(axis=0), cu]
        nsteps[idx] += 1
        x = X[idx].T.copy()
        uu = u.T
        corner = _disturbance(disturbance, w, x.shape, rng) if disturbance == "worst-corner" else None
        fx = at_inputs(spec.f, uu)  # (u is held over the period)
        with np.errstate(all="ignore"):
            for _ in range(n_sub):
                wk = corner if corner is not None else _disturbance(disturbance, w, x.shape, rng)
                k1 = fx(x) + wk
                k2 = fx(x + 0.5 * h * k1) + wk
                k3 = fx(x + 0.5 * h * k2) + wk
                k4 = fx(x + h * k3) + wk
                x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        x = x.T
        if per.any():
            x[:, per] = g.lower[per] + np.mod(x[:, per] - g.lower[per], period[per])
        X[idx] = x
        states[row(t + 1), idx] = x
    T = int(nsteps.max()) if M else 0
    # (copies where the arrays hold rows beyond the longest run: no view keeps them)
    trim = ((lambda a, n: a[:n].copy() if a.shape[0] > n else a) if record else
            (lambda a, n: None))
    return Trajectories(states=trim(states, T + 1), inputs=trim(inputs, T),
                        cells=trim(cells, T + 1), outcome=list(outcome), steps=nsteps,
                        cost=cost, bound=bound, injections=list(inj),
                        measured=trim(measured, T + 1), switches=switches,
                        objective="safety" if safety else "reach-avoid")


def _measurable(art, X, z):
    """Whether every cell that meets the box ``X ± z`` has a control symbol
    (or is a target): every measurement of ``X`` is then usable.  (M,) bool."""
    g = art.grid
    inp = art.controller.input
    rel_lo = (X - z - g.lower) / g.width
    rel_hi = (X + z - g.lower) / g.width
    lo = np.floor(rel_lo).astype(np.int64)
    hi = np.floor(rel_hi).astype(np.int64)
    per = g.periodic
    ok = np.all(per | ((lo >= 0) & (hi < g.counts) & (X - z >= g.lower) & (X + z <= g.upper)), axis=1)
    span = np.where(ok[:, None], hi - lo, 0).max(axis=0) + 1 if len(X) else np.ones(g.ndim, int)
    for off in np.ndindex(*[int(s) for s in span]):
        idx = lo + np.asarray(off)
        inside = np.all(idx <= hi, axis=1)
        idx = np.where(per, np.mod(idx, g.counts), np.clip(idx, 0, g.counts - 1))
        flat = (idx * g.strides).sum(axis=1)
        ok &= ~inside | (inp[flat] != NO_INPUT)
    return ok


def winning_starts(art, n, seed=None):
    """``n`` random initial states: uniform in random winning non-target cells.

    With a measurement error ``z``, only states whose every measurement
    ``x + e`` (``|e| <= z``) lies in a cell with a symbol are kept (drawn
    again otherwise), so that the first measurement is usable.

    Returns (n, d) float64.
    """
    rng = np.random.default_rng(seed)
    inp = art.controller.input
    cand = np.flatnonzero(inp >= 0)
    if cand.size == 0:
        raise InputError("the controller has no winning cell outside the target")
    g = art.grid
    z = np.asarray(art.abstraction.measurement_error, dtype=np.float64)

    def draw(k):
        cells = cand[rng.integers(0, cand.size, k)]
        lo = g.lower[:, None] + g.unravel(cells) * g.width[:, None]
        return (lo + rng.random(lo.shape) * g.width[:, None]).T

    X = draw(n)
    if not np.any(z):
        return X
    for _ in range(200):
        bad = ~_measurable(art, X, z)
        if not bad.any():
            return X
        X[bad] = draw(int(bad.sum()))
    raise InputError("cannot find start states whose measurements (within the measurement error) "
                     "all lie in winning cells; the winning domain is too thin for this error")


def check_start(art, x):
    """Raise InputError unless the state ``x`` (d,) is in a cell with a control
    symbol (or a target cell); say how far the nearest such cell is."""
    g = art.grid
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (g.ndim,):
        raise InputError(f"--from has {x.size} coordinates, the controller has {g.ndim} "
                         f"({', '.join(art.state_names)})")
    c = int(g.locate(x[None])[0])
    if c < 0:
        dom = ", ".join(f"{n} [{a:g}, {b:g}]" for n, a, b in zip(art.state_names, g.lower,
                                                                  g.upper))
        raise InputError(f"start state {fmt_state(x)} is outside the domain ({dom})")
    inp = art.controller.input
    if inp[c] == NO_INPUT:
        win = np.flatnonzero(inp != NO_INPUT)
        if win.size == 0:
            raise InputError("the controller has no winning cell")
        ctr = g.centers(win).T
        dx = ctr - x
        if g.periodic.any():
            P = (g.upper - g.lower)
            dx[:, g.periodic] = (dx[:, g.periodic] + P[g.periodic] / 2) % P[g.periodic] \
                - P[g.periodic] / 2
        k = int(np.argmin(np.linalg.norm(dx, axis=1)))
        raise InputError(
            f"start state {fmt_state(x)} is not winning (its cell has no control symbol); the "
            f"nearest winning cell is centred at {fmt_state(ctr[k])}, "
            f"{float(np.linalg.norm(dx[k])):.3g} away")
    return c


def fmt_state(x):
    return "(" + ", ".join(f"{v:g}" for v in x) + ")"


def summary(tr):
    """Statistics of a batch of runs (the ``--runs`` JSON)."""
    oc = np.array(tr.outcome, dtype=object)
    ok = oc == REACHED

    def stats(a):
        a = np.asarray(a, dtype=np.float64)
        if a.size == 0:
            return None
        return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}

    if tr.objective == "safety":
        safe = oc == SAFE
        return {
            "objective": "safety",
            "runs": int(oc.size),
            "success_rate": float(safe.mean()) if oc.size else None,
            "stayed_safe": int(safe.sum()),
            "unsafe": int((oc == UNSAFE).sum()),
            "obstacle_hits": int((oc == HIT).sum()),
            "domain_exits": int((oc == EXITED).sum()),
            "no_symbol": int((oc == NO_SYMBOL).sum()),
            "lost_symbol_at_injection": int((oc == LOST).sum()),
            "steps": stats(tr.steps),
            "input_switches": stats(tr.switches),
        }

    return {
        "runs": int(oc.size),
        "success_rate": float(ok.mean()) if oc.size else None,
        "reached": int(ok.sum()),
        "obstacle_hits": int((oc == HIT).sum()),
        "domain_exits": int((oc == EXITED).sum()),
        "no_symbol": int((oc == NO_SYMBOL).sum()),
        "lost_symbol_at_injection": int((oc == LOST).sum()),
        "max_steps": int((oc == MAX_STEPS).sum()),
        "cost": stats(tr.cost[ok]),
        "steps": stats(tr.steps[ok]),
        # the guarantee of an unpatched controller: cost <= V(initial cell)
        "cost_within_bound": (None if tr.injections else
                              bool(np.all(tr.cost[ok] <= tr.bound[ok] * (1 + 1e-9) + 1e-9))),
    }


def default_batch_size(runs):
    """The batch size of a Monte Carlo run on a cluster when none is given: a
    function of the number of runs only (so the result does not depend on
    the cluster), about 64 batches, 250 to 5,000 runs each.  A batch costs
    its steps' Python overhead once for all its runs: 100,000 runs of the
    reduced vehicle on 2 workers took 15.9 s in batches of 250 and 8.1 s in
    batches of 1,000."""
    return int(min(5000, max(250, -(-int(runs) // 64))))


def batches(x0, size, seed=None):
    """Split Monte Carlo start states into batches of ``size`` runs, each with
    its own seed drawn from ``seed`` (``numpy.random.SeedSequence.spawn``):
    the results depend on ``seed`` and ``size`` only, not on where the
    batches run.  Returns ``[(x0 (m, d), seed_i), ...]``."""
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    n = x0.shape[0]
    k = max(1, -(-n // int(size)))
    seeds = np.random.SeedSequence(seed).spawn(k)
    return [(x0[i * size:(i + 1) * size], int(s.generate_state(1)[0])) for i, s in enumerate(seeds)]


def concat(trs):
    """One :class:`Trajectories` from batches (runs in batch order; time axes
    padded with nan / -1 to the longest batch; batches simulated without
    ``record`` give no trajectory arrays)."""
    if any(t.states is None for t in trs):
        return Trajectories(
            states=None, inputs=None, cells=None, outcome=[o for t in trs for o in t.outcome],
            steps=np.concatenate([t.steps for t in trs]),
            cost=np.concatenate([t.cost for t in trs]),
            bound=np.concatenate([t.bound for t in trs]), injections=list(trs[0].injections),
            measured=None, switches=(None if any(t.switches is None for t in trs) else
                                     np.concatenate([t.switches for t in trs])),
            objective=trs[0].objective)
    T = max(t.states.shape[0] for t in trs)

    def pad(a, fill, length):
        if a.shape[0] == length:
            return a
        out = np.full((length,) + a.shape[1:], fill, dtype=a.dtype)
        out[:a.shape[0]] = a
        return out

    return Trajectories(
        states=np.concatenate([pad(t.states, np.nan, T) for t in trs], axis=1),
        inputs=np.concatenate([pad(t.inputs, np.nan, T - 1) for t in trs], axis=1),
        cells=np.concatenate([pad(t.cells, -1, T) for t in trs], axis=1),
        outcome=[o for t in trs for o in t.outcome],
        steps=np.concatenate([t.steps for t in trs]), cost=np.concatenate([t.cost for t in trs]),
        bound=np.concatenate([t.bound for t in trs]), injections=list(trs[0].injections),
        measured=(None if any(t.measured is None for t in trs) else
                  np.concatenate([pad(t.measured, np.nan, T) for t in trs], axis=1)),
        switches=(None if any(t.switches is None for t in trs) else
                  np.concatenate([t.switches for t in trs])),
        objective=trs[0].objective)
