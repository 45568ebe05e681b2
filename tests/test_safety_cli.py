"""Smoke runs of every subcommand on a safety controller (``objective:
safety``), as a user runs them: the installed console script in a
subprocess.

* ``synthesize`` reports the objective, the safe cells and the allowed pairs;
* ``info`` shows the objective and the permissive input sets;
* ``verify`` checks invariance, the permissive sets and the greatest fixpoint
  and passes after insertions;
* ``simulate`` runs (one run, a Monte Carlo batch, an injected obstacle)
  stay safe, report no target, and the CSV's modes are ``safe``/``running``;
* ``insert-obstacle`` in both modes gives the same patched controller (and
  says so), refuses ``--evaluate``;
* ``recognize`` and ``mission-plan`` refuse a safety controller (exit 2, one
  line); spec mistakes name the key.
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from conftest import ROOT
from symctl import artifact
from test_cli import SYMCTL, assert_one_line_error, symctl, write  # noqa: F401

pytestmark = pytest.mark.cli

SPEC = ROOT / "specs" / "tiny" / "dcdc-small.yaml"

FINITE = """\
symctl: 1
name: safety-finite
kind: finite
objective: safety
states: [a, b, c, d]
inputs: [stay, go]
transitions:
  a: {stay: [b], go: [c]}
  b: {stay: [a], go: [a, d]}
  c: {stay: [c, d]}
safe: [a, b, c]
"""


@pytest.fixture(scope="module")
def ctrl(tmp_path_factory):
    d = tmp_path_factory.mktemp("safety")
    out = d / "dcdc.h5"
    r = symctl("synthesize", SPEC, "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout), r


def _copy(src, tmp_path, name="c.h5"):
    dst = tmp_path / name
    shutil.copy(src, dst)
    return dst


def test_synthesize_reports_the_objective(ctrl):
    _, d, r = ctrl
    assert d["objective"] == "safety" and d["target_cells"] == 0
    assert 0 < d["winning_cells"] <= d["safe_cells"] < d["cells"]
    assert d["allowed_pairs"] >= d["winning_cells"]
    assert "winning cells" in r.stderr


def test_info(ctrl):
    out, d, _ = ctrl
    r = symctl("info", out)
    assert r.returncode == 0
    assert "objective       safety" in r.stdout and "allowed pairs" in r.stdout
    assert "target cells" not in r.stdout and "safe cells" in r.stdout
    j = json.loads(symctl("info", out, "--json").stdout)
    assert j["objective"] == "safety" and j["format_version"] == "1.2"
    assert j["winning_cells"] == d["winning_cells"] and j["allowed_pairs"] == d["allowed_pairs"]
    per = j["allowed_inputs_per_winning_cell"]
    assert 1 <= per["min"] <= per["mean"] <= per["max"] <= 2


def test_verify(ctrl):
    out, _, _ = ctrl
    r = symctl("verify", out, "-q")
    assert r.returncode == 0 and "invariance, permissive sets, greatest fixpoint" in r.stdout
    j = json.loads(symctl("verify", out, "--json", "-q").stdout)
    assert j["ok"] and j["objective"] == "safety" and j["maximal_checked"]


def test_verify_finds_a_crafted_input(ctrl, tmp_path):
    """An extra allowed input that leaves the winning set: exit 1, listed."""
    out, _, _ = ctrl
    p = _copy(out, tmp_path)
    a = artifact.load(p)
    A = a.controller.allowed
    W = a.controller.winning
    x = int(np.flatnonzero(W & ~A.all(axis=1))[0])  # a winning cell with a disallowed input
    u = int(np.flatnonzero(~A[x])[0])
    with h5py.File(p, "r+") as f:
        packed = f["controller/allowed"][()]
        packed[x, u // 8] |= 1 << (u % 8)
        f["controller/allowed"][...] = packed
    r = symctl("verify", p, "-q")
    assert r.returncode == 1 and f"cell {x} input {u}" in r.stdout, r.stdout


def test_simulate_one_run_and_csv(ctrl, tmp_path):
    out, _, _ = ctrl
    a = artifact.load(out)
    c = int(np.flatnonzero(a.controller.winning)[len(np.flatnonzero(a.controller.winning)) // 2])
    x = a.grid.centers(np.array([c]))[:, 0]
    start = ",".join(f"{v:.9g}" for v in x)
    r = symctl("simulate", out, "--from", start, "--steps", "25", "--seed", "1", "--json")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j == dict(j, objective="safety", steps=25, outcome="safe", stayed_safe=True)
    csv = tmp_path / "run.csv"
    r = symctl("simulate", out, "--from", start, "--steps", "25", "--seed", "1", "-o", csv)
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("step,t,x1,x2,measured_x1,measured_x2,u,cell,mode")
    assert len(rows) == 27 and rows[-1].endswith(",safe")
    assert {ln.rsplit(",", 1)[1] for ln in rows[1:-1]} == {"running"}


def test_simulate_monte_carlo_with_injection(ctrl, tmp_path):
    out, _, _ = ctrl
    r = symctl("simulate", out, "--runs", "300", "--steps", "30", "--seed", "2", "--json",
               "--disturbance", "worst-corner", "--measurement-noise", "worst-corner")
    j = json.loads(r.stdout)
    assert j["objective"] == "safety" and j["stayed_safe"] == 300 and j["unsafe"] == 0
    p = _copy(out, tmp_path)
    r = symctl("simulate", p, "--runs", "200", "--steps", "30", "--seed", "3", "--json",
               "--inject", "4:x1=1.25:1.27,x2=5.7:5.72", "--persist")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["unsafe"] == j["obstacle_hits"] == j["domain_exits"] == 0
    assert j["stayed_safe"] + j["lost_symbol_at_injection"] == 200
    # (a box that leaves most of the winning set: the runs that keep their
    # symbol are there to stay safe; a box that empties it left none.  With
    # this seed one run's true state lies in the new obstacle's cells at the
    # injection while its measured cell keeps a symbol: it is lost, not an
    # obstacle hit, which it was counted as before)
    assert j["stayed_safe"] > 0 and j["lost_symbol_at_injection"] > 0
    assert j["insertions"][0]["obstacle_cells"] > 0
    assert symctl("verify", p, "-q").returncode == 0  # the persisted patch


def test_insert_obstacle_both_modes_are_the_same(ctrl, tmp_path):
    out, _, _ = ctrl
    res = {}
    for mode in ("stopgap", "optimal"):
        p = _copy(out, tmp_path, f"{mode}.h5")
        r = symctl("insert-obstacle", p, "--box", "x1=1.2:1.25,x2=5.7:5.75", "--mode", mode)
        assert r.returncode == 0, r.stderr
        assert "safety controller" in r.stderr and "the same in both modes" in r.stderr
        j = json.loads(symctl("insert-obstacle", p, "--box", "x1=1.45:1.5", "--mode", mode,
                              "--json", "-q").stdout)
        assert j["lost_symbol"] > 0 and j["pairs_removed"] >= j["lost_symbol"]
        assert symctl("verify", p, "-q").returncode == 0
        res[mode] = artifact.load(p)
        info = json.loads(symctl("info", p, "--json").stdout)
        assert [h["mode"] for h in info["insertions"]] == [mode, mode]
    assert np.array_equal(res["stopgap"].controller.allowed, res["optimal"].controller.allowed)
    r = symctl("insert-obstacle", _copy(out, tmp_path), "--box", "x1=1.2:1.25", "--evaluate")
    assert_one_line_error(r, 2, "--evaluate", "safety controller")


def test_recognize_and_mission_plan_refuse(ctrl, tmp_path):
    out, _, _ = ctrl
    r = symctl("mission-plan", "--controller", f"A={out}", "--position", "1.3,5.6",
               "--remaining", "A")
    assert_one_line_error(r, 2, "controller A", "safety controller")
    obs = write(tmp_path / "obs.csv", "t,x1,x2\n0,1.3,5.6\n1,1.31,5.61\n")
    r = symctl("recognize", obs, "--candidate", f"A={out}", "-q")
    assert_one_line_error(r, 2, "safety controller")


def test_finite_safety_game(tmp_path):
    spec = write(tmp_path / "f.yaml", FINITE)
    out = tmp_path / "f.h5"
    j = json.loads(symctl("synthesize", spec, "-o", out, "--json", "-q").stdout)
    # a <-> b by "stay" forever; c may reach the unsafe d; b's "go" too
    assert j["winning_cells"] == 2 and j["allowed_pairs"] == 2
    assert symctl("verify", out, "-q").returncode == 0
    r = symctl("insert-obstacle", out, "--state", "b", "--json", "-q")
    j = json.loads(r.stdout)
    assert j["lost_symbol"] == 2 and j["obstacle_cells"] == 1
    assert json.loads(symctl("info", out, "--json").stdout)["winning_cells"] == 0
    assert symctl("verify", out, "-q").returncode == 0


@pytest.mark.parametrize("edit, key, needle", [
    (("safe:\n  - {x1: [1.16, 1.54], x2: [5.46, 5.84]}\n", "target:\n  - {x1: [1.2, 1.3]}\n"),
     "target", "no target"),
    (("safe:\n  - {x1: [1.16, 1.54], x2: [5.46, 5.84]}\n", ""), "safe", "missing required key"),
    (("growth_bound: auto\n", "growth_bound: auto\ncost: 2\n"), "cost", "no running cost"),
    (("objective: safety\n", "objective: safe\n"), "objective", "expected one of"),
])
def test_spec_mistakes_name_the_key(tmp_path, edit, key, needle):
    text = SPEC.read_text()
    assert edit[0] in text
    spec = write(tmp_path / "s.yaml", text.replace(edit[0], edit[1]))
    r = symctl("synthesize", spec, "-o", tmp_path / "s.h5")
    assert_one_line_error(r, 2, f"{key}:", needle)
    assert not (tmp_path / "s.h5").exists()


def test_reach_avoid_spec_with_safe_is_refused(tmp_path):
    text = (ROOT / "specs" / "tiny" / "demo.yaml").read_text() + \
        "safe:\n  - {x1: [0, 1]}\n"
    r = symctl("synthesize", write(tmp_path / "s.yaml", text), "-o", tmp_path / "s.h5")
    assert_one_line_error(r, 2, "safe:", "objective: safety")
