"""``symctl mission-run``: the two-UAV firefighting scenario of Section V."""

from __future__ import annotations

import json
import os

import click
import numpy as np
from .. import artifact
from ..errors import InputError
from ..scenario import run_mission
from ..spec import load_spec, parse_boxes
from .boxes import read_yaml
from .main import EXIT_CODES, cli, handle_errors

_KEYS = {"controllers", "targets", "end", "uavs", "dynamic_obstacle", "hold", "steps", "seed",
         "observation", "kappa", "initial_plan"}
_UAV_KEYS = {"name", "start", "takeoff", "base"}


def load_scenario(path):
    sc = read_yaml(path)
    if not isinstance(sc, dict):
        raise InputError(f"{path}: expected a mapping of scenario keys")
    unknown = set(sc) - _KEYS
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; expected: "
                         + ", ".join(sorted(_KEYS)))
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
        bad = set(u) - _UAV_KEYS
        if bad:
            raise InputError(f"{where}: unknown key(s) {', '.join(sorted(map(str, bad)))}; "
                             f"expected: {', '.join(sorted(_UAV_KEYS))}")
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


@cli.command("mission-run", epilog=EXIT_CODES)
@click.argument("scenario", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False),
              help="Directory for events.jsonl, flown-<UAV>.csv, predicted.json, summary.json.")
@click.option("-q", "--quiet", is_flag=True, help="Only the final summary line on stdout.")
@click.option("--no-warm-up", "no_warm_up", is_flag=True,
              help="Do not load the kernels before step 0 (the first insertion pays for it; to "
                   "measure what the warm-up saves).")
@handle_errors
def mission_run_cmd(scenario, out_dir, quiet, no_warm_up):
    """Run the two-UAV firefighting SCENARIO (YAML, e.g.
    specs/mission/firefighting.yaml): each UAV with its own runtime-assurance
    stack (input manager, plan recognition of the teammate, mission
    replanning, emergency monitor with collision avoidance by obstacle
    insertion, mode switch, waypoint manager), without communication.

    Before step 0 each UAV loads the insertion kernels and builds its
    controllers' kernel arrays (event "warm-up", with its duration), so the
    collision avoidance at the dynamic obstacle is timed without them: its
    CA event gives latency_s per controller (insertion + new trajectory to
    the target), insertion_s per controller and total_s.  Each UAV lands on
    its own pad (its start); the separation monitor keeps kappa between
    flying UAVs and the pads' distance to a UAV on the ground.

    Prints the event log as JSON Lines (step, uav, component, event, ...)
    and a final summary line.

    \b
    Examples:
      make uav-controllers
      symctl mission-run specs/mission/firefighting.yaml -o artifacts/mission -q
      symctl mission-run specs/mission/firefighting.yaml | jq -c 'select(.component == "CA")
        | {total_s, latency_s}'
    """
    sc = load_scenario(scenario)
    named = {}
    for name, p in sc["controllers"].items():
        if not os.path.exists(p):
            raise InputError(f"{scenario}: controllers.{name}: {p} does not exist "
                             "(run `make uav-controllers`)")
        named[name] = artifact.load(p)
    specs = {n: load_spec(a.spec_text, source=f"{n} (embedded spec)") for n, a in named.items()}
    first = next(iter(named.values()))
    dyn = None
    if sc.get("dynamic_obstacle"):
        d = sc["dynamic_obstacle"]
        try:
            (box,) = parse_boxes(d["box"], first.state_names, key="dynamic_obstacle.box",
                                 source=scenario)
            dyn = {"step": int(d["step"]), "uav": str(d["uav"]), "box": box}
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{scenario}: dynamic_obstacle needs step, uav and box") from None
    obs = sc.get("observation") or {}
    res = run_mission(named, specs, sc["uavs"], list(sc["targets"]), sc.get("end", "base"),
                      hold=int(sc.get("hold", 4)), steps=int(sc.get("steps", 600)),
                      seed=int(sc.get("seed", 1)), noise=float(obs.get("noise", 0.02)),
                      drop=float(obs.get("drop", 0.1)), kappa=float(sc.get("kappa", 0.15)),
                      dynamic=dyn, initial_plan=sc.get("initial_plan"),
                      warm_up=not no_warm_up)
    if not quiet:
        for e in res["events"]:
            click.echo(json.dumps(e))
    click.echo(json.dumps(dict(res["summary"], final=True)))
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        with open(os.path.join(out_dir, "events.jsonl"), "w") as f:
            for e in res["events"]:
                f.write(json.dumps(e) + "\n")
        for name, X in res["flown"].items():
            np.savetxt(os.path.join(out_dir, f"flown-{name}.csv"), X, delimiter=",",
                       header="x,y,z", comments="", fmt="%.6g")
        with open(os.path.join(out_dir, "predicted.json"), "w") as f:
            json.dump(res["predicted"], f)
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(res["summary"], f, indent=2)
