"""``symctl mission-run``: the two-UAV firefighting scenario of Section V."""

from __future__ import annotations

import json

import click

from .. import api
from .main import EXIT_CODES, cli, handle_errors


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
    run = api.run_mission(scenario, out_dir, warm_up=not no_warm_up)
    if not quiet:
        for e in run.events:
            click.echo(json.dumps(e))
    click.echo(json.dumps(run.report))
