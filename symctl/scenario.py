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
  inserted into the UAV's operating controllers by Alg. 1 when it appears,
  and the new trajectory to the current target is computed (the kernels are
  loaded and the controllers' kernel arrays built before step 0, so the
  reaction is timed without them); separation, from take-off to touch-down:
  while both fly, the lower-priority UAV (and any UAV whose teammate hovers)
  waits while its next position would come closer than the separation
  threshold; a UAV never moves closer to a teammate on the ground (on its
  pad) than the pads' own distance; return to base when nothing is left;
* **mode switch** and **waypoint manager** -- the current target's controller
  steers; a target is served after hovering in it for ``hold`` steps; back at
  its base (the hover box of its own return-to-base controller) a UAV lands
  on its own pad (its start position), a straight descent in ``hold`` steps.

The plant is the kinematic UAV of the controllers' spec, with a disturbance
uniform in ``W``.  Every decision is logged as an event.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from . import warmup
from .errors import InputError
from .insertion import insert, obstacle_cells
from .mission import check_same_grid, plan, value_at
from .recognition import Monitor
from .simulation import simulate
from .solver import NO_INPUT, TARGET

#: The keys of a scenario file (``specs/mission/firefighting.yaml``) and of
#: one of its UAVs.
SCENARIO_KEYS = {"controllers", "targets", "end", "uavs", "dynamic_obstacle", "hold", "steps",
                 "seed", "observation", "kappa", "initial_plan"}
UAV_KEYS = {"name", "start", "takeoff", "base"}


def load_scenario(scenario, source=None):
    """Read and check a scenario: a YAML file, or its content as a mapping.

    Returns
    -------
    dict
        The scenario's keys (``controllers`` maps names to controller files).

    Raises
    ------
    InputError
        Unknown or missing keys, a malformed UAV (which entry, which key), a
        ``base`` that is not one of the controllers.
    """
    from collections.abc import Mapping

    from .userinput import read_yaml

    if isinstance(scenario, Mapping):
        path, sc = source or "scenario", dict(scenario)
    else:
        path = source or str(scenario)
        sc = read_yaml(scenario)
    if not isinstance(sc, dict):
        raise InputError(f"{path}: expected a mapping of scenario keys")
    unknown = set(sc) - SCENARIO_KEYS
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; expected: "
                         + ", ".join(sorted(SCENARIO_KEYS)))
    for k in ("controllers", "targets", "uavs"):
        if k not in sc:
            raise InputError(f"{path}: missing key {k!r}")
    if not isinstance(sc["controllers"], dict):
        raise InputError(f"{path}: controllers: expected a mapping name -> controller file")
    if not isinstance(sc["uavs"], list) or not 1 <= len(sc["uavs"]) <= 2:
        raise InputError(f"{path}: uavs: expected a list of one or two UAVs")
    for i, u in enumerate(sc["uavs"]):
        where = f"{path}: uavs[{i}]"
        if not isinstance(u, dict):
            raise InputError(f"{where}: expected a mapping {{name, start, takeoff, base}}")
        bad = set(u) - UAV_KEYS
        if bad:
            raise InputError(f"{where}: unknown key(s) {', '.join(sorted(map(str, bad)))}; "
                             f"expected: {', '.join(sorted(UAV_KEYS))}")
        for k in ("name", "start", "takeoff"):
            if k not in u:
                raise InputError(f"{where}: missing key {k!r}")
        try:
            start = [float(v) for v in u["start"]]
        except (TypeError, ValueError):
            start = None
        if start is None or len(start) != 3 or not all(np.isfinite(start)):
            raise InputError(f"{where}.start: expected [x, y, z] (the UAV's pad), got "
                             f"{u['start']!r}")
        if isinstance(u["takeoff"], bool) or not isinstance(u["takeoff"], int) \
                or u["takeoff"] < 0:
            raise InputError(f"{where}.takeoff: expected a step >= 0, got {u['takeoff']!r}")
        base = u.get("base", sc.get("end", "base"))
        if base not in sc["controllers"]:
            raise InputError(f"{where}.base: {base!r} is not one of the controllers "
                             f"({', '.join(map(str, sc['controllers']))})")
    return sc


@dataclass
class UAV:
    name: str
    start: np.ndarray
    takeoff: int
    priority: int
    end: str = "base"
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
    land_from: np.ndarray = None
    cost0: float = 0.0
    pristine: dict = None
    inserted: list = field(default_factory=list)
    keep_out: bool = False
    stuck: bool = False

    @property
    def pad(self):
        """The UAV's pad: it takes off from and lands on its start position."""
        return self.start

    @property
    def on_ground(self):
        return self.mode in ("ground", "landed")


def _order_cost(named, start, order):
    """Cost of visiting ``order`` from ``start`` (value functions, as
    :func:`symctl.mission.plan`)."""
    from .mission import target_point

    c, p = 0.0, np.asarray(start, dtype=np.float64)
    for t in order:
        c += value_at(named[t], p)
        p = target_point(named[t])
    return c


def _trajectory(art, spec, x, horizon=600):
    """The new nominal trajectory (no disturbance) from ``x`` to the target of
    ``art``: (T + 1, d) float64, or None when ``x`` has no control symbol."""
    c = int(art.grid.locate(np.asarray(x, dtype=np.float64)[None])[0])
    if c < 0 or art.controller.input[c] == NO_INPUT:
        return None
    tr = simulate(art, spec, np.asarray(x, dtype=np.float64)[None], steps=horizon,
                  disturbance="none")
    return tr.states[: int(tr.steps[0]) + 1, 0]


def collision_avoidance(controllers, specs, x, box, current=None):
    """The CA reaction to a new obstacle: insert ``box`` by Alg. 1 into every
    operating controller, and compute the new trajectory from ``x`` to each
    controller's target.

    Returns
    -------
    dict
        ``latency_s`` (name -> seconds of the reaction for that controller:
        insertion + trajectory), ``insertion_s`` (name -> seconds of the
        insertion alone), ``total_s`` (the whole reaction), ``insertion_total_s``,
        ``reaches`` (name -> steps of the new trajectory to the target, None
        when ``x`` lost its symbol or the trajectory does not end in the
        target), ``trajectory`` (the new trajectory to ``current``, a list of
        points, or None).
    """
    lat, ins, reach, path = {}, {}, {}, None
    t_all = time.perf_counter()
    for name, art in controllers.items():
        t0 = time.perf_counter()
        insert(art, obstacle_cells(art, [box]), "stopgap")
        t1 = time.perf_counter()
        P = _trajectory(art, specs[name], x)
        t2 = time.perf_counter()
        ins[name], lat[name] = t1 - t0, t2 - t0
        ok = P is not None and art.controller.input[
            int(art.grid.locate(P[-1][None])[0])] == TARGET
        reach[name] = int(P.shape[0] - 1) if ok else None
        if name == current and P is not None:
            path = P
    total = time.perf_counter() - t_all
    return {"latency_s": lat, "total_s": total, "insertion_s": ins,
            "insertion_total_s": float(sum(ins.values())), "reaches": reach,
            "trajectory": None if path is None else np.round(path, 6).tolist()}


def keep_out_cells(grid, point, radius):
    """Outer approximation of the open ball of ``radius`` around ``point``:
    the cells that hold a point closer than ``radius`` (a closest point at
    ``radius`` within 1e-9 cell widths does not count).  A state in any other
    cell is at least ``radius`` from ``point``.  (N,) bool."""
    c = grid.centers(np.arange(grid.size))
    h = (grid.width / 2)[:, None]
    q = np.clip(np.asarray(point, dtype=np.float64)[:, None], c - h, c + h)
    d = np.linalg.norm(q - np.asarray(point, dtype=np.float64)[:, None], axis=0)
    return d < radius - 1e-9 * float(grid.width.min())


def run_mission(named, specs, uavs, targets, end="base", hold=4, steps=600, seed=1,
                noise=0.02, drop=0.1, kappa=0.15, separation=None, dynamic=None,
                alpha=0.5, initial_plan=None, warm_up=True, on_step=None):
    """Simulate the mission.

    Parameters
    ----------
    named, specs : dict name -> Artifact / OdeSpec
        One controller per target (and per base), on one grid.
    uavs : list of dict
        ``{"name", "start": (x, y, z), "takeoff": step, "base": name}``; the
        first has the highest priority.  ``start`` is the UAV's pad: it takes
        off from there and lands there.  ``base`` (default ``end``) is the
        controller that brings it back: its target is the hover box the
        descent onto the pad starts from.
    targets : list of str
        The fires to serve.
    end : str
        The return-to-base controller of a UAV without ``base``.
    initial_plan : list of str, optional
        The pre-computed single-UAV plan both UAVs start with (the paper's
        Fig. 8a); default: the optimal single-UAV order (Held-Karp).
    dynamic : dict, optional
        ``{"step": int, "uav": name, "box": Box}``: the dynamic obstacle,
        inserted into that UAV's controllers at that step.
    warm_up : bool
        Load the insertion kernels and build the controllers' kernel arrays
        before step 0 (:func:`symctl.warmup.prepare`; one event per UAV says
        how long).
    on_step : callable, optional
        ``on_step(step)`` at the start of every step.

    Returns
    -------
    dict with ``events`` (list of dicts), ``flown`` (name -> (T, 3)),
    ``predicted`` (list of dicts), ``summary``.
    """
    check_same_grid(named)
    ends = [str(u.get("base", end)) for u in uavs]
    for t in list(targets) + ends:
        if t not in named:
            raise InputError(f"unknown target {t!r}; controllers: {', '.join(named)}")
    rng = np.random.default_rng(seed)
    sep = kappa if separation is None else separation
    grid = named[ends[0]].grid
    spec0 = specs[ends[0]]
    w = np.asarray(spec0.disturbance, dtype=np.float64)
    tau = spec0.tau
    events, predicted = [], []
    boxes = {}
    for t in named:
        cells = np.flatnonzero(named[t].target & ~named[t].obstacle)
        if cells.size == 0:
            continue
        ctr = grid.centers(cells)
        boxes[t] = (ctr.min(axis=1) - grid.width / 2, ctr.max(axis=1) + grid.width / 2)

    def log(step, uav, comp, event, **kw):
        events.append({"step": step, "uav": uav, "component": comp, "event": event, **kw})

    team = []
    for k, u in enumerate(uavs):
        a = UAV(name=u["name"], start=np.asarray(u["start"], float), takeoff=int(u["takeoff"]),
                priority=k, end=ends[k])
        a.pristine = {t: copy.deepcopy(named[t]) for t in dict.fromkeys(list(targets) + [a.end])}
        a.x = a.start.copy()
        if initial_plan:
            a.plan = [t for t in initial_plan if t not in ends] + [a.end]
            a.cost0 = _order_cost(named, a.x, a.plan)
        else:
            single = plan(a.controllers, a.x, list(targets), a.end)
            a.plan, a.cost0 = list(single.order), single.cost
        team.append(a)
    if warm_up:
        # an on-board stack loads everything an emergency needs before take-off
        for a in team:
            tk, ta = warmup.prepare(a.pristine.values())
            log(0, a.name, "EM", "warm-up", kernels_s=tk, controllers_s=ta, total_s=tk + ta)
    for a in team:
        a.controllers = copy.deepcopy(a.pristine)
    for a in team:
        mate = team[1 - a.priority] if len(team) == 2 else None
        # the teammate's candidate targets: the fires and its own base
        cand = {t: a.controllers[t] for t in targets}
        if mate is not None:
            cand[mate.end] = a.controllers.get(mate.end) or copy.deepcopy(named[mate.end])
        a.monitor = Monitor(cand, specs, kappa=kappa)
        log(0, a.name, "MP", "initial plan", plan=a.plan, cost=a.cost0)
    pads = (float(np.linalg.norm(team[0].pad - team[1].pad)) if len(team) == 2 else np.inf)
    keepout = {a.name: keep_out_cells(grid, a.pad, pads) for a in team} if len(team) == 2 else {}

    def set_controllers(a, ctrls):
        a.controllers = ctrls
        for t in a.monitor.named:
            if t in ctrls:
                a.monitor.named[t] = ctrls[t]
    e0 = team[0].end
    single_plan = ([t for t in initial_plan if t not in ends] + [e0] if initial_plan
                   else plan(named, team[0].start, list(targets), e0).order)
    single_cost = _order_cost(named, team[0].start, single_plan)
    sep_air, sep_ground = np.inf, np.inf

    for step in range(steps):
        if on_step is not None:
            on_step(step)
        # -- emergency monitor: a teammate on the ground is an obstacle (the
        # cells closer to its pad than the pads' distance), inserted by Alg. 1
        # while this UAV flies; removed (the controllers rebuilt without it)
        # when the teammate takes off
        for a in team:
            mate = team[1 - a.priority] if len(team) == 2 else None
            if mate is None:
                continue
            if not a.keep_out and mate.on_ground and a.mode != "landed":
                t0 = time.perf_counter()
                for art in a.controllers.values():
                    insert(art, keepout[mate.name], "stopgap")
                a.keep_out = True
                log(step, a.name, "EM", "keep-out inserted", of=mate.name,
                    cells=int(keepout[mate.name].sum()), latency_s=time.perf_counter() - t0)
            elif a.keep_out and not mate.on_ground:
                t0 = time.perf_counter()
                ctrls = copy.deepcopy(a.pristine)
                for mask in a.inserted:
                    for art in ctrls.values():
                        insert(art, mask, "stopgap")
                set_controllers(a, ctrls)
                a.keep_out = False
                log(step, a.name, "EM", "keep-out removed", of=mate.name,
                    latency_s=time.perf_counter() - t0)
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
                current = a.plan[0] if a.plan else a.end
                a.inserted.append(obstacle_cells(a.controllers[current], [dynamic["box"]]))
                ca = collision_avoidance(a.controllers, specs, a.x, dynamic["box"], current)
                log(step, a.name, "CA", "obstacle inserted", target=current, **ca)
        # -- mission replanning, waypoints, mode switch, plant
        for a in team:
            mate = team[1 - a.priority] if len(team) == 2 else None
            if a.mode == "ground":
                first = a.plan[0] if a.plan else a.end
                c = int(grid.locate(a.x[None])[0])
                if step >= a.takeoff and c >= 0 and \
                        a.controllers[first].controller.input[c] != NO_INPUT:
                    a.mode = "mission"
                    log(step, a.name, "MS", "take off", target=first)
                else:
                    if step >= a.takeoff and not a.stuck:
                        # the pad's cell is in the keep-out of the teammate
                        # on the ground: wait for it to take off
                        log(step, a.name, "EM", "take-off held", reason="no control symbol")
                        a.stuck = True
                    a.flown.append(a.x.copy())
                    continue
                a.stuck = False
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
                if set(keep) == set(t for t in a.plan if t != a.end):
                    new = a.plan
                else:
                    new = plan(a.controllers, a.x, keep, a.end).order if keep else [a.end]
                if new != a.plan:
                    for t in skip - a.skipped:
                        log(step, a.name, "MP", "skip", target=t)
                    log(step, a.name, "MP", "replan", plan=new)
                    a.plan = new
                a.skipped = skip
                if a.plan == [a.end] and a.mode != "return":
                    a.mode = "return"
                    log(step, a.name, "EM", "return to base")
            target = a.plan[0]
            art = a.controllers[target]
            c = int(grid.locate(a.x[None])[0])
            if c < 0:
                raise InputError(f"{a.name} left the domain at step {step}")
            inp = art.controller.input[c]
            if a.hold_left > 0 or inp == TARGET:
                # waypoint manager: hover in the target (water release), or
                # at the base the touch-down on the pad
                if a.hold_left == 0:
                    a.hold_left = hold
                    log(step, a.name, "WP", "arrived", target=target)
                    if target == a.end:
                        a.land_from = a.x.copy()
                a.hold_left -= 1
                u = np.zeros(3)
                if target == a.end:
                    # the descent: a straight line to the pad, flown by the
                    # autopilot's position control
                    a.x = a.pad + (a.land_from - a.pad) * (a.hold_left / hold)
                    if a.hold_left == 0:
                        a.x = a.pad.copy()
                        a.mode = "landed"
                        log(step, a.name, "WP", "landed", at=a.x.tolist())
                    a.flown.append(a.x.copy())
                    continue
                if a.hold_left == 0:
                    a.served.add(target)
                    a.plan = a.plan[1:] or [a.end]
                    log(step, a.name, "WP", "served", target=target)
            elif inp == NO_INPUT:
                # the cell lost its symbol (an insertion): hover until it
                # gets one back (a teammate's keep-out is removed at its take-off)
                if not a.stuck:
                    log(step, a.name, "EM", "hover: no control symbol", target=target)
                    a.stuck = True
                u = np.zeros(3)
            else:
                a.stuck = False
                u = art.abstraction.inputs[inp]
                j = art.grid.unravel([c])
                cc = int((j[:, 0] * art.abstraction.cost_stride).sum())
                a.cost += float(art.abstraction.cost[cc, inp])
                nxt = a.x + tau * u
                # separation in the air: wait while the next position would
                # come too close to the teammate -- the lower-priority UAV
                # waits, and so does any UAV whose teammate is hovering
                # (releasing water, landing).  (From a teammate on the ground
                # the keep-out inserted into the controllers keeps it away.)
                if mate is not None and not mate.on_ground and a.estimate is not None:
                    lo_t, hi_t = boxes[target]
                    mate_there = bool(np.all(a.estimate >= lo_t - sep)
                                      and np.all(a.estimate <= hi_t + sep))
                    close = np.linalg.norm(nxt - a.estimate) < sep + 2 * noise + 0.08
                    if close and (a.priority > 0 or mate.hold_left > 0 or mate_there):
                        u = np.zeros(3)
                        log(step, a.name, "EM", "hold for separation")
            a.x = a.x + tau * (u + rng.uniform(-1, 1, 3) * w)
            a.flown.append(a.x.copy())
        if len(team) == 2:
            d = float(np.linalg.norm(team[0].x - team[1].x))
            if team[0].on_ground or team[1].on_ground:
                sep_ground = min(sep_ground, d)
            else:
                sep_air = min(sep_air, d)
        if all(a.mode == "landed" for a in team):
            break
    flown = {a.name: np.array(a.flown) for a in team}
    served = set().union(*(a.served for a in team))

    def fin(v):
        return None if not np.isfinite(v) else v

    summary = {
        "steps": step + 1,
        "served": sorted(served),
        "all_served": served >= set(targets),
        "landed": {a.name: a.mode == "landed" for a in team},
        "on_own_pad": {a.name: bool(a.mode == "landed" and np.allclose(a.x, a.pad))
                       for a in team},
        "separation": {"kappa": kappa, "pads": fin(pads), "min_airborne": fin(sep_air),
                       "min_with_one_on_ground": fin(sep_ground)},
        "cost": {a.name: a.cost for a in team},
        "total_cost": sum(a.cost for a in team),
        "single_uav_plan": single_plan,
        "single_uav_plan_cost": single_cost,
    }
    return {"events": events, "flown": flown, "predicted": predicted, "summary": summary}
