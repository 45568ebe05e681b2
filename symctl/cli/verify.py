"""``symctl verify``: an independent check of a controller file."""

from __future__ import annotations

import json
import sys

import click

from .. import api
from ..errors import EXIT_CHECK_FAILED
from ..verification import ENGINES
from ._progress import PhaseProgress
from .main import EXIT_CODES, cli, handle_errors


@cli.command("verify", epilog=EXIT_CODES)
@click.argument("controller", type=click.Path(dir_okay=False, path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
@click.option("--engine", type=click.Choice(ENGINES), default="auto", show_default=True,
              help="How successors are enumerated: the numba kernels of symctl verify, its "
                   "plain numpy reference (slow on large files), or auto (numpy on small files, "
                   "so that numba is not loaded; the kernels otherwise).  Every engine gives the "
                   "same report.")
@handle_errors
def verify_cmd(controller, as_json, quiet, engine):
    """Check CONTROLLER with code independent of the solver: every cell with
    a symbol steers, under its input, into valid cells only (no obstacle, a
    target or a cell with a symbol, inside the domain); for a file marked
    optimal, the stored values also satisfy the Bellman equation.

    For a safety controller (objective: safety): the winning set lies in the
    safe set, every allowed input keeps its cell in the winning set and
    every input that does is allowed (invariance, exact permissive sets),
    and no other safe cell can be kept safe forever (the greatest fixpoint).

    Exits with 1 when a violation is found, listing them.

    \b
    Examples:
      symctl verify artifacts/vehicle.h5
      symctl verify artifacts/vehicle.h5 --json | jq .violation_count
      symctl verify artifacts/demo.h5 --engine numpy   # the reference enumeration
    """
    with PhaseProgress(enabled=not quiet) as bar:
        rep = api.verify(controller, progress=bar, engine=engine)
    if as_json:
        click.echo(json.dumps(rep))
    else:
        if rep.objective == "safety":
            what = "invariance, permissive sets, greatest fixpoint"
            cells = f"{rep.checked_cells} safe cells"
        else:
            what = "safety and Bellman equation" if rep.optimal_checked else "safety"
            cells = f"{rep.checked_cells} cells with a symbol"
        if rep.ok:
            click.echo(f"{controller}: OK ({what}; {cells}, {rep.checked_pairs} pairs checked)")
        else:
            click.echo(f"{controller}: {rep.violation_count} violations ({what})")
            for v in rep.violations:
                click.echo(f"  cell {v['cell']} input {v['input']}: {v['kind']}")
    if not rep.ok:
        sys.exit(EXIT_CHECK_FAILED)
