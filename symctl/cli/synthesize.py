"""``symctl synthesize``: spec -> abstraction -> optimal controller (HDF5)."""

from __future__ import annotations

import contextlib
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


def _outputs(specs, output):
    """Output file per spec: OUTPUT itself for one spec (unless it is a
    directory), DIR/<spec file stem>.h5 for several."""
    as_dir = len(specs) > 1 or output.endswith(os.sep)
    if not as_dir and os.path.isdir(output):
        raise InputError(f"-o {output} is a directory; give the controller file's name, or "
                         f"end it with {os.sep} to write {os.path.join(output, '')}<spec>.h5")
    if not as_dir:
        out_dir = os.path.dirname(os.path.abspath(output))
        if not os.path.isdir(out_dir):
            raise InputError(f"output directory {out_dir} does not exist")
        return [output]
    parent = os.path.dirname(os.path.abspath(output.rstrip(os.sep)))
    if not os.path.isdir(output):
        if os.path.exists(output):
            raise InputError(f"-o {output}: with several specs -o names a directory; "
                             f"{output} is a file")
        if not os.path.isdir(parent):
            raise InputError(f"output directory {parent} does not exist")
        os.makedirs(output, exist_ok=True)
    outs = [os.path.join(output, os.path.splitext(os.path.basename(s))[0] + ".h5") for s in specs]
    seen = {}
    for s, o in zip(specs, outs):
        if o in seen:
            raise InputError(f"{seen[o]} and {s} would both be written to {o}; rename one")
        seen[o] = s
    return outs


@cli.command("synthesize", epilog=EXIT_CODES)
@click.argument("specs", nargs=-1, required=True, metavar="SPEC...",
                type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "output", required=True, type=click.Path(path_type=str),
              help="Controller file to write (HDF5; replaced atomically); with several "
                   "SPECs (or ending in /) a directory: DIR/<spec file name>.h5 each.")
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
                   "(at these values, x4=9/13 for two cuts); default: chosen by the "
                   "heuristic of docs/distributed.md.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bars or log lines on stderr.")
@click.option("--json", "as_json", is_flag=True,
              help="Print a JSON summary on stdout (one line per SPEC).")
@handle_errors
def synthesize_cmd(specs, output, workers, scheduler, blocks, cut, quiet, as_json):
    """Abstract the plant of each SPEC and synthesize its worst-case optimal
    reach-avoid controller.

    SPEC is a YAML spec (docs/spec-format.md): an ODE with disturbance on a
    grid, or an explicit finite transition system.  The controller, its value
    function and the abstraction are written to OUTPUT
    (docs/artifact-format.md).

    With --workers or --scheduler the work runs on a Dask cluster
    (docs/distributed.md): one SPEC is cut into blocks, each worker builds
    and solves its blocks, and the rounds exchange boundary values until no
    value changes; the controller equals the in-process one cell by cell.
    Several SPECs run as one task each (or one after another in blocks,
    with --blocks).

    \b
    Examples:
      symctl synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
      symctl synthesize specs/vehicle.yaml -o artifacts/vehicle.h5 --json | jq .seconds
      symctl synthesize specs/vehicle.yaml -o artifacts/vehicle.h5 --workers 2 --cut x4=13
      symctl synthesize specs/uav/*.yaml -o artifacts/uav/ --workers 2
      symctl synthesize specs/vehicle.yaml -o v.h5 --scheduler tcp://head:8786 --blocks 64
    """
    t0 = time.perf_counter()
    loaded = [load_spec(s) for s in specs]
    outs = _outputs(specs, output)
    distributed = workers is not None or scheduler is not None
    if workers is not None and scheduler is not None:
        raise InputError("give either --workers N (a local cluster) or --scheduler ADDRESS, "
                         "not both")
    if cut is not None and blocks is None and not distributed:
        raise InputError("--cut needs --blocks B (or --workers/--scheduler)")
    cutd = None
    if cut is not None:
        from ..blocks import parse_cut

        for s in loaded:
            if s.kind != "ode":
                raise InputError(f"{s.source or s.name}: --cut applies to grids (kind: ode)")
            cutd = parse_cut(cut, list(s.state_names))
    blockwise = blocks is not None or (distributed and len(loaded) == 1) or cut is not None

    def report(s, out, d):
        d.update(spec=s.name, output=out)
        if not quiet:
            extra = ""
            if "distributed" in d:
                r = d["distributed"]
                extra = (f"; {r['blocks']} blocks ({r['cut']}), {r['rounds']} rounds, "
                         f"{r['bytes_exchanged']} bytes exchanged")
            click.echo(f"symctl: {s.name}: {d['cells']} cells, {d['inputs']} inputs, "
                       f"{d['transitions']} transitions, {d['winning_cells']} winning "
                       f"cells{extra}; wrote {out} in {d['seconds']['process']:.2f} s", err=True)
        if as_json:
            click.echo(json.dumps(d))

    def inprocess(s, out, bar):
        t1 = time.perf_counter()
        art, rep = synthesize(s, progress=bar)
        t2 = time.perf_counter()
        artifact.save(out, art)
        rep.seconds["write"] = time.perf_counter() - t2
        rep.seconds["process"] = time.perf_counter() - (t0 if len(loaded) == 1 else t1)
        return rep.as_dict()

    with PhaseProgress(enabled=not quiet) as bar:
        if not distributed and not blockwise:
            for s, out in zip(loaded, outs):
                report(s, out, inprocess(s, out, bar))
            return
        if distributed:
            from ..distributed import cluster

            ctx = cluster(workers=workers, scheduler=scheduler)
        else:
            ctx = contextlib.nullcontext(None)
        with ctx as client:
            if blockwise:
                from ..distributed import synthesize_blocks

                for s, out in zip(loaded, outs):
                    t1 = time.perf_counter()
                    d = synthesize_blocks(s, client, out, n_blocks=blocks, cut=cutd,
                                          progress=bar)
                    d["seconds"]["process"] = time.perf_counter() - (t0 if len(loaded) == 1
                                                                     else t1)
                    report(s, out, d)
            else:
                from ..distributed import map_specs

                def done(i, art, rep):
                    t1 = time.perf_counter()
                    artifact.save(outs[i], art)
                    rep.seconds["write"] = time.perf_counter() - t1
                    rep.seconds["process"] = time.perf_counter() - t0
                    report(loaded[i], outs[i], rep.as_dict())

                map_specs(client, loaded, done)
