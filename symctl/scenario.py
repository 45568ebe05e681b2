"""The two-UAV firefighting mission of Section V with decentralized runtime
assurance (Fig. 6 of the paper), without communication.

Each UAV runs its own stack every sampling period:

* **input manager** -- the teammate's position arrives with noise and
  dropouts; a gap is filled by extrapolating the last two estimates, and the
  estimate is smoothed exponentially;
* **plan recognition monitor** -- one :class:`~symctl.recognition.Monitor`
  over the K target controllers infers the teammate's current target;
* **mission replanning** -- the targets not yet surely served (by itself, or
  by the teammate seen hovering in them) are ordered by Held-Karp
  (:func:`symctl.mission.plan`), skipping a target the teammate is inferred
  to head for when the teammate reaches it cheaper (value functions);
* **emergency monitor** -- collision avoidance: the dynamic obstacle is
  inserted into the UAV's operating controllers by Alg. 1 when it appears;
  separation: the lower-priority UAV hovers while the teammate is closer than
  the separation threshold; return to base when nothing is left;
* **mode switch** and **waypoint manager** -- the current target's controller
  steers; a target is served after hovering in it for ``hold`` steps.

The plant is the kinematic UAV of the controllers' spec, with a disturbance
uniform in ``W``.  Every decision is logged as an event.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .insertion import insert, obstacle_cells
from .mission import check_same_grid, plan, value_at
from .recognition import Monitor
from .solver import NO_INPUT, TARGET


@dataclass
class UAV:
    name: str
    start: np.ndarray
    takeoff: int
    priority: int
    controllers: dict = None
    x: np.ndarray = None
    mode: str = "ground"
    plan: list = field(default_factory=list)
    served: set = field(default_factory=set)
    hold_left: int = 0
    cost: float = 0.0
    flown: list = field(default_factory=list)
    estimate: np.ndarray = None
    prev_estimate: np.ndarray = None
    monitor: Monitor = None
    teammate_served: set = field(default_factory=set)
    teammate_hover: dict = field(default_factory=dict)
    skipped: set = field(default_factory=set)


def _order_cost(named, start, order):
    """Cost of visiting ``order`` from ``start`` (value functions, as
    :func:`symctl.mission.plan`)."""
    from .mission import target_point

    c, p = 0.0, np.asarray(start, dtype=np.float64)
    for t in order:
        c += value_at(named[t], p)
        p = target_point(named[t])
    return c


def run_mission(named, specs, uavs, targets, end="base", hold=4, steps=600, seed=1,
                noise=0.02, drop=0.1, kappa=0.15, separation=None, dynamic=None,
                alpha=0.5, initial_plan=None):
    """Simulate the mission.

    Parameters
    ----------
    named, specs : dict name -> Artifact / OdeSpec
        One controller per target (and ``end``), on one grid.
    uavs : list of dict
        ``{"name", "start": (x, y, z), "takeoff": step}``; the first has the
        highest priority.
    targets : list of str
        The fires to serve.
    initial_plan : list of str, optional
        The pre-computed single-UAV plan both UAVs start with (the paper's
        Fig. 8a); default: the optimal single-UAV order (Held-Karp).
    dynamic : dict, optional
        ``{"step": int, "uav": name, "box": Box}``: the dynamic obstacle,
        inserted into that UAV's controllers at that step.

    Returns
    -------
    dict with ``events`` (list of dicts), ``flown`` (name -> (T, 3)),
    ``predicted`` (list of dicts), ``summary``.
    """
    check_same_grid(named)
    for t in list(targets) + [end]:
        if t not in named:
            raise InputError(f"unknown target {t!r}; controllers: {', '.join(named)}")
    rng = np.random.default_rng(seed)
    sep = kappa if separation is None else separation
    grid = named[end].grid
    spec0 = specs[end]
    w = np.asarray(spec0.disturbance, dtype=np.float64)
    tau = spec0.tau
    events, predicted = [], []
    boxes = {}
    for t in list(targets) + [end]:
        cells = np.flatnonzero(named[t].target & ~named[t].obstacle)
        ctr = grid.centers(cells)
        boxes[t] = (ctr.min(axis=1) - grid.width / 2, ctr.max(axis=1) + grid.width / 2)

    def log(step, uav, comp, event, **kw):
        events.append({"step": step, "uav": uav, "component": comp, "event": event, **kw})

    team = []
    for k, u in enumerate(uavs):
        a = UAV(name=u["name"], start=np.asarray(u["start"], float), takeoff=int(u["takeoff"]),
                priority=k)
        a.controllers = {t: copy.deepcopy(named[t]) for t in named}
        a.x = a.start.copy()
        if initial_plan:
            a.plan = list(initial_plan) + ([end] if initial_plan[-1] != end else [])
            cost = _order_cost(named, a.x, a.plan)
        else:
            single = plan(a.controllers, a.x, list(targets), end)
            a.plan, cost = list(single.order), single.cost
        a.monitor = Monitor({t: a.controllers[t] for t in named}, specs, kappa=kappa)
        log(0, a.name, "MP", "initial plan", plan=a.plan, cost=cost)
        team.append(a)
    single_plan = (list(initial_plan) + ([end] if initial_plan[-1] != end else [])
                   if initial_plan else plan(named, team[0].start, list(targets), end).order)
    single_cost = _order_cost(named, team[0].start, single_plan)

    for step in range(steps):
        # -- observations through the input manager
        for a in team:
            mate = team[1 - a.priority] if len(team) == 2 else None
            if mate is None:
                continue
            raw = None
            if rng.random() < drop or mate.mode == "ground" and step == 0:
                if a.estimate is not None and a.prev_estimate is not None:
                    obs = 2 * a.estimate - a.prev_estimate  # extrapolate the gap
                else:
                    obs = None
            else:
                obs = raw = mate.x + rng.uniform(-noise, noise, 3)
            if obs is not None:
                est = obs if a.estimate is None else alpha * obs + (1 - alpha) * a.estimate
                a.prev_estimate, a.estimate = a.estimate, est
            # -- plan recognition monitor (only while the teammate flies)
            if mate.mode in ("mission", "return", "hold") and a.estimate is not None:
                r = a.monitor.observe(step, a.estimate)
                if r["restarted"]:
                    log(step, a.name, "PR", "start recognition", of=mate.name)
                    predicted.append({"step": step, "uav": a.name, "of": mate.name,
                                      "paths": {n: p.tolist() for n, p in
                                                a.monitor.paths().items()}})
                if r.get("changed") and r["inferred"] is not None:
                    log(step, a.name, "PR", "inferred", of=mate.name, target=r["inferred"])
                # a target the teammate hovers in (raw observations inside the
                # target's box, widened by the noise) is served by it
                for t in targets:
                    if t in a.teammate_served:
                        continue
                    lo, hi = boxes[t]
                    if raw is not None and np.all(raw >= lo - noise) and np.all(raw <= hi + noise):
                        a.teammate_hover[t] = a.teammate_hover.get(t, 0) + 1
                        if a.teammate_hover[t] >= max(2, hold // 2):
                            a.teammate_served.add(t)
                            log(step, a.name, "PR", "teammate served", of=mate.name, target=t)
                    elif raw is not None:
                        a.teammate_hover[t] = 0
        # -- emergency monitor: the dynamic obstacle
        if dynamic is not None and step == dynamic["step"]:
            for a in team:
                if a.name != dynamic["uav"]:
                    continue
                t0 = time.perf_counter()
                for art in a.controllers.values():
                    insert(art, obstacle_cells(art, [dynamic["box"]]), "stopgap")
                lat = time.perf_counter() - t0
                log(step, a.name, "CA", "obstacle inserted", latency_s=lat)
        # -- mission replanning, waypoints, mode switch, plant
        for a in team:
            mate = team[1 - a.priority] if len(team) == 2 else None
            if a.mode == "ground":
                if step >= a.takeoff:
                    a.mode = "mission"
                    log(step, a.name, "MS", "take off", target=a.plan[0] if a.plan else end)
                else:
                    a.flown.append(a.x.copy())
                    continue
            if a.mode == "landed":
                a.flown.append(a.x.copy())
                continue
            if a.mode in ("mission", "return") and a.hold_left == 0:
                remaining = [t for t in targets if t not in a.served
                             and t not in a.teammate_served]
                inferred = a.monitor.inferred if mate is not None else None
                skip = set()
                if inferred in remaining and mate is not None and a.estimate is not None:
                    mine = value_at(a.controllers[inferred], a.x)
                    theirs = value_at(named[inferred], a.estimate)
                    if theirs < mine:
                        skip.add(inferred)
                keep = [t for t in remaining if t not in skip]
                # replan only when the set of targets to serve changed: until
                # then the UAV follows its (initially the pre-computed) plan
                if set(keep) == set(t for t in a.plan if t != end):
                    new = a.plan
                else:
                    new = plan(a.controllers, a.x, keep, end).order if keep else [end]
                if new != a.plan:
                    for t in skip - a.skipped:
                        log(step, a.name, "MP", "skip", target=t)
                    log(step, a.name, "MP", "replan", plan=new)
                    a.plan = new
                a.skipped = skip
                if a.plan == [end] and a.mode != "return":
                    a.mode = "return"
                    log(step, a.name, "EM", "return to base")
            target = a.plan[0]
            art = a.controllers[target]
            c = int(grid.locate(a.x[None])[0])
            if c < 0:
                raise InputError(f"{a.name} left the domain at step {step}")
            inp = art.controller.input[c]
            if a.hold_left > 0 or inp == TARGET:
                # waypoint manager: hover in the target (water release)
                if a.hold_left == 0:
                    a.hold_left = hold
                    log(step, a.name, "WP", "arrived", target=target)
                a.hold_left -= 1
                u = np.zeros(3)
                if a.hold_left == 0:
                    if target == end:
                        a.mode = "landed"
                        log(step, a.name, "WP", "landed")
                    else:
                        a.served.add(target)
                        a.plan = a.plan[1:] or [end]
                        log(step, a.name, "WP", "served", target=target)
            elif inp == NO_INPUT:
                raise InputError(f"{a.name}: no control symbol at step {step} for {target}")
            else:
                u = art.abstraction.inputs[inp]
                j = art.grid.unravel([c])
                cc = int((j[:, 0] * art.abstraction.cost_stride).sum())
                a.cost += float(art.abstraction.cost[cc, inp])
                # separation: wait while the next position would come too close
                # to the teammate -- the lower-priority UAV waits, and so does
                # any UAV whose teammate is hovering (releasing water, landing)
                if mate is not None and mate.mode not in ("landed", "ground") \
                        and a.estimate is not None:
                    lo_t, hi_t = boxes[target]
                    mate_there = bool(np.all(a.estimate >= lo_t - sep)
                                      and np.all(a.estimate <= hi_t + sep))
                    nxt = a.x + tau * u
                    close = np.linalg.norm(nxt - a.estimate) < sep + 2 * noise + 0.08
                    if close and (a.priority > 0 or mate.hold_left > 0 or mate_there):
                        u = np.zeros(3)
                        log(step, a.name, "EM", "hold for separation")
            a.x = a.x + tau * (u + rng.uniform(-1, 1, 3) * w)
            a.flown.append(a.x.copy())
        if all(a.mode == "landed" for a in team):
            break
    flown = {a.name: np.array(a.flown) for a in team}
    served = set().union(*(a.served for a in team))
    summary = {
        "steps": step + 1,
        "served": sorted(served),
        "all_served": served >= set(targets),
        "landed": {a.name: a.mode == "landed" for a in team},
        "cost": {a.name: a.cost for a in team},
        "total_cost": sum(a.cost for a in team),
        "single_uav_plan": single_plan,
        "single_uav_plan_cost": single_cost,
    }
    return {"events": events, "flown": flown, "predicted": predicted, "summary": summary}
