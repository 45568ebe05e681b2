"""Measurement error ``z`` (SCOTS's semantics) and predicate sets (``where:``).

* the closed loop with measurement noise within ``z`` (uniform and worst
  corner) never hits an obstacle or leaves the domain (Monte Carlo, 1000 runs
  each, on specs/tiny/noisy-corridor.yaml), while the same spec synthesized
  without ``z`` and run with the same noise does fail: the check can fail;
* the abstraction's guarantee by sampling: for true states anywhere within
  ``z`` of a measured cell, the next true state *and* its next measurement
  land in the successor box;
* the inflated set masks against a brute-force oracle, the condition masks
  against exact point sampling (mpmath), periodic wrap-around included;
* files keep ``z``; insertions grow new obstacles by ``z``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mp_oracle as O
from symctl import artifact
from symctl.errors import SpecError
from symctl.grid import Grid
from symctl.insertion import obstacle_cells
from symctl.sets import region_mask
from symctl.simulation import simulate, summary, winning_starts
from symctl.spec import Box, load_spec, parse_boxes
from symctl.synthesis import synthesize

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "tiny" / "noisy-corridor.yaml"
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")


@pytest.fixture(scope="module")
def noisy():
    spec = load_spec(SPEC)
    art, rep = synthesize(spec)
    return spec, art, rep


def test_spec_reads_the_measurement_error(noisy):
    spec, art, _ = noisy
    assert spec.measurement_error.tolist() == [0.1, 0.08]
    assert art.abstraction.measurement_error.tolist() == [0.1, 0.08]
    # the radius holds the initial and the final z
    no_z = load_spec(SPEC.read_text().replace("measurement_error:", "# "))
    assert no_z.measurement_error.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("text,key,needle", [
    ("measurement_error: {x1: -0.1}", "measurement_error.x1", ">= 0"),
    ("measurement_error: {x3: 0.1}", "measurement_error.x3", "unknown state"),
    ("measurement_error: [0.1, 0.1]", "measurement_error", "a mapping"),
])
def test_bad_measurement_error(text, key, needle):
    src = SPEC.read_text().replace("measurement_error: {x1: 0.1, x2: 0.08}", text)
    with pytest.raises(SpecError) as ei:
        load_spec(src)
    assert ei.value.key == key and needle in str(ei.value)


@pytest.mark.slow
@pytest.mark.parametrize("noise", ["random", "worst-corner"])
def test_monte_carlo_with_measurement_noise(noisy, noise):
    spec, art, _ = noisy
    X = winning_starts(art, 1000, seed=11)
    tr = simulate(art, spec, X, steps=200, seed=5, disturbance="worst-corner", measurement=noise)
    s = summary(tr)
    assert s["obstacle_hits"] == 0 and s["domain_exits"] == 0, s
    assert s["reached"] == 1000 and s["cost_within_bound"], s
    # the noise was there: measured and true states differ by up to z, never more
    dev = np.abs(tr.measured - tr.states)
    z = spec.measurement_error
    ok = ~np.isnan(dev)
    assert ok.any()
    assert np.all(dev[ok].reshape(-1, 2) <= z * (1 + 1e-12) + 1e-12)
    assert np.nanmax(dev[..., 0]) > 0.5 * z[0]
    # the true state never lies in an obstacle cell, nor outside the domain
    c = tr.cells[tr.cells >= 0]
    assert not art.obstacle[c].any()


@pytest.mark.slow
def test_the_monte_carlo_detects_a_controller_that_ignores_z(noisy):
    spec, _, _ = noisy
    blind_spec = load_spec(SPEC.read_text().replace("measurement_error:", "# "))
    blind, _ = synthesize(blind_spec)
    blind.abstraction.measurement_error = spec.measurement_error.copy()  # the noise it ignores
    X = winning_starts(blind, 1000, seed=11)
    s = summary(simulate(blind, blind_spec, X, steps=200, seed=5, disturbance="worst-corner",
                         measurement="worst-corner"))
    assert s["obstacle_hits"] + s["domain_exits"] + s["no_symbol"] > 0, s


def test_successor_boxes_cover_true_and_measured_states(noisy):
    """Sampling the guarantee: a measurement in cell c, the true state x
    within z of it, any disturbance: the next true state and every next
    measurement of it lie in cells of c's successor box."""
    spec, art, _ = noisy
    ab, g = art.abstraction, art.grid
    rng = np.random.default_rng(0)
    z = spec.measurement_error
    n = 20000
    cells = rng.integers(0, g.size, n)
    uu = rng.integers(0, ab.n_inputs, n)
    lo = g.lower + g.unravel(cells).T * g.width
    xm = lo + rng.random((n, 2)) * g.width            # the measurement
    x = xm + rng.uniform(-1, 1, (n, 2)) * z            # the true state
    u = ab.inputs[uu]
    w = rng.uniform(-1, 1, (n, 2)) * spec.disturbance
    x1 = x + spec.tau * (u + w)                        # exact: f = u
    e1 = np.where(rng.random((n, 2)) < 0.5, -1, 1) * z
    checked = 0
    for k in range(n):
        blo, bext, ok = ab.successor_box(int(cells[k]), int(uu[k]))
        if not ok:
            continue
        for p in (x1[k], x1[k] + e1[k]):
            j = np.floor((p - g.lower) / g.width).astype(int)
            assert np.all((j >= blo) & (j < blo + bext)), (k, p, blo, bext)
        checked += 1
    assert checked > 5000


def test_artifact_keeps_z_and_old_files_read_as_zero(noisy, tmp_path):
    spec, art, _ = noisy
    p = tmp_path / "n.h5"
    artifact.save(p, art)
    back = artifact.load(p)
    assert back.abstraction.measurement_error.tolist() == [0.1, 0.08]
    import h5py

    with h5py.File(p, "a") as f:  # a file written before z existed
        del f["transitions/measurement_error"]
    assert artifact.load(p).abstraction.measurement_error.tolist() == [0.0, 0.0]
    # a file without z has no such dataset at all
    blind, _ = synthesize(load_spec(SPEC.read_text().replace("measurement_error:", "# ")))
    artifact.save(tmp_path / "b.h5", blind)
    with h5py.File(tmp_path / "b.h5", "r") as f:
        assert "measurement_error" not in f["transitions"]


def test_inserted_obstacles_grow_by_z(noisy):
    _, art, _ = noisy
    g = art.grid
    box = Box(bounds=((1.0, 1.2), (1.0, 1.2)))
    grown = obstacle_cells(art, [box])
    plain = g.box_mask(box, inner=False)
    assert (grown >= plain).all() and grown.sum() > plain.sum()
    assert (grown == g.box_mask(box, inner=False, margin=art.abstraction.measurement_error)).all()


# -- inflated box masks: brute force -------------------------------------------

@pytest.mark.property
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_box_masks_with_margin_match_brute_force(data):
    d = data.draw(st.integers(1, 2))
    counts = data.draw(st.lists(st.integers(1, 9), min_size=d, max_size=d))
    per = data.draw(st.lists(st.booleans(), min_size=d, max_size=d))
    g = Grid(lower=np.zeros(d), upper=np.array(counts, float) * 0.5, counts=np.array(counts),
             periodic=np.array(per), names=tuple(f"x{i}" for i in range(d)))
    quarter = st.integers(-8, 40).map(lambda k: k * 0.125)
    bounds = []
    for _ in range(d):
        a, b = sorted([data.draw(quarter), data.draw(quarter)])
        bounds.append((a, b))
    margin = np.array([data.draw(st.sampled_from([0.0, 0.125, 0.25, 0.6])) for _ in range(d)])
    for inner in (True, False):
        got = g.box_mask(bounds, inner, margin)
        # oracle: per dimension, the inflated closed cell vs the closed interval
        # (periodic dims: any shift by a period)
        want = np.ones(tuple(counts), bool)
        for i in range(d):
            j = np.arange(counts[i])
            clo, chi = j * 0.5 - margin[i], (j + 1) * 0.5 + margin[i]
            a, b = bounds[i]
            P = counts[i] * 0.5
            shifts = range(-100, 101) if per[i] else [0]
            if inner:
                if per[i] and b - a >= P:   # the whole circle
                    ok = np.ones(counts[i], bool)
                elif per[i]:
                    ok = np.zeros(counts[i], bool)
                    for s in shifts:
                        ok |= (clo + s * P >= a) & (chi + s * P <= b)
                    ok &= (chi - clo) <= P
                else:
                    ok = (clo >= a) & (chi <= b)
            else:
                ok = np.zeros(counts[i], bool)
                for s in shifts:
                    ok |= (clo + s * P <= b) & (chi + s * P >= a)
            sh = [1] * d
            sh[i] = -1
            want = want & ok.reshape(sh)
        assert (got == want.reshape(-1)).all(), (inner, bounds, margin, per)


# -- condition masks: exact sampling ---------------------------------------------

def _sample_check(g, box, z, inner_mask, outer_mask, rng, m=40):
    """Points of each inflated cell (wrapped in periodic dims): all satisfy the
    condition (and the box) in inner cells, none in cells outside the outer
    mask.  Exact truth from mpmath wherever float64 disagrees with what is
    expected, and for a random 10 % of the other points."""
    pred = box.where
    cells = np.flatnonzero(inner_mask | ~outer_mask)
    idx = g.unravel(cells).T
    lo = g.lower + idx * g.width - z
    hi = lo + g.width + 2 * z
    names = list(g.names)
    pts = lo[:, None, :] + rng.random((cells.size, m, g.ndim)) * (hi - lo)[:, None, :]
    pts[:, 0], pts[:, 1] = lo, hi
    per = g.periodic
    pts[..., per] = g.lower[per] + np.mod(pts[..., per] - g.lower[per], (g.upper - g.lower)[per])
    in_box = np.ones(pts.shape[:2], bool)
    for i, (a, b) in enumerate(box.bounds):
        in_box &= (pts[..., i] >= a) & (pts[..., i] <= b)
    inner = inner_mask[cells][:, None]
    with np.errstate(all="ignore"):
        fast = pred({n: pts[..., i] for i, n in enumerate(names)})
    assert not (inner & ~in_box).any()
    expect = np.broadcast_to(inner, fast.shape)
    todo = ((fast != expect) | (rng.random(fast.shape) < 0.1)) & in_box
    for c, j in zip(*np.nonzero(todo)):
        t = O.truth(pred.tree, dict(zip(names, map(float, pts[c, j]))))
        assert t is bool(expect[c, j]), (cells[c], pts[c, j], t)
    return int(in_box.sum())


SETS = """\
symctl: 1
name: sets
states:
  - {name: x, lower: 58, upper: 83, cells: 40}
  - {name: g, lower: -0.06, upper: 0.01, cells: 30}
  - {name: h, lower: -3.2, upper: 3.1, cells: 12, periodic: true}
inputs: [{name: u, values: [0]}]
sampling_time: 0.1
define:
  sink: x*sin(g)
dynamics: {x: u, g: u, h: u}
growth_bound: {}
measurement_error: {x: MZX, g: 0.0004, h: MZH}
target:
  - {x: [63, 75], g: [-0.0524, 0], where: "sink >= -0.91"}
  - {where: "cos(h) > 0.6 and x > 80"}
obstacles:
  - {where: ["x*sin(g) < -3", "not (h > 1)"]}
"""


@pytest.mark.parametrize("zx,zh", [(0.0, 0.0), (0.0125, 0.3)])
def test_condition_masks_by_exact_sampling(zx, zh):
    spec = load_spec(SETS.replace("MZX", str(zx)).replace("MZH", str(zh)))
    assert spec.targets[0].where.names == {"x", "g"}  # the definition is inlined
    g = Grid.from_states(spec.states)
    z = spec.measurement_error
    rng = np.random.default_rng(1)
    total = 0
    for sets in (spec.targets, spec.obstacles):
        for b in sets:
            inner = region_mask(g, [b], True, z)
            outer = region_mask(g, [b], False, z)
            assert not (inner & ~outer).any()
            assert inner.any() or b is spec.obstacles[0]
            assert (~outer).any()
            total += _sample_check(g, b, z, inner, outer, rng, m=20)
    assert total > 50_000


def test_condition_target_is_at_least_scots_hand_bound():
    """The aircraft's target condition: every cell SCOTS's hand-derived bound
    accepts is accepted by the interval evaluation too (it is sound and, on
    these cells, at least as tight)."""
    eta = [25 / 362, 3 * np.pi / 180 / 66]
    z = [0.0125, 0.0025 / 180 * np.pi]
    first = [840 * eta[0], -3 * np.pi / 180]
    n = (362, 67)
    text = f"""\
symctl: 1
name: a
states:
  - {{name: x0, lower: {first[0] - eta[0] / 2!r}, upper: {first[0] + (n[0] - 0.5) * eta[0]!r}, cells: 362}}
  - {{name: x1, lower: {first[1] - eta[1] / 2!r}, upper: {first[1] + (n[1] - 0.5) * eta[1]!r}, cells: 67}}
inputs: [{{name: u, values: [0]}}]
sampling_time: 0.25
dynamics: {{x0: u, x1: u}}
growth_bound: {{}}
measurement_error: {{x0: {z[0]!r}, x1: {z[1]!r}}}
target: [{{x0: [63, 75], x1: [-3*pi/180, 0], where: "x0*sin(x1) >= -0.91"}}]
"""
    spec = load_spec(text)
    g = Grid.from_states(spec.states)
    eta, z, first = np.array(eta), np.array(z), np.array(first)
    mine = region_mask(g, spec.targets, True, z).reshape(n)
    c0 = first[0] + np.arange(n[0]) * eta[0]
    c1 = first[1] + np.arange(n[1]) * eta[1]
    X0, X1 = np.meshgrid(c0, c1, indexing="ij")
    box_ok = ((63 <= X0 - eta[0] / 2 - z[0]) & (X0 + eta[0] / 2 + z[0] <= 75)
              & (-3 * np.pi / 180 <= X1 - eta[1] / 2 - z[1]) & (X1 + eta[1] / 2 + z[1] <= 0))
    c_ub0 = X0 + eta[0] / 2 + z[0]
    scots = box_ok & (-0.91 <= X0 * np.sin(X1) - eta[0] / 2 - z[0] - c_ub0 * (eta[1] / 2 - z[1]))
    assert scots.sum() > 1000
    miss = scots & ~mine
    assert not miss.any(), f"{int(miss.sum())} cells SCOTS accepts are not in the target"


def test_where_errors():
    base = SETS.replace("MZX", "0").replace("MZH", "0")
    cases = [
        (base.replace('where: "sink >= -0.91"', 'where: "u > 0"'), "target[0].where", "input"),
        (base.replace('where: "sink >= -0.91"', 'where: "sink + 1"'), "target[0].where",
         "expected a condition"),
        (base.replace('where: "sink >= -0.91"', "where: 3"), "target[0].where", "expected a condition"),
        (base.replace('where: "sink >= -0.91"', 'wher: "x > 1"'), "target[0].wher", "where"),
    ]
    for text, key, needle in cases:
        with pytest.raises(SpecError) as ei:
            load_spec(text)
        assert ei.value.key == key and needle in str(ei.value), str(ei.value)
    with pytest.raises(SpecError) as ei:
        parse_boxes([{"x": [0, 1], "where": "x > 0"}], ["x", "g", "h"])
    assert "sets of a spec only" in str(ei.value)


@pytest.mark.cli
def test_cli_simulate_with_measurement_noise(tmp_path):
    out = tmp_path / "n.h5"
    subprocess.run([SYMCTL, "synthesize", str(SPEC), "-o", str(out), "-q"], check=True)
    r = subprocess.run([SYMCTL, "simulate", str(out), "--runs", "50", "--seed", "3",
                        "--measurement-noise", "worst-corner", "--json"],
                       check=True, capture_output=True, text=True)
    s = json.loads(r.stdout)
    assert s["runs"] == 50 and s["obstacle_hits"] == 0 and s["domain_exits"] == 0
    r = subprocess.run([SYMCTL, "simulate", str(out), "--from", "0.5,0.5", "--seed", "3"],
                       check=True, capture_output=True, text=True)
    head = r.stdout.splitlines()[0].split(",")
    assert head[:6] == ["step", "t", "x1", "x2", "measured_x1", "measured_x2"]
