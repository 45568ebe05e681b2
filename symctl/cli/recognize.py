"""``symctl recognize``: which controller (target) an observed teammate follows."""

from __future__ import annotations

import json
import math
import sys

import click

from .. import api
from ..errors import InputError
from ..recognition import BETA, KAPPA
from ..userinput import read_observations, read_text
from .main import EXIT_CODES, cli, handle_errors
from .mission_plan import parse_named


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
    empty fields or NaN are gaps; the CSV of `symctl simulate` works as is, that
    of `simulate --runs N` one run at a time).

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
    text = sys.stdin.read() if observations == "-" else read_text(observations)
    times, obs = read_observations(text, names, "stdin" if observations == "-" else observations)
    res = api.recognize(named, obs, times=times, kappa=kappa, beta=beta, horizon=horizon)
    if not quiet:
        for s in res.steps:
            click.echo(json.dumps(s))
    click.echo(json.dumps(res.report))
