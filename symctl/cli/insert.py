"""``symctl insert-obstacle``: patch an operating controller in place."""

from __future__ import annotations

import json

import click

from .. import api
from ..errors import InputError
from ..insertion import MODES
from ..userinput import BoxText
from .boxes import BOX_HELP
from .main import EXIT_CODES, cli, handle_errors


@cli.command("insert-obstacle", epilog=EXIT_CODES)
@click.argument("controller", type=click.Path(dir_okay=False, path_type=str))
@click.option("--box", "boxes", multiple=True, metavar="BOX", help=BOX_HELP)
@click.option("--boxes", "box_file", type=click.Path(dir_okay=False, path_type=str),
              help="YAML file with a list of boxes (as a spec's `obstacles`).")
@click.option("--state", "states", multiple=True, metavar="STATE",
              help="A state of a finite system to forbid (repeatable).")
@click.option("--mode", type=click.Choice(MODES), default="stopgap", show_default=True,
              help="stopgap: Alg. 1 of the paper (safety only; local, fast); optimal: exact "
                   "repair, equal to a full re-synthesis.")
@click.option("--evaluate", is_flag=True,
              help="stopgap: re-evaluate the values as the worst-case cost of the patched closed "
                   "loop (slower); by default they stay a lower bound of the new optimum.")
@click.option("--dry-run", is_flag=True, help="Compute and report, do not write the file.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="No summary line on stderr.")
@click.option("--lock-timeout", type=float, default=30.0, show_default=True,
              help="Seconds to wait for another writer of the same file.")
@handle_errors
def insert_cmd(controller, boxes, box_file, states, mode, evaluate, dry_run, as_json, quiet,
               lock_timeout):
    """Insert a new state obstacle into the controller CONTROLLER and patch
    the file in place.

    The file is replaced atomically (old or new controller, never a mix, even
    if the process is killed) under an exclusive lock; every insertion is
    recorded in it (`symctl info` lists them).

    Into a safety controller (objective: safety) both modes do the same:
    Alg. 1 shrinks the winning set to the greatest invariant set without the
    obstacle and every cell keeps exactly the inputs that stay in it, which
    is what a re-synthesis gives.

    \b
    Examples:
      symctl insert-obstacle artifacts/vehicle.h5 --box 'x1=20:40,x2=0:4'
      symctl insert-obstacle artifacts/vehicle.h5 --box '20:40,0:8,R,12:18' --mode optimal --json
      symctl insert-obstacle artifacts/fig3.h5 --state 6
    """
    if not (boxes or box_file or states):
        raise InputError("no obstacle given: use --box, --boxes FILE or --state")
    d = api.insert_obstacle(controller, [BoxText(b, "--box") for b in boxes] or None,
                            states=states, boxes_file=box_file, mode=mode, evaluate=evaluate,
                            dry_run=dry_run, lock_timeout=lock_timeout)
    if as_json:
        click.echo(json.dumps(d))
    elif not quiet and d["objective"] == "safety":
        click.echo(f"symctl: {controller}: {mode} (safety controller: the greatest fixpoint, "
                   f"the same in both modes): {d['obstacle_cells']} obstacle cells, "
                   f"{d['lost_symbol']} cells left the winning set, {d['pairs_removed']} "
                   f"(cell, input) pairs no longer allowed"
                   f"{' (dry run, file unchanged)' if dry_run else ''}; "
                   f"{1000 * d['seconds']['total']:.1f} ms", err=True)
    elif not quiet:
        click.echo(f"symctl: {controller}: {mode}: {d['obstacle_cells']} obstacle cells, "
                   f"{d['newly_forbidden']} newly forbidden, {d['switched']} switched input, "
                   f"{d['lost_symbol']} lost their symbol"
                   f"{' (dry run, file unchanged)' if dry_run else ''}; "
                   f"{1000 * d['seconds']['total']:.1f} ms", err=True)
