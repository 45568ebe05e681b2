"""``symctl recognize``: which controller (target) an observed teammate follows."""

from __future__ import annotations

import csv
import io
import json
import math
import sys

import click
import numpy as np

from ..errors import InputError
from ..recognition import BETA, KAPPA, recognize
from ..spec import load_spec
from .main import EXIT_CODES, cli, handle_errors
from .mission_plan import parse_named


def read_observations(text, names, source):
    """Rows of a CSV with a header naming the state columns (and optionally
    ``t``); empty fields or NaN are gaps.  Returns (times or None, (T, d))."""
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{source}: no observations (empty input)")
    head = [h.strip() for h in rows[0]]
    missing = [n for n in names if n not in head]
    if missing:
        raise InputError(f"{source}: missing column(s) {', '.join(missing)}; the header is "
                         f"{','.join(head)!r}, expected t,{','.join(names)}")
    idx = [head.index(n) for n in names]
    ti = head.index("t") if "t" in head else None
    obs, times = [], []
    for k, r in enumerate(rows[1:], start=2):
        vals = []
        for n, j in zip(names, idx):
            cell = r[j].strip() if j < len(r) else ""
            if cell == "" or cell.lower() == "nan":
                vals.append(math.nan)
                continue
            try:
                vals.append(float(cell))
            except ValueError:
                raise InputError(f"{source}: line {k}, column {n}: {cell!r} is not a "
                                 "number") from None
        obs.append(vals)
        if ti is not None:
            cell = r[ti].strip() if ti < len(r) else ""
            try:
                times.append(float(cell) if cell else math.nan)
            except ValueError:
                raise InputError(f"{source}: line {k}, column t: {cell!r} is not a "
                                 "number") from None
    if not obs:
        raise InputError(f"{source}: no observations (only a header)")
    return (np.array(times) if ti is not None else None), np.array(obs, dtype=np.float64)


@cli.command("recognize", epilog=EXIT_CODES)
@click.argument("observations", type=click.Path(dir_okay=False, allow_dash=True, path_type=str))
@click.option("--candidate", "candidates", multiple=True, required=True, metavar="NAME=FILE",
              help="A candidate target's controller (repeat for each).")
@click.option("--kappa", type=float, default=KAPPA, show_default=True,
              help="Consistency threshold [m]: the largest accepted distance between an "
                   "observation and a candidate's virtual trajectory.")
@click.option("--beta", type=float, default=BETA, show_default=True,
              help="Rationality of the cost-difference posterior.")
@click.option("--horizon", type=click.IntRange(1), default=600, show_default=True,
              help="Length of the virtual trajectories [steps].")
@click.option("-q", "--quiet", is_flag=True, help="Only the final JSON line.")
@handle_errors
def recognize_cmd(observations, candidates, kappa, beta, horizon, quiet):
    """Infer which candidate controller the agent observed in OBSERVATIONS
    (a CSV with columns t and the state names, e.g. t,x,y,z; '-' for stdin;
    empty fields or NaN are gaps; the CSV of `symctl simulate` works as is).

    Prints one JSON line per observation (consistent candidates, posterior,
    current inference, restarts) and a final JSON line with the inferred
    candidate and the index from which the inference stayed the same.

    \b
    Examples:
      symctl simulate uav-a2.h5 --from 0,0,0.05 --seed 1 \\
        | symctl recognize - --candidate A1=uav-a1.h5 --candidate A2=uav-a2.h5 -q
    """
    if not math.isfinite(kappa) or kappa <= 0:
        raise InputError(f"--kappa must be a positive number, got {kappa}")
    if not math.isfinite(beta) or beta < 0:
        raise InputError(f"--beta must be a number >= 0, got {beta}")
    named = parse_named(candidates, "--candidate")
    first = next(iter(named.values()))
    names = list(first.state_names)
    text = sys.stdin.read() if observations == "-" else _read(observations)
    times, obs = read_observations(text, names, "stdin" if observations == "-" else observations)
    specs = {n: load_spec(a.spec_text, source=f"{n} (embedded spec)") for n, a in named.items()}
    res = recognize(named, specs, obs, times, kappa=kappa, beta=beta, horizon=horizon)
    if not quiet:
        for s in res.steps:
            click.echo(json.dumps(s))
    click.echo(json.dumps(dict(res.final(), final=True)))


def _read(path):
    try:
        with open(path) as f:
            return f.read()
    except OSError as e:
        raise InputError(f"{path}: {e.strerror or e}") from None
