"""The two-UAV firefighting scenario (Section V) through `symctl mission-run`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error
import yaml

from symctl import artifact
from symctl.spec import Box

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")
TARGETS = ["a1", "a2", "a3", "a4", "base1", "base2"]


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
        sc["controllers"][t if t.startswith("base") else t.upper()] = str(out)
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


def _flown(out):
    return {u: np.loadtxt(out / f"flown-{u}.csv", delimiter=",", skiprows=1)
            for u in ("UAV1", "UAV2")}


def _step_of(events, u, ev):
    return [e["step"] for e in events if e["uav"] == u and e["event"] == ev][0]


@pytest.mark.slow
@pytest.mark.cli
def test_obstacles_never_entered(scenario):
    sc, lines, out = scenario
    base = artifact.load(sc["controllers"]["base1"])
    g = base.grid
    b = sc["dynamic_obstacle"]["box"]
    hdyn = g.box_mask(Box(tuple(tuple(b[k]) for k in ("x", "y", "z"))), inner=False)
    for u, X in _flown(out).items():
        c = g.locate(X)
        assert (c >= 0).all(), f"{u} left the domain"
        assert not base.obstacle[c].any(), f"{u} entered H0..H4"
        assert not hdyn[c].any(), f"{u} entered H_dyn"


@pytest.mark.slow
@pytest.mark.cli
def test_separation_at_every_step_take_off_and_landing_included(scenario):
    sc, lines, out = scenario
    events = lines[:-1]
    flown = _flown(out)
    pads = {u["name"]: np.asarray(u["start"], float) for u in sc["uavs"]}
    d_pads = float(np.linalg.norm(pads["UAV1"] - pads["UAV2"]))
    assert abs(d_pads - 0.1414) < 1e-3  # the set-up of the paper's run
    T = len(flown["UAV1"])
    assert len(flown["UAV2"]) == T
    # flown[t] is the position after step t: on the ground before the take-off
    # step and from the landing step on
    ground = {}
    for u in flown:
        t_off, t_land = _step_of(events, u, "take off"), _step_of(events, u, "landed")
        ground[u] = (np.arange(T) < t_off) | (np.arange(T) >= t_land)
        # it lands on its own pad and stays there
        assert np.allclose(flown[u][t_land:], pads[u]), f"{u} did not land on its pad"
        assert np.allclose(flown[u][:t_off], pads[u])
    d = np.linalg.norm(flown["UAV1"] - flown["UAV2"], axis=1)
    one_down = ground["UAV1"] | ground["UAV2"]
    both_fly = ~one_down
    assert both_fly.sum() > 50 and (ground["UAV1"] ^ ground["UAV2"]).sum() > 50
    assert d[both_fly].min() >= sc["kappa"], \
        f"separation {d[both_fly].min():.3f} < kappa while both fly"
    worst = int(np.argmin(np.where(one_down, d, np.inf)))
    assert d[one_down].min() >= d_pads - 1e-9, \
        f"step {worst}: {d[worst]:.3f} m from a teammate on the ground (pads: {d_pads:.3f} m)"
    final = lines[-1]
    assert final["on_own_pad"] == {"UAV1": True, "UAV2": True}
    assert final["separation"]["min_airborne"] == pytest.approx(d[both_fly].min(), abs=1e-5)


# The scenario in a fresh interpreter: numba's dispatchers at step 0 and at the
# end (every kernel module), with and without the warm-up.
PROBE = """
import json, sys
import yaml
from symctl import artifact, insertion, warmup
from symctl.scenario import run_mission
from symctl.spec import load_spec, parse_boxes

sc = yaml.safe_load(open(sys.argv[1]))
warm = sys.argv[2] == "1"
insertion.ENGINE = sys.argv[3] if sys.argv[3] != "auto" else None
named = {n: artifact.load(p) for n, p in sc["controllers"].items()}
specs = {n: load_spec(a.spec_text) for n, a in named.items()}
d = sc["dynamic_obstacle"]
(box,) = parse_boxes(d["box"], next(iter(named.values())).state_names)
at = {}

def on_step(step):
    if step == 0:
        at[0] = warmup.signatures()

res = run_mission(named, specs, sc["uavs"], sc["targets"], hold=sc["hold"], steps=sc["steps"],
                  seed=sc["seed"], kappa=sc["kappa"], initial_plan=sc["initial_plan"],
                  dynamic={"step": d["step"], "uav": d["uav"], "box": box}, warm_up=warm,
                  on_step=on_step)
end = warmup.signatures()
new = {k: [str(s) for s in v if s not in at[0][k]] for k, v in end.items() if v != at[0][k]}
ca = [e for e in res["events"] if e["component"] == "CA"]
print(json.dumps({"new": new, "ca": ca, "landed": res["summary"]["landed"]}))
"""


def _probe(sc_path, warm, engine="auto"):
    # numba's kernels, whose loading the warm-up is about (the ahead-of-time
    # compiled ones load nothing: the warm-up imports their module)
    r = subprocess.run([sys.executable, "-c", PROBE, str(sc_path), "1" if warm else "0", engine],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, SYMCTL_AOT="0"))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.slow
def test_ca_latency_per_controller_and_no_kernel_loaded_after_step_0(scenario, tmp_path):
    sc, lines, out = scenario
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(sc))
    res = _probe(p, warm=True)
    assert res["new"] == {}, f"compiled or loaded after step 0: {res['new']}"
    (ca,) = res["ca"]
    mine = {"A1", "A2", "A3", "A4", "base1"}  # UAV1's five controllers
    assert set(ca["latency_s"]) == set(ca["insertion_s"]) == mine
    for t in mine:
        assert 0 < ca["insertion_s"][t] <= ca["latency_s"][t]
    assert sum(ca["latency_s"].values()) <= ca["total_s"]
    assert ca["insertion_total_s"] == pytest.approx(sum(ca["insertion_s"].values()))
    # the new trajectory to the current target (the base) reaches it around H_dyn
    assert ca["target"] == "base1" and ca["reaches"]["base1"] == len(ca["trajectory"]) - 1
    # the warm-up covers the kernel engines too (small insertions such as
    # H_dyn run on numpy alone by default), and the check has teeth: without
    # the warm-up the insertion kernels load at t208
    assert _probe(p, warm=True, engine="pred")["new"] == {}
    cold = _probe(p, warm=False, engine="pred")
    assert any(k.startswith(("symctl.kernels.insertion", "symctl.rowsets"))
               for k in cold["new"]), cold["new"]


@pytest.mark.slow
@pytest.mark.cli
def test_cli_logs_the_warm_up_before_step_1_and_the_ca_latencies(scenario):
    sc, lines, _ = scenario
    events = lines[:-1]
    warm = [i for i, e in enumerate(events) if e["event"] == "warm-up"]
    assert {events[i]["uav"] for i in warm} == {"UAV1", "UAV2"}
    assert all(e["step"] == 0 for e in events[: max(warm) + 1])
    for i in warm:
        e = events[i]
        assert e["total_s"] == pytest.approx(e["kernels_s"] + e["controllers_s"])
    (ca,) = [e for e in events if e["component"] == "CA"]
    assert set(ca["latency_s"]) == {"A1", "A2", "A3", "A4", "base1"}
    assert ca["total_s"] >= max(ca["latency_s"].values()) > 0


@pytest.mark.cli
def test_mission_run_bad_input(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("controllers: {A1: nowhere.h5, base: nowhere.h5}\ntargets: [A1]\n"
                 "uavs: [{name: U, start: [0, 0, 0.05], takeoff: 0}]\n")
    r = run("mission-run", str(p))
    assert_one_line_error(r, 2, "does not exist")
    p.write_text("controllers: {}\nbogus: 1\n")
    r = run("mission-run", str(p))
    assert_one_line_error(r, 2, "unknown key")
    for uav, msg in [("{name: U, start: [0, 0], takeoff: 1}", "uavs[0].start"),
                     ("{name: U, start: [0, 0, 0], takeoff: -1}", "uavs[0].takeoff"),
                     ("{name: U, start: [0, 0, 0], takeoff: 1, base: nope}", "uavs[0].base"),
                     ("{name: U, start: [0, 0, 0]}", "missing key 'takeoff'"),
                     ("{name: U, start: [0, 0, 0], takeoff: 1, pad: 2}", "unknown key(s) pad")]:
        p.write_text(f"controllers: {{A1: a.h5, base: b.h5}}\ntargets: [A1]\nuavs: [{uav}]\n")
        r = run("mission-run", str(p))
        assert_one_line_error(r, 2, msg)


def _untimed(d):
    """Events and summaries without their timings (keys ending in _s)."""
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items() if not str(k).endswith("_s")}
    if isinstance(d, list):
        return [_untimed(v) for v in d]
    return d


@pytest.mark.slow
@pytest.mark.cli
def test_run_mission_api_equals_the_command_line(scenario, tmp_path):
    """symctl.run_mission gives the events, the final line and the files of
    `symctl mission-run`, timings aside; from the file or from the mapping."""
    import symctl

    sc, lines, out = scenario
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(sc))
    run = symctl.run_mission(p, tmp_path / "out")
    assert _untimed(run.events) == _untimed(lines[:-1])
    assert _untimed(dict(run.report)) == _untimed(lines[-1]) and run.report["final"] is True
    for name in ("flown-UAV1.csv", "flown-UAV2.csv", "predicted.json"):
        assert (tmp_path / "out" / name).read_bytes() == (out / name).read_bytes(), name
    assert _untimed(json.loads((tmp_path / "out" / "summary.json").read_text())) == \
        _untimed(json.loads((out / "summary.json").read_text()))
    assert {n: X.shape[1] for n, X in run.flown.items()} == {"UAV1": 3, "UAV2": 3}
    # the scenario as a mapping, its controllers opened already
    sc2 = dict(sc, controllers={n: symctl.open_controller(f) for n, f in sc["controllers"].items()})
    run2 = symctl.run_mission(sc2)
    assert _untimed(run2.events) == _untimed(run.events)
