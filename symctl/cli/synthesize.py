"""``symctl synthesize``: spec -> abstraction -> optimal controller (HDF5)."""

from __future__ import annotations

import json

import click

from .. import api
from ._progress import PhaseProgress
from .main import EXIT_CODES, cli, handle_errors


@cli.command("synthesize", epilog=EXIT_CODES)
@click.argument("specs", nargs=-1, required=True, metavar="SPEC...",
                type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "output", required=True, type=click.Path(path_type=str),
              help="Controller file to write (HDF5; replaced atomically); with several "
                   "SPECs (or ending in /) a directory: DIR/<spec file stem>.h5 each (a.yaml -> DIR/a.h5).")
@click.option("--workers", type=click.IntRange(1), metavar="N",
              help="Run on a local Dask cluster of N worker processes (docs/distributed.md).")
@click.option("--scheduler", metavar="ADDRESS|FILE",
              help="Run on the Dask cluster of this scheduler (tcp://host:8786, or a "
                   "scheduler file of `dask scheduler --scheduler-file`).")
@click.option("--blocks", type=click.IntRange(1), metavar="B",
              help="Cut the grid into B blocks solved in rounds (default with --workers/"
                   "--scheduler and one SPEC: one block per worker; without them the blocks "
                   "run one after another in this process).")
@click.option("--cut", metavar="DIMS",
              help="The state dimensions to cut, e.g. x3,x4 or x3:2,x4:4 (pieces) or x4=13 "
                   "(at these values, x4=9/13 for two cuts); pieces for every named state "
                   "set the block count (--blocks must agree); default: chosen by the "
                   "heuristic of docs/distributed.md.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars or log lines on stderr.")
@click.option("--json", "as_json", is_flag=True,
              help="Print a JSON summary on stdout (one line per SPEC).")
@handle_errors
def synthesize_cmd(specs, output, workers, scheduler, blocks, cut, quiet, as_json):
    """Abstract the plant of each SPEC and synthesize its worst-case optimal
    reach-avoid controller, or, for a spec with objective: safety, its
    maximal permissive safety controller (every input that keeps the loop in
    the largest set from which the safe set is never left).

    SPEC is a YAML spec (docs/spec-format.md): an ODE with disturbance on a
    grid, or an explicit finite transition system.  The controller, its value
    function (or permissive input sets) and the abstraction are written to
    OUTPUT (docs/artifact-format.md).

    With --workers or --scheduler the work runs on a Dask cluster
    (docs/distributed.md): one SPEC is cut into blocks, each worker builds
    and solves its blocks, and the rounds exchange boundary values until no
    value changes; the controller equals the in-process one cell by cell.
    Several SPECs run as one task each (or one after another in blocks,
    with --blocks).  Safety games are cut into blocks too (the same
    permissive controller, bit for bit).

    \b
    Examples:
      symctl synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
      symctl synthesize specs/vehicle.yaml -o artifacts/vehicle.h5 --json | jq .seconds
      symctl synthesize specs/scots/dcdc.yaml -o artifacts/dcdc.h5   # a safety game
      symctl synthesize specs/vehicle.yaml -o artifacts/vehicle.h5 --workers 2 --cut x4=13
      symctl synthesize specs/uav/*.yaml -o artifacts/uav/ --workers 2
      symctl synthesize specs/tiny/dcdc-small.yaml -o d.h5 --blocks 3   # safety, in blocks
      symctl synthesize specs/vehicle.yaml -o v.h5 --scheduler tcp://head:8786 --blocks 64
    """

    def report(d):
        if not quiet:
            extra = ""
            if "distributed" in d:
                r = d["distributed"]
                extra = (f"; {r['blocks']} blocks ({r['cut']}), {r['rounds']} rounds, "
                         f"{r['bytes_exchanged']} bytes exchanged")
            if d.get("rk4_unreliable_pairs"):
                click.echo(f"symctl: warning: {d['spec']}: {d['rk4_unreliable_pairs']} (cell, "
                           "input) pairs fail because the RK4 error estimate of their "
                           "successor is outside its regime; raise integration.substeps to "
                           "keep them (README, Soundness conventions)", err=True)
            click.echo(f"symctl: {d['spec']}: {d['cells']} cells, {d['inputs']} inputs, "
                       f"{d['transitions']} transitions, {d['winning_cells']} winning "
                       f"cells{extra}; wrote {d['output']} in {d['seconds']['process']:.2f} s",
                       err=True)
        if as_json:
            click.echo(json.dumps(d))

    with PhaseProgress(enabled=not quiet) as bar:
        # (-q: no callback at all, so the solver runs in this thread and may
        # use the ahead-of-time kernels at any size: docs/design.md)
        api.synthesize_files(list(specs), output, workers=workers, scheduler=scheduler,
                             blocks=blocks, cut=cut, progress=None if quiet else bar,
                             on_done=report)
