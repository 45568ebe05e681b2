"""``symctl mission-plan``: the order of the remaining targets of a mission."""

from __future__ import annotations

import json

import click

from .. import api
from ..errors import InputError
from ..userinput import parse_state
from .main import EXIT_CODES, cli, handle_errors


def parse_named(items, what="--controller"):
    """``NAME=FILE`` options -> {name: Controller}, in order."""
    named = {}
    for it in items:
        name, sep, path = it.partition("=")
        if not sep or not name or not path:
            raise InputError(f"{what} {it!r}: expected NAME=FILE.h5")
        if name in named:
            raise InputError(f"{what}: name {name!r} given twice")
        named[name] = api.open_controller(path)
    return named


@cli.command("mission-plan", epilog=EXIT_CODES)
@click.option("--controller", "controllers", multiple=True, required=True, metavar="NAME=FILE",
              help="A target's controller (repeat for every target, e.g. A1=artifacts/uav-a1.h5).")
@click.option("--position", required=True, metavar="X,Y,Z", help="Current position.")
@click.option("--remaining", required=True, metavar="A1,A3,...",
              help="Targets still to visit (comma separated names).")
@click.option("--end", metavar="NAME", help="Target to finish at (e.g. base).")
@click.option("--json", "as_json", is_flag=True, help="Print the plan as JSON.")
@handle_errors
def mission_plan_cmd(controllers, position, remaining, end, as_json):
    """The order of the remaining targets that minimizes the sum of costs,
    exact (Held-Karp) for up to 12 targets.  The cost from a point to a
    target is that target's value function at the point; from target A to
    target B, B's value at the centroid of A's target cells.

    \b
    Examples:
      symctl mission-plan --controller A1=uav-a1.h5 --controller A2=uav-a2.h5 \\
          --controller base=uav-base.h5 --position 0,0,0.05 --remaining A1,A2 --end base
    """
    named = parse_named(controllers)
    names = [r.strip() for r in remaining.split(",") if r.strip()]
    first = next(iter(named.values()))
    p = api.plan_mission(named, parse_state(position, list(first.state_names), "--position"),
                         names, end)
    if as_json:
        click.echo(json.dumps(p))
    else:
        click.echo(" -> ".join(["position"] + p.order) + f"   (total cost {p.cost:.6g})")
