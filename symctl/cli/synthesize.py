"""``symctl synthesize``: spec -> abstraction -> optimal controller (HDF5)."""

from __future__ import annotations

import json

import click

from .. import api
from ._progress import PhaseProgress
from .main import EXIT_CODES, cli, handle_errors


@cli.command("synthesize", epilog=EXIT_CODES)
@click.argument("spec", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False),
              help="Controller file to write (HDF5); replaced atomically.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars or log lines on stderr.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@handle_errors
def synthesize_cmd(spec, output, quiet, as_json):
    """Abstract the plant of SPEC and synthesize its worst-case optimal
    reach-avoid controller, or, for a spec with objective: safety, its
    maximal permissive safety controller (every input that keeps the loop in
    the largest set from which the safe set is never left).

    SPEC is a YAML spec (docs/spec-format.md): an ODE with disturbance on a
    grid, or an explicit finite transition system.  The controller, its value
    function (or permissive input sets) and the abstraction are written to
    OUTPUT (docs/artifact-format.md).

    \b
    Examples:
      symctl synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
      symctl synthesize specs/vehicle.yaml -o artifacts/vehicle.h5 --json | jq .seconds
      symctl synthesize specs/scots/dcdc.yaml -o artifacts/dcdc.h5   # a safety game
    """
    with PhaseProgress(enabled=not quiet) as bar:
        ctrl = api.synthesize(spec, output, progress=bar)
    d = ctrl.synthesis_report
    if not quiet:
        click.echo(f"symctl: {d['spec']}: {d['cells']} cells, {d['inputs']} inputs, "
                   f"{d['transitions']} transitions, {d['winning_cells']} winning cells; "
                   f"wrote {output} in {d['seconds']['process']:.2f} s", err=True)
    if as_json:
        click.echo(json.dumps(d))
