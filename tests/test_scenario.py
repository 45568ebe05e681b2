"""The two-UAV firefighting scenario (Section V) through `symctl mission-run`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from symctl import artifact
from symctl.spec import Box

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")
TARGETS = ["a1", "a2", "a3", "a4", "base"]


def run(*args):
    return subprocess.run([SYMCTL, *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    d = tmp_path_factory.mktemp("mission")
    sc = yaml.safe_load((ROOT / "specs" / "mission" / "firefighting.yaml").read_text())
    for t in TARGETS:
        out = d / f"uav-{t}.h5"
        r = run("synthesize", str(ROOT / "specs" / "uav" / f"{t}.yaml"), "-o", str(out), "-q")
        assert r.returncode == 0, r.stderr
        sc["controllers"]["base" if t == "base" else t.upper()] = str(out)
    p = d / "scenario.yaml"
    p.write_text(yaml.safe_dump(sc))
    out = d / "out"
    r = run("mission-run", str(p), "-o", str(out))
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    return sc, lines, out


@pytest.mark.slow
@pytest.mark.cli
def test_every_fire_served_and_both_land(scenario):
    sc, lines, _ = scenario
    final = lines[-1]
    assert final["final"] and final["all_served"]
    assert set(final["served"]) == set(sc["targets"])
    assert all(final["landed"].values())
    events = lines[:-1]
    comps = {(e["uav"], e["component"]) for e in events}
    # both UAVs ran plan recognition and mission replanning; UAV1 avoided H_dyn
    for u in ("UAV1", "UAV2"):
        assert (u, "PR") in comps and (u, "MP") in comps
    ca = [e for e in events if e["component"] == "CA"]
    assert ca and ca[0]["step"] == sc["dynamic_obstacle"]["step"] and ca[0]["uav"] == "UAV1"
    # no communication: each UAV skipped at least one target on its own inference
    assert {e["uav"] for e in events if e["event"] == "skip"} == {"UAV1", "UAV2"}
    # the team is cheaper than the paper's pre-computed single-UAV plan (Fig. 8a)
    assert final["total_cost"] < final["single_uav_plan_cost"]


@pytest.mark.slow
@pytest.mark.cli
def test_obstacles_never_entered_and_separation_kept(scenario):
    sc, lines, out = scenario
    base = artifact.load(sc["controllers"]["base"])
    g = base.grid
    b = sc["dynamic_obstacle"]["box"]
    hdyn = g.box_mask(Box(tuple(tuple(b[k]) for k in ("x", "y", "z"))), inner=False)
    flown = {u: np.loadtxt(out / f"flown-{u}.csv", delimiter=",", skiprows=1)
             for u in ("UAV1", "UAV2")}
    for u, X in flown.items():
        c = g.locate(X)
        assert (c >= 0).all(), f"{u} left the domain"
        assert not base.obstacle[c].any(), f"{u} entered H0..H4"
        assert not hdyn[c].any(), f"{u} entered H_dyn"
    events = lines[:-1]

    def at(u, ev):
        return [e["step"] for e in events if e["uav"] == u and e["event"] == ev][0]

    lo = max(at("UAV1", "take off"), at("UAV2", "take off"))
    hi = min(at("UAV1", "landed"), at("UAV2", "landed"))
    d = np.linalg.norm(flown["UAV1"][lo:hi] - flown["UAV2"][lo:hi], axis=1)
    assert d.min() >= sc["kappa"], f"separation {d.min():.3f} < kappa while both fly"


@pytest.mark.cli
def test_mission_run_bad_input(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("controllers: {A1: nowhere.h5}\ntargets: [A1]\nuavs: []\n")
    r = run("mission-run", str(p))
    assert r.returncode == 2 and "does not exist" in r.stderr
    p.write_text("controllers: {}\nbogus: 1\n")
    r = run("mission-run", str(p))
    assert r.returncode == 2 and "unknown key" in r.stderr
