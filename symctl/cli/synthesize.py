"""``symctl synthesize``: spec -> abstraction -> optimal controller (HDF5)."""

from __future__ import annotations

import json
import os
import time

import click

from .. import artifact
from ..errors import InputError
from ..spec import load_spec
from ..synthesis import synthesize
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
    t0 = time.perf_counter()
    s = load_spec(spec)
    out_dir = os.path.dirname(os.path.abspath(output))
    if not os.path.isdir(out_dir):
        raise InputError(f"output directory {out_dir} does not exist")
    with PhaseProgress(enabled=not quiet) as bar:
        art, rep = synthesize(s, progress=bar)
    t1 = time.perf_counter()
    artifact.save(output, art)
    rep.seconds["write"] = time.perf_counter() - t1
    rep.seconds["process"] = time.perf_counter() - t0
    if not quiet:
        click.echo(f"symctl: {s.name}: {rep.cells} cells, {rep.inputs} inputs, "
                   f"{rep.transitions} transitions, {rep.winning_cells} winning cells; "
                   f"wrote {output} in {rep.seconds['process']:.2f} s", err=True)
    if as_json:
        d = rep.as_dict()
        d.update(spec=s.name, output=output)
        click.echo(json.dumps(d))
