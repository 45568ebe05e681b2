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
    return sc


@cli.command("mission-run", epilog=EXIT_CODES)
@click.argument("scenario", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False),
              help="Directory for events.jsonl, flown-<UAV>.csv, predicted.json, summary.json.")
@click.option("-q", "--quiet", is_flag=True, help="Only the final summary line on stdout.")
@handle_errors
def mission_run_cmd(scenario, out_dir, quiet):
    """Run the two-UAV firefighting SCENARIO (YAML, e.g.
    specs/mission/firefighting.yaml): each UAV with its own runtime-assurance
    stack (input manager, plan recognition of the teammate, mission
    replanning, emergency monitor with collision avoidance by obstacle
    insertion, mode switch, waypoint manager), without communication.

    Prints the event log as JSON Lines (step, uav, component, event, ...)
    and a final summary line.

    \b
    Examples:
      make uav-controllers
      symctl mission-run specs/mission/firefighting.yaml -o artifacts/mission -q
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
                      dynamic=dyn, initial_plan=sc.get("initial_plan"))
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
