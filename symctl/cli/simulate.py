"""``symctl simulate``: the closed loop on the real ODE, obstacles injected mid-run."""

from __future__ import annotations

import csv
import io
import json
import math
import sys

import click
import numpy as np

from .. import artifact, warmup
from ..errors import InputError, OutputError
from ..insertion import MODES, history_entry, insert, obstacle_cells
from ..simulation import (DISTURBANCES, MEASUREMENTS, RUNNING, Injection, check_start, simulate,
                          summary, winning_starts)
from ..spec import load_spec
from .boxes import BOX_HELP, parse_box
from .main import EXIT_CODES, cli, handle_errors


def parse_state(text, names, option="--from"):
    """A state from ``'x1,x2,...'`` (commas or spaces)."""
    parts = [p for p in text.replace(",", " ").split()]
    if len(parts) != len(names):
        raise InputError(f"{option} {text!r} has {len(parts)} coordinates, the controller has "
                         f"{len(names)} ({', '.join(names)})")
    try:
        x = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{option} {text!r}: coordinates must be numbers") from None
    if not all(math.isfinite(v) for v in x):
        raise InputError(f"{option} {text!r}: coordinates must be finite")
    return np.array(x)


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
        row = rows[-1]
        return parse_state(",".join(row[n] for n in names), names)
    return parse_state(lines[0], names)


def parse_inject(text, names, mode):
    step, sep, box = text.partition(":")
    if not sep or not step.strip().isdigit():
        raise InputError(f"--inject {text!r}: expected STEP:BOX, e.g. 120:x1=20:40,x2=0:4")
    return Injection(step=int(step), boxes=(parse_box(box, names),), mode=mode)


def write_csv(fh, art, tr, runs):
    names, inames = list(art.state_names), list(art.input_names)
    noisy = bool(np.any(art.abstraction.measurement_error))
    w = csv.writer(fh, lineterminator="\n")
    w.writerow((["run"] if runs else []) + ["step", "t"] + names
               + ([f"measured_{n}" for n in names] if noisy else []) + inames + ["cell", "mode"])
    tau = art.meta.get("tau")
    inj_steps = {i.step for i in tr.injections}
    T, M = tr.cells.shape
    for r in range(M):
        last = int(tr.steps[r])
        for t in range(last + 1):
            x = tr.states[t, r]
            if t < last:
                u = tr.inputs[t, r]
                mode = "injected" if t in inj_steps else RUNNING
                ucols = [f"{v:.10g}" for v in u]
            else:
                mode = tr.outcome[r]
                ucols = [""] * len(inames)
            row = ([r] if runs else []) + [t, f"{t * tau:.10g}" if tau else ""]
            row += [f"{v:.10g}" for v in x]
            if noisy:
                row += [f"{v:.10g}" for v in tr.measured[t, r]]
            row += ucols + [int(tr.cells[t, r]), mode]
            w.writerow(row)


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
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@handle_errors
def simulate_cmd(controller, start, runs, steps, disturbance, measurement, seed, injects,
                 inject_mode, persist, substeps, output, as_json):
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
    """
    if (start is None) == (runs is None):
        raise InputError("give exactly one of --from X1,X2,... and --runs N")
    if as_json and output == "-":
        raise InputError("--json prints the summary on stdout: write the CSV to a file "
                         "with -o FILE")
    if persist:
        artifact.check_writable(controller)
    art = artifact.load(controller)
    if art.kind != "ode":
        raise InputError(f"{controller}: simulate needs a controller of an ODE spec; this one "
                         "is a finite system")
    spec = load_spec(art.spec_text, source=f"{controller} (embedded spec)")
    art.meta["tau"] = spec.tau
    names = list(art.state_names)
    injections = [parse_inject(t, names, inject_mode) for t in injects]
    if start is not None:
        x0 = read_state_from_stdin(names) if start == "-" else parse_state(start, names)
        check_start(art, x0)
        X0 = x0[None]
    else:
        X0 = winning_starts(art, runs, seed=seed)

    def persist_cb(ij, a):
        # the same insertion into the file, under its lock, on what the file
        # holds now (another writer may have patched it meanwhile)
        with artifact.locked(controller):
            disk = artifact.load(controller)
            rep = insert(disk, obstacle_cells(disk, ij.boxes), ij.mode)
            disk.history.append(history_entry(rep, ij.boxes, (), names))
            artifact.save(controller, disk)

    warm_s = None
    if injections:
        # load the insertion kernels and build the controller's kernel arrays
        # now, so that each injection is timed without them
        tk, ta = warmup.prepare([art])
        warm_s = {"kernels": tk, "controller": ta, "total": tk + ta}
        click.echo(f"symctl: warm-up before step 0: {tk + ta:.2f} s (insertion kernels "
                   f"{tk:.2f} s, controller arrays {ta:.2f} s)", err=True)
    tr = simulate(art, spec, X0, steps=steps, disturbance=disturbance, seed=seed,
                  injections=injections, substeps=substeps,
                  on_injection=persist_cb if persist else None, measurement=measurement)
    if output is not None and output != "-":
        try:
            with open(output, "w") as fh:
                write_csv(fh, art, tr, runs is not None)
        except OSError as e:
            raise OutputError(f"cannot write {output}: {e.strerror or e}") from None
    elif not as_json:
        write_csv(sys.stdout, art, tr, runs is not None)
    if as_json:
        inj = [{"step": i.step, "mode": i.mode, "latency_ms": 1000 * i.latency_s,
                **{k: i.report[k] for k in ("obstacle_cells", "newly_forbidden", "switched",
                                             "lost_symbol")}}
               for i in tr.injections if i.latency_s is not None]
        if runs is None:
            d = {"steps": int(tr.steps[0]), "outcome": tr.outcome[0], "cost": float(tr.cost[0]),
                 "value_bound": float(tr.bound[0]), "insertions": inj}
            if art.safety:  # no target, no cost: whether it stayed safe
                d = {"objective": "safety", "steps": d["steps"], "outcome": d["outcome"],
                     "stayed_safe": d["outcome"] == "safe",
                     "input_switches": int(tr.switches[0]), "insertions": inj}
        else:
            d = dict(summary(tr), insertions=inj)
        if warm_s is not None:
            d["warm_up_s"] = warm_s
        click.echo(json.dumps(d))
