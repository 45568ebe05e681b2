"""``symctl simulate``: the closed loop on the real ODE, obstacles injected mid-run."""

from __future__ import annotations

import csv
import io
import json
import sys

import click

from .. import api
from ..errors import InputError
from ..insertion import MODES
from ..simulation import DISTURBANCES, MEASUREMENTS
from ..userinput import BoxText, one_run, parse_state, split_inject
from .boxes import BOX_HELP
from .main import EXIT_CODES, cli, handle_errors


def read_state_from_stdin(names):
    """The start state from stdin: a line of coordinates, or a CSV with the
    state names in its header (e.g. from `symctl simulate`): its last row."""
    text = sys.stdin.read()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise InputError("--from -: no start state on stdin")
    head = [h.strip() for h in lines[0].split(",")]
    if all(n in head for n in names):
        rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
        if not rows:
            raise InputError("--from -: the CSV on stdin has a header but no rows")
        if "run" in head and "run" not in names:
            one_run([r["run"] or "" for r in rows], head.index("run"), "--from -",
                    "the CSV on stdin", "its last row would be the last run's")
        row = rows[-1]
        return parse_state(",".join(row[n] for n in names), names)
    return parse_state(lines[0], names)


@cli.command("simulate", epilog=EXIT_CODES)
@click.argument("controller", type=click.Path(dir_okay=False, path_type=str))
@click.option("--from", "start", metavar="X1,X2,...|-",
              help="Start state (comma separated), or '-' to read it from stdin (a line of "
                   "coordinates, or a CSV whose last row holds them).")
@click.option("--runs", type=click.IntRange(1), help="Monte Carlo: this many runs from random "
              "states in the winning domain (instead of --from).")
@click.option("--steps", type=click.IntRange(1), default=300, show_default=True,
              help="Stop after this many sampling periods.")
@click.option("--disturbance", type=click.Choice(DISTURBANCES), default="random",
              show_default=True, help="random: uniform in W per integration substep; "
                                      "worst-corner: a random corner of W per period; none.")
@click.option("--measurement-noise", "measurement", type=click.Choice(MEASUREMENTS),
              default="random", show_default=True,
              help="For a controller with a measurement error z: what it sees is x + e with "
                   "|e| <= z, e uniform, a random corner of the error box, or 0, per period.")
@click.option("--seed", type=int, help="Seed of the disturbance and of the --runs start states.")
@click.option("--inject", "injects", multiple=True, metavar="STEP:BOX",
              help="Insert an obstacle into the operating controller before STEP (repeatable). "
                   + BOX_HELP)
@click.option("--inject-mode", type=click.Choice(MODES), default="stopgap", show_default=True,
              help="How --inject patches the controller.")
@click.option("--persist", is_flag=True,
              help="Also write the injected obstacles into CONTROLLER (default: in memory).")
@click.option("--substeps", type=click.IntRange(1),
              help="RK4 substeps per period (default: twice the spec's).")
@click.option("-o", "--output", default=None, metavar="FILE|-",
              help="CSV of the trajectory (default: stdout, or nothing with --json).")
@click.option("--json", "as_json", is_flag=True,
              help="Print a JSON summary on stdout (with --runs and no -o, no trajectory is "
                   "kept: memory in proportion to the runs).")
@click.option("--batch-size", type=click.IntRange(1), metavar="M",
              help="With --runs: simulate in batches of M runs, each with its own random "
                   "stream drawn from --seed (the same result in-process and on any cluster; "
                   "default with --workers/--scheduler: about 64 batches of 250 to 5,000 runs, "
                   "by --runs alone).")
@click.option("--workers", type=click.IntRange(1), metavar="N",
              help="With --runs: run the batches on a local Dask cluster of N worker processes.")
@click.option("--scheduler", metavar="ADDRESS|FILE",
              help="With --runs: run the batches on this Dask scheduler's cluster (its workers "
                   "must be able to read CONTROLLER).")
@handle_errors
def simulate_cmd(controller, start, runs, steps, disturbance, measurement, seed, injects,
                 inject_mode, persist, substeps, output, as_json, batch_size, workers, scheduler):
    """Simulate the closed loop of CONTROLLER on the real ODE of its spec.

    At each sampling instant the state's cell gives the input, held for tau
    while the ODE is integrated with a fine RK4 and an admissible disturbance.
    A run stops at the target, at a cell without a symbol, outside the
    domain, in an obstacle, or after --steps.  With a measurement error z in
    the spec, the controller sees x + e (--measurement-noise) and the CSV
    adds the measured state (measured_<state> columns).

    A safety controller (objective: safety) allows several inputs per cell:
    the run keeps its last input while the cell allows it, else takes the
    allowed input with the smallest index.  It has no target: it runs for
    --steps (outcome safe) unless the state leaves the safe set (unsafe).

    With --inject the insertion kernels are loaded and the controller's
    kernel arrays built before step 0 (a line on stderr says how long), so
    that each injection's latency counts the insertion alone.

    \b
    CSV columns: step,t,<states>,<inputs>,cell,mode  (mode: running, injected,
    target, no-symbol, lost-symbol, domain-exit, obstacle-hit, max-steps; for
    a safety controller safe or unsafe instead of target and max-steps);
    with --runs a
    leading run column.

    \b
    Examples:
      symctl simulate artifacts/vehicle.h5 --from 2,2,0,10 -o run.csv
      symctl simulate artifacts/vehicle.h5 --from 2,2,0,10 --inject 3:x1=20:40,x2=0:4 --json
      echo 2,2,0,10 | symctl simulate artifacts/vehicle.h5 --from - | tail -1
      symctl simulate artifacts/uav-a1.h5 --runs 1000 --seed 1 --json
      symctl simulate noisy.h5 --runs 1000 --measurement-noise worst-corner --json
      symctl simulate artifacts/vehicle.h5 --runs 100000 --seed 1 --workers 2 --json
    """
    if (start is None) == (runs is None):
        raise InputError("give exactly one of --from X1,X2,... and --runs N")
    if (workers is not None or scheduler is not None or batch_size) and runs is None:
        raise InputError("--workers, --scheduler and --batch-size apply to --runs N")
    if workers is not None and scheduler is not None:
        raise InputError("give either --workers N or --scheduler ADDRESS, not both")
    if as_json and output == "-":
        raise InputError("--json prints the summary on stdout: write the CSV to a file "
                         "with -o FILE")
    ctrl = api.open_controller(controller)
    if ctrl.kind != "ode":
        raise InputError(f"{controller}: simulate needs a controller of an ODE spec; this one "
                         "is a finite system")
    names = list(ctrl.state_names)
    inject = []
    for t in injects:
        step, box = split_inject(t)
        inject.append((step, BoxText(box, "--box")))
    x0 = None
    if start is not None:
        x0 = read_state_from_stdin(names) if start == "-" else parse_state(start, names)
    sim = api.simulate(ctrl, x0, runs=runs, steps=steps, disturbance=disturbance,
                       measurement_noise=measurement, seed=seed, inject=inject,
                       inject_mode=inject_mode, persist=persist, substeps=substeps,
                       batch_size=batch_size, workers=workers, scheduler=scheduler,
                       # only the summary is printed: no trajectories kept
                       trajectories=not (runs is not None and as_json and output is None))
    w = sim.report.get("warm_up_s")
    if w is not None:
        click.echo(f"symctl: warm-up before step 0: {w['total']:.2f} s (insertion kernels "
                   f"{w['kernels']:.2f} s, controller arrays {w['controller']:.2f} s)", err=True)
    if output is not None and output != "-":
        sim.to_csv(output)
    elif not as_json:
        sim.to_csv(sys.stdout)
    if as_json:
        click.echo(json.dumps(sim.report))
