"""Plan recognition and mission planning on the UAV controllers of Section V."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error
from hypothesis import given, settings
from hypothesis import strategies as st

from symctl import artifact
from symctl.mission import plan_order
from symctl.recognition import KAPPA, recognize
from symctl.simulation import simulate, winning_starts
from symctl.spec import load_spec
from symctl.synthesis import synthesize

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")
TARGETS = ["a1", "a2", "a3", "a4", "base"]


def brute_order(start, pair, end):
    n = len(start)
    best, arg = np.inf, None
    for perm in itertools.permutations(range(n)):
        c = start[perm[0]] + sum(pair[a, b] for a, b in zip(perm, perm[1:]))
        if end is not None:
            c += end[perm[-1]]
        if c < best:
            best, arg = c, perm
    return best, arg


@pytest.mark.property
@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 7), seed=st.integers(0, 2**32 - 1), with_end=st.booleans(),
       integer=st.booleans())
def test_plan_order_equals_brute_force(n, seed, with_end, integer):
    rng = np.random.default_rng(seed)
    draw = (lambda *s: rng.integers(1, 20, s).astype(float)) if integer else \
        (lambda *s: rng.uniform(0.1, 10, s))
    start, pair = draw(n), draw(n, n)
    end = draw(n) if with_end else None
    if rng.random() < 0.2:  # some unreachable legs
        pair[rng.random((n, n)) < 0.2] = np.inf
    order, cost = plan_order(start, pair, end)
    best, _ = brute_order(start, pair, end)
    assert sorted(order) == list(range(n))
    if np.isfinite(best):
        assert cost == pytest.approx(best, rel=1e-12)
        c = start[order[0]] + sum(pair[a, b] for a, b in zip(order, order[1:]))
        c += end[order[-1]] if end is not None else 0
        assert c == pytest.approx(cost, rel=1e-12)
    else:
        assert not np.isfinite(cost)


@pytest.fixture(scope="module")
def uav(tmp_path_factory):
    d = tmp_path_factory.mktemp("uav")
    named, specs, paths = {}, {}, {}
    for t in TARGETS:
        spec = load_spec(ROOT / "specs" / "uav" / f"{t}.yaml")
        art, _ = synthesize(spec)
        p = d / f"uav-{t}.h5"
        artifact.save(p, art)
        named[t], specs[t], paths[t] = artifact.load(p), spec, p
    return named, specs, paths


def _trajectories(named, specs, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = TARGETS[k % len(TARGETS)]
        art = named[t]
        x0 = winning_starts(art, 1, seed=int(rng.integers(1 << 30)))
        tr = simulate(art, specs[t], x0, steps=400, seed=int(rng.integers(1 << 30)))
        m = int(tr.steps[0])
        if m < 4:
            continue
        out.append((t, tr.states[: m + 1, 0]))
    return out


@pytest.mark.slow
def test_recognition_accuracy(uav):
    named, specs, _ = uav
    trajs = _trajectories(named, specs, 60, seed=1)
    assert len(trajs) >= 50
    rng = np.random.default_rng(2)
    acc = {}
    # (a random subset of 100 % keeps every index: it is the whole flight,
    # the prefix of 100 %, so it is not run twice)
    cases = [(f, k) for f in (0.2, 0.5, 0.8) for k in ("prefix", "subset")] + [(1.0, "prefix")]
    for frac, kind in cases:
        hits = 0
        for t, X in trajs:
            n = max(2, int(round(frac * len(X))))
            if kind == "prefix":
                obs = X[:n].copy()
            else:  # a random subset of the observations, the rest are gaps
                obs = np.full_like(X, np.nan)
                keep = np.sort(rng.choice(len(X), size=n, replace=False))
                keep[0] = 0
                obs[keep] = X[keep]
            hits += recognize(named, specs, obs).inferred == t
        acc[(frac, kind)] = hits / len(trajs)
    print("recognition accuracy:", {f"{k[1]} {int(100 * k[0])}%": round(v, 3)
                                    for k, v in acc.items()})
    assert acc[(1.0, "prefix")] >= 0.95
    # more observations do not make it worse, roughly
    assert acc[(1.0, "prefix")] >= acc[(0.2, "prefix")]
    # With gaps the recognition still beats guessing one of the candidates:
    # at chance each flight is a hit with p = 1/5, and 4 standard deviations
    # of the hit rate above it (a guesser reaches that with probability
    # 1e-4 to 2e-4 for 50 to 60 flights: the binomial tail).
    n = len(trajs)
    p0 = 1 / len(TARGETS)
    floor = p0 + 4 * np.sqrt(p0 * (1 - p0) / n)
    for frac in (0.2, 0.5, 0.8):
        assert acc[(frac, "subset")] >= floor, (frac, acc[(frac, "subset")], floor)
    # 80 % kept is 20 % of the rows dropped: test_recognition_with_gaps_and_noise's
    # setting without its noise, whose floor (0.9) applies all the more here.
    assert acc[(0.8, "subset")] >= 0.9


@pytest.mark.slow
def test_recognition_with_gaps_and_noise(uav):
    named, specs, _ = uav
    trajs = _trajectories(named, specs, 50, seed=3)
    rng = np.random.default_rng(4)
    hits = 0
    for t, X in trajs:
        obs = X + rng.uniform(-KAPPA / 3, KAPPA / 3, X.shape) / np.sqrt(3)
        drop = rng.random(len(X)) < 0.2
        drop[0] = False
        obs[drop] = np.nan
        hits += recognize(named, specs, obs).inferred == t
    assert hits / len(trajs) >= 0.9


def run(*args, stdin=None):
    return subprocess.run([SYMCTL, *args], capture_output=True, text=True, input=stdin)


@pytest.mark.cli
def test_recognize_pipeline_from_simulate(uav):
    _, _, paths = uav
    cand = [a for t in TARGETS for a in ("--candidate", f"{t}={paths[t]}")]
    sim = run("simulate", str(paths["a2"]), "--from", "0,0,0.05", "--seed", "1")
    assert sim.returncode == 0, sim.stderr
    r = run("recognize", "-", *cand, stdin=sim.stdout)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    final = lines[-1]
    assert final["final"] and final["inferred"] == "a2"
    per = lines[:-1]
    assert len(per) == len(sim.stdout.splitlines()) - 1
    assert all(abs(sum(s["posterior"].values()) - 1) < 1e-9 for s in per if s["inferred"])
    assert per[0]["restarted"]


@pytest.mark.cli
def test_mission_plan_command(uav):
    named, _, paths = uav
    ctl = [a for t in TARGETS for a in ("--controller", f"{t}={paths[t]}")]
    r = run("mission-plan", *ctl, "--position", "0,0,0.05", "--remaining", "a1,a2,a3,a4",
            "--end", "base", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert sorted(d["order"][:-1]) == ["a1", "a2", "a3", "a4"] and d["order"][-1] == "base"

    # the brute force over the 24 orders, with the costs from their
    # definitions (docs/mission.md), computed here: a controller's value at
    # the cell of a point (the cell by its index formula), a target's point
    # the centroid of its target cells
    def cell(a, p):
        g = a.grid
        j = np.floor((np.asarray(p, float) - g.lower) / g.width).astype(int)
        return int(np.ravel_multi_index(tuple(j), tuple(int(c) for c in g.counts)))

    def centroid(a):
        g = a.grid
        idx = np.array(np.unravel_index(np.flatnonzero(a.target & ~a.obstacle),
                                        tuple(int(c) for c in g.counts)))
        return (g.lower[:, None] + (idx + 0.5) * g.width[:, None]).mean(axis=1)

    def V(name, p):
        return float(named[name].controller.value[cell(named[name], p)])

    start = (0.0, 0.0, 0.05)
    pts = {t: centroid(named[t]) for t in ["a1", "a2", "a3", "a4"]}
    best = None
    for order in itertools.permutations(["a1", "a2", "a3", "a4"]):
        legs = [V(order[0], start)] + [V(b, pts[a]) for a, b in zip(order, order[1:])]
        legs.append(V("base", pts[order[-1]]))
        if best is None or sum(legs) < best[0]:
            best = (sum(legs), list(order) + ["base"], legs)
    assert d["cost"] == pytest.approx(best[0], rel=1e-12)
    assert d["order"] == best[1]
    assert [leg["cost"] for leg in d["legs"]] == pytest.approx(best[2], rel=1e-12)


@pytest.mark.cli
@pytest.mark.parametrize("csv_text, needle", [
    ("t,x,y\n0,0,0\n", "missing column"),
    ("t,x,y,z\n0,0,zero,0\n", "not a number"),
    ("t,x,y,z\n", "no observations"),
    ("", "no observations"),
    ("t,x,y,z\n0,,,\n1,nan,nan,nan\n", "no complete observation"),
    # a Monte Carlo CSV: several agents, not one
    ("run,step,t,x,y,z\n0,0,0,0,0,0.1\n1,0,0,1,1,0.1\n", "2 runs in the observations"),
])
def test_recognize_bad_input(uav, tmp_path, csv_text, needle):
    _, _, paths = uav
    f = tmp_path / "obs.csv"
    f.write_text(csv_text)
    r = run("recognize", str(f), "--candidate", f"a1={paths['a1']}",
            "--candidate", f"a2={paths['a2']}")
    assert_one_line_error(r, 2, needle)


@pytest.mark.cli
def test_bad_mission_input(uav, tmp_path):
    _, _, paths = uav
    other = tmp_path / "other.h5"
    assert run("synthesize", str(ROOT / "specs" / "tiny" / "uav-small.yaml"), "-o", str(other),
               "-q").returncode == 0
    r = run("recognize", "-", "--candidate", f"a1={paths['a1']}", "--candidate",
            f"x={other}", stdin="t,x,y,z\n0,0,0,0.05\n")
    assert r.returncode == 2 and "different grids" in r.stderr
    r = run("mission-plan", "--controller", f"a1={paths['a1']}", "--position", "0,0,0.05",
            "--remaining", "a1,a7")
    assert r.returncode == 2 and "unknown target" in r.stderr
    r = run("mission-plan", "--controller", f"a1={paths['a1']}", "--position", "9,9,9",
            "--remaining", "a1")
    assert r.returncode == 2 and "outside the domain" in r.stderr
    r = run("mission-plan", "--controller", f"a1{paths['a1']}", "--position", "0,0,0",
            "--remaining", "a1")
    assert r.returncode == 2 and "NAME=FILE" in r.stderr


def test_plan_order_without_a_finite_order_is_still_a_permutation():
    for n in (1, 2, 4):
        order, cost = plan_order(np.full(n, np.inf), np.full((n, n), np.inf), np.full(n, np.inf))
        assert sorted(order) == list(range(n)) and not np.isfinite(cost)
