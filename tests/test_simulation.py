"""Closed-loop simulation of the real ODE: the controllers' guarantees hold on
the continuous plant (Monte Carlo), obstacles injected mid-run are avoided,
and the command line's CSV, stdin pipeline and seeds behave."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error

from symctl import artifact
from symctl.simulation import REACHED, Injection, simulate, summary, winning_starts
from symctl.spec import Box, load_spec
from symctl.synthesis import synthesize

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")


def controller(tmp_path_factory, rel):
    spec = load_spec(ROOT / rel)
    art, _ = synthesize(spec)
    out = tmp_path_factory.mktemp("sim") / (Path(rel).stem + ".h5")
    artifact.save(out, art)
    return out, spec


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    return controller(tmp_path_factory, "specs/tiny/vehicle-reduced.yaml")


@pytest.fixture(scope="module")
def uav(tmp_path_factory):
    rel = "specs/uav/a2.yaml" if (ROOT / "specs/uav/a2.yaml").exists() else "specs/tiny/uav-small.yaml"
    return controller(tmp_path_factory, rel)


def _in_region(entries, names, P):
    """Which points of ``P`` (n, d) lie in a spec region (a union of closed
    boxes, each with an optional condition, decided exactly)."""
    import mp_oracle as O

    out = np.zeros(len(P), bool)
    for e in entries:
        lo = np.array([a for a, _ in e.bounds])
        hi = np.array([b for _, b in e.bounds])
        inside = np.all((P >= lo) & (P <= hi), axis=1)
        if e.where is not None:
            for i in np.flatnonzero(inside):
                inside[i] = O.truth(e.where.tree, dict(zip(names, map(float, P[i])))) is True
        out |= inside
    return out


def check_guarantee(art, tr, spec):
    """Every run reaches the target, never hits an obstacle or leaves the
    domain, with the abstraction's cost at most V(initial cell), so within
    V / min g steps: judged on the true states against the spec's own
    regions (not on the simulator's outcome codes), and on the values of the
    visited cells, which decrease along every run."""
    s = summary(tr)
    assert s["obstacle_hits"] == 0 and s["domain_exits"] == 0, s
    assert s["reached"] == s["runs"], s
    assert s["cost_within_bound"], s
    gmin = art.abstraction.cost.min()
    assert np.all(tr.steps <= np.floor(tr.bound / gmin + 1e-9)), "more steps than V bounds"
    names = list(spec.state_names)
    lower = np.array([st.lower for st in spec.states])
    upper = np.array([st.upper for st in spec.states])
    per = np.array([bool(st.periodic) for st in spec.states])
    V = art.controller.value
    for r in range(tr.cells.shape[1]):
        n = int(tr.steps[r])
        X = tr.states[: n + 1, r]
        assert np.isfinite(X).all()
        assert np.all(per | ((X >= lower) & (X <= upper))), ("left the domain", r)
        assert not _in_region(spec.obstacles, names, X).any(), ("entered an obstacle", r)
        assert _in_region(spec.targets, names, X[-1:])[0], ("did not end in the target", r)
        c = tr.cells[: n + 1, r]
        assert (c >= 0).all()
        assert np.all(np.diff(V[c]) < 0)


@pytest.mark.slow
@pytest.mark.parametrize("disturbance", ["random", "worst-corner"])
def test_monte_carlo_vehicle(vehicle, disturbance):
    path, spec = vehicle
    art = artifact.load(path)
    n = 1000 if disturbance == "random" else 300
    tr = simulate(art, spec, winning_starts(art, n, seed=1), steps=400,
                  disturbance=disturbance, seed=2)
    check_guarantee(art, tr, spec)


@pytest.mark.slow
@pytest.mark.parametrize("disturbance", ["random", "worst-corner"])
def test_monte_carlo_uav(uav, disturbance):
    path, spec = uav
    art = artifact.load(path)
    n = 1000 if disturbance == "random" else 300
    tr = simulate(art, spec, winning_starts(art, n, seed=3), steps=600,
                  disturbance=disturbance, seed=4)
    check_guarantee(art, tr, spec)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["stopgap", "optimal"])
def test_injected_obstacle_is_never_hit(vehicle, mode):
    """H0 (the right lane blocked between x1 = 20 and 40) inserted after a few
    steps: no run that kept its symbol enters it (nor any obstacle, nor
    leaves the domain); the runs that lost their symbol are counted."""
    path, spec = vehicle
    art = artifact.load(path)
    h0 = Box(((20, 40), (0, 4), (-np.inf, np.inf), (0, 18)))
    X0 = winning_starts(art, 1000, seed=5)
    tr = simulate(art, spec, X0, steps=400, seed=6, injections=[Injection(3, (h0,), mode)])
    s = summary(tr)
    assert s["obstacle_hits"] == 0 and s["domain_exits"] == 0, s
    assert s["lost_symbol_at_injection"] > 0  # some runs were inside or doomed
    # no state after the injection lies in a cell of H0
    mask = art.grid.box_mask(h0, inner=False)
    after = tr.cells[4:]
    assert not mask[after[after >= 0]].any()
    if mode == "optimal":
        # the repaired controller is optimal again: every run that kept its
        # symbol reaches the target
        assert s["max_steps"] == 0 and s["no_symbol"] == 0


def run(*args, stdin=None):
    return subprocess.run([SYMCTL, *args], capture_output=True, text=True, input=stdin)


@pytest.mark.cli
def test_csv_schema_pipeline_and_seed(uav, tmp_path):
    path, spec = uav
    art = artifact.load(path)
    x0 = winning_starts(art, 1, seed=9)[0]
    start = ",".join(f"{v:.6f}" for v in x0)
    r = run("simulate", str(path), "--from", start, "--seed", "7")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    header = r.stdout.splitlines()[0].split(",")
    assert header == ["step", "t", *art.state_names, *art.input_names, "cell", "mode"]
    assert [int(x["step"]) for x in rows] == list(range(len(rows)))
    assert rows[-1]["mode"] == REACHED
    assert all(x["mode"] == "running" for x in rows[:-1])
    assert float(rows[1]["t"]) == pytest.approx(spec.tau)
    # same seed, same trajectory; another seed, another one
    assert run("simulate", str(path), "--from", start, "--seed", "7").stdout == r.stdout
    other = run("simulate", str(path), "--from", start, "--seed", "8").stdout
    assert other != r.stdout
    # pipeline: the CSV's last row as the start state of the next command
    mid = "\n".join(r.stdout.splitlines()[: len(rows) // 2 + 1]) + "\n"
    p = run("simulate", str(path), "--from", "-", "--seed", "1", "--json", stdin=mid)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["outcome"] == REACHED
    # (the chained run starts at that row's state)
    last = rows[len(rows) // 2 - 1]
    chained = run("simulate", str(path), "--from", "-", "--seed", "1", stdin=mid).stdout
    first_row = next(csv.DictReader(io.StringIO(chained)))
    for n in art.state_names:
        assert float(first_row[n]) == pytest.approx(float(last[n]), abs=1e-9)
    # a plain line of coordinates on stdin
    p = run("simulate", str(path), "--from", "-", "--json", stdin=start.replace(",", " ") + "\n")
    assert p.returncode == 0 and json.loads(p.stdout)["outcome"] == REACHED
    # a Monte Carlo CSV holds several runs: its last row is no start state;
    # one run of it is (the filter the message gives)
    many = run("simulate", str(path), "--runs", "3", "--seed", "2").stdout
    p = run("simulate", str(path), "--from", "-", "--json", stdin=many)
    assert p.returncode == 2 and "3 runs in the CSV on stdin" in p.stderr
    assert "awk -F, 'NR == 1 || $1 == 0'" in p.stderr and "Traceback" not in p.stderr
    first = "\n".join(ln for k, ln in enumerate(many.splitlines())
                      if k == 0 or ln.split(",")[0] == "0") + "\n"
    p = run("simulate", str(path), "--from", "-", "--json", stdin=first)
    assert p.returncode == 0 and json.loads(p.stdout)["outcome"] == REACHED
    # -o FILE and --json together
    out = tmp_path / "run.csv"
    p = run("simulate", str(path), "--from", start, "-o", str(out), "--json", "--seed", "7")
    assert p.returncode == 0 and out.read_text() == r.stdout


@pytest.mark.cli
def test_monte_carlo_through_the_command_line(uav):
    path, _ = uav
    r = run("simulate", str(path), "--runs", "200", "--seed", "1", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["runs"] == 200 and d["success_rate"] == 1.0 and d["obstacle_hits"] == 0
    assert run("simulate", str(path), "--runs", "200", "--seed", "1", "--json").stdout == r.stdout


@pytest.mark.cli
def test_injection_through_the_command_line(vehicle, tmp_path):
    path, _ = vehicle
    r = run("simulate", str(path), "--from", "2,2,0,10", "--inject", "3:x1=20:40,x2=0:4",
            "--json", "--seed", "1")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["insertions"][0]["step"] == 3 and d["insertions"][0]["latency_ms"] > 0
    assert d["outcome"] != "obstacle-hit"
    before = artifact.load(path).history
    assert before == []  # in memory by default
    csv_out = run("simulate", str(path), "--from", "2,2,0,10", "--inject", "3:x1=20:40,x2=0:4",
                  "--seed", "1").stdout
    step3 = [ln for ln in csv_out.splitlines() if ln.startswith("3,")][0]
    assert step3.endswith((",injected", ",lost-symbol"))

    # the injection has teeth: without it the same run drives through the
    # box; with it, no state after the injection is in the box
    def in_box(text, after=-1):
        rows = [r for r in csv.DictReader(io.StringIO(text)) if int(r["step"]) > after]
        return any(20 <= float(r["x1"]) <= 40 and 0 <= float(r["x2"]) <= 4 for r in rows
                   if r["x1"] not in ("", "nan"))

    free = run("simulate", str(path), "--from", "2,2,0,10", "--seed", "1").stdout
    assert in_box(free)
    assert not in_box(csv_out, after=3)


@pytest.mark.cli
def test_inject_warms_up_before_step_0(uav):
    path, _ = uav
    r = run("simulate", str(path), "--runs", "5", "--seed", "1", "--json",
            "--inject", "2:x=0.22:0.5,y=0.55:0.58,z=0.5:0.85")
    assert r.returncode == 0, r.stderr
    w = json.loads(r.stdout)["warm_up_s"]
    assert w["total"] == pytest.approx(w["kernels"] + w["controller"]) and w["kernels"] > 0
    (line,) = [ln for ln in r.stderr.splitlines() if "warm-up" in ln]
    assert line.startswith("symctl: warm-up before step 0: ")
    # nothing to insert: no warm-up
    r = run("simulate", str(path), "--runs", "5", "--seed", "1", "--json")
    assert "warm_up_s" not in json.loads(r.stdout) and "warm-up" not in r.stderr


@pytest.mark.cli
@pytest.mark.parametrize("args, needle", [
    (["--from", "100,2,0,10"], "outside the domain"),
    (["--from", "2,2,0"], "coordinates"),
    (["--from", "a,b,c,d"], "numbers"),
    (["--from", "2,2,0,10", "--inject", "x:x1=1:2"], "STEP:BOX"),
    (["--from", "2,2,0,10", "--inject", "3:x9=1:2"], "unknown state"),
    (["--from", "2,2,0,10", "--runs", "3"], "exactly one"),
    ([], "exactly one"),
    (["--from", "2,2,0,10", "--json", "-o", "-"], "--json"),
])
def test_bad_input_exit_2(vehicle, args, needle):
    path, _ = vehicle
    r = run("simulate", str(path), *args)
    assert_one_line_error(r, 2, needle)


@pytest.mark.cli
def test_not_winning_start_says_how_far(vehicle):
    path, _ = vehicle
    art = artifact.load(path)
    lose = np.flatnonzero((art.controller.input == -1) & ~art.obstacle)
    x = art.grid.centers(lose[:1])[:, 0]
    r = run("simulate", str(path), "--from", ",".join(map(str, x)))
    assert r.returncode == 2
    assert "not winning" in r.stderr and "nearest winning cell" in r.stderr


@pytest.mark.cli
def test_persist_writes_the_injection_into_the_file(uav, tmp_path):
    import shutil

    path, _ = uav
    p = tmp_path / "c.h5"
    shutil.copy(path, p)
    art = artifact.load(p)
    x0 = winning_starts(art, 1, seed=11)[0]
    start = ",".join(f"{v:.6f}" for v in x0)
    r = run("simulate", str(p), "--from", start, "--inject", "1:x=0.22:0.5,y=0.55:0.58,z=0.5:0.85",
            "--persist", "--json", "--seed", "1")
    assert r.returncode == 0, r.stderr
    after = artifact.load(p)
    assert len(after.history) == 1 and after.history[0]["mode"] == "stopgap"
    assert after.obstacle.sum() > art.obstacle.sum()
    r = run("verify", str(p), "-q")
    assert r.returncode == 0, r.stdout


def rk4_of_spec(spec, X, U):
    """One sampling period of the simulation's integrator written out on
    ``spec.f``: RK4 with twice the spec's substeps, the input held, no
    disturbance; states ``X`` (M, d) and inputs ``U`` (M, m).  Returns
    (M, d), periodic states not wrapped."""
    n_sub = 2 * spec.substeps
    h = spec.tau / n_sub
    x, u = X.T.copy(), U.T
    for _ in range(n_sub):
        k1 = spec.f(x, u) + 0.0
        k2 = spec.f(x + 0.5 * h * k1, u) + 0.0
        k3 = spec.f(x + 0.5 * h * k2, u) + 0.0
        k4 = spec.f(x + h * k3, u) + 0.0
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x.T


def test_integration_is_rk4_of_the_spec_ode(vehicle):
    """Without disturbance, every recorded step is RK4 of ``spec.f`` (twice
    the spec's substeps, the recorded input held over the period, periodic
    states wrapped), bit for bit: the integrator's once-per-period
    evaluation of the input-only definitions (``f.at_inputs``) changes
    nothing.  The reference steps the same batch of runs as the simulation
    (the runs still active at each step), written out on ``spec.f``."""
    path, spec = vehicle
    art = artifact.load(path)
    X0 = winning_starts(art, 40, seed=3)
    tr = simulate(art, spec, X0, steps=60, disturbance="none", measurement="none", seed=1)
    assert tr.steps.max() > 3
    g = art.grid
    per = g.periodic
    checked = 0
    for t in range(int(tr.steps.max())):
        idx = np.flatnonzero(tr.steps > t)
        x = rk4_of_spec(spec, tr.states[t, idx], tr.inputs[t, idx])
        x[:, per] = g.lower[per] + np.mod(x[:, per] - g.lower[per], (g.upper - g.lower)[per])
        assert np.array_equal(x, tr.states[t + 1, idx]), f"step {t}"
        checked += idx.size
    assert checked > 40


def test_long_runs_grow_the_time_axes_without_losing_a_step(tmp_path_factory):
    """A safety controller's runs go on for every step: the trajectory arrays
    grow past their first capacity (64 rows) and then double; every recorded
    step is still RK4 of the spec from the step before it (across the growth
    boundaries), the cells are the states' cells, and the shapes are those of
    the longest run."""
    from symctl.simulation import concat

    path, spec = controller(tmp_path_factory, "specs/tiny/dcdc-small.yaml")
    art = artifact.load(path)
    X0 = winning_starts(art, 12, seed=5)
    steps = 150
    tr = simulate(art, spec, X0, steps=steps, disturbance="none", measurement="none", seed=1)
    assert int(tr.steps.max()) == steps  # (safe runs never stop early)
    assert tr.states.shape == (steps + 1, 12, 2) and tr.inputs.shape == (steps, 12, 1)
    assert tr.cells.shape == (steps + 1, 12)
    for t in range(steps):
        assert np.array_equal(rk4_of_spec(spec, tr.states[t], tr.inputs[t]), tr.states[t + 1]), \
            f"step {t}"
        np.testing.assert_array_equal(tr.cells[t], art.grid.locate(tr.states[t]))
    # batches of different lengths: concat pads each one's time axis
    short = simulate(art, spec, X0[:5], steps=70, disturbance="none", measurement="none", seed=1)
    both = concat([short, tr])
    assert both.states.shape == (steps + 1, 17, 2)
    np.testing.assert_array_equal(both.states[:71, :5], short.states)
    assert np.isnan(both.states[71:, :5]).all() and (both.cells[71:, :5] == -1).all()
    np.testing.assert_array_equal(both.states[:, 5:], tr.states)
    np.testing.assert_array_equal(both.inputs[:70, :5], short.inputs)
    np.testing.assert_array_equal(both.cells[:, 5:], tr.cells)


def test_safety_monte_carlo_in_batches_reports_the_safety_summary(tmp_path_factory):
    """Batches of a safety controller's Monte Carlo (``--batch-size``, and
    every cluster run) are one safety summary: each run stays safe (the
    guarantee), and the input switches are those of the batches' runs.  (The
    batches' concatenation once dropped the objective and the switches: a
    batched safety Monte Carlo reported a reach-avoid summary with success
    rate 0.)"""
    import symctl
    from symctl.simulation import batches, concat, summary

    path, spec = controller(tmp_path_factory, "specs/tiny/dcdc-small.yaml")
    sim = symctl.simulate(path, runs=50, seed=1, steps=30, batch_size=10)
    rep = sim.report
    assert rep["objective"] == "safety" and rep["runs"] == 50 and rep["stayed_safe"] == 50
    art = artifact.load(path)
    X0 = winning_starts(art, 50, seed=1)
    parts = [simulate(art, spec, x, steps=30, seed=s) for x, s in batches(X0, 10, 1)]
    sw = np.concatenate([p.switches for p in parts])
    assert rep["input_switches"] == {"mean": float(sw.mean()), "min": float(sw.min()),
                                     "max": float(sw.max())}
    both = concat(parts)
    assert summary(both) == {k: v for k, v in rep.items() if k != "insertions"}
    # without the trajectories: the same runs, the same summary
    lean = concat([simulate(art, spec, x, steps=30, seed=s, record=False)
                   for x, s in batches(X0, 10, 1)])
    assert lean.states is None and lean.cells is None
    assert summary(lean) == summary(both)


def test_without_trajectories_the_same_runs_and_report(vehicle):
    """``trajectories=False`` (what ``--runs N --json`` without ``-o`` uses)
    keeps no per-step arrays, and every run and the report are those of the
    full simulation (the random draws do not depend on what is kept)."""
    import symctl

    path, _ = vehicle
    full = symctl.simulate(path, runs=300, seed=9, disturbance="worst-corner")
    lean = symctl.simulate(path, runs=300, seed=9, disturbance="worst-corner",
                           trajectories=False)
    assert lean.states is None and lean.cells is None and lean.t is None
    assert lean.report == full.report and lean.runs == full.runs == 300
    np.testing.assert_array_equal(lean.steps, full.steps)
    np.testing.assert_array_equal(lean.cost, full.cost)
    np.testing.assert_array_equal(lean.outcome, full.outcome)
    with pytest.raises(symctl.InputError, match="no trajectories"):
        lean.trajectory(0)
    with pytest.raises(symctl.InputError, match="no trajectories"):
        lean.to_csv()
    # the command line keeps none when it prints only the summary, and says the same
    r = subprocess.run([SYMCTL, "simulate", str(path), "--runs", "300", "--seed", "9",
                        "--disturbance", "worst-corner", "--json"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and json.loads(r.stdout) == dict(full.report)
