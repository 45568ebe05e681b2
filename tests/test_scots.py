"""SCOTS v0.2's own examples, reproduced (specs/scots/).

* the boost DC-DC converter (a safety game): symctl's winning set has SCOTS's
  593,089 cells, from SCOTS's 3,782,927 transitions; its growth bound
  (``auto``) is the matrix of SCOTS's ``radius_post``; the affine fast path
  of the abstraction gives the same boxes as integrating every pair;
* the aircraft: SCOTS's hand-written growth bound is not one (a partial
  derivative above it; sampled trajectories leave its radius, none leave the
  radius of ``growth_bound: auto``, which the spec uses); with SCOTS's bound
  the abstraction has SCOTS's 4,689,263,004 transitions; the target decided
  by interval arithmetic contains SCOTS's hand-decided one, and every cell
  only symctl accepts satisfies the sink-rate constraint on its whole
  inflated cell (the winning sets, which need a minute and 1 GB, are
  compared in the benchmark: ``bench/run.py --only scots --full``);
* with a SCOTS checkout and g++ (``bench/scots.py``'s default, or
  ``$SYMCTL_SCOTS_DIR``): the maze and the converter built and run, their
  ``controller.scs`` equal to symctl's controllers cell by cell (and input by
  input for the safety game).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import symctl.abstraction as A
from conftest import ROOT
from symctl.abstraction import build_abstraction, input_grid, is_affine
from symctl.grid import Grid
from symctl.sets import region_mask
from symctl.spec import load_spec
from symctl.synthesis import count_transitions, synthesize

sys.path.insert(0, str(ROOT / "bench"))
import scots_files as SF  # noqa: E402  (bench/scots_files.py)

SCOTS = ROOT / "specs" / "scots"


@pytest.fixture(scope="module")
def dcdc():
    spec = load_spec(SCOTS / "dcdc.yaml")
    art, rep = synthesize(spec)
    return spec, art, rep


def test_dcdc_winning_set_is_scots(dcdc):
    spec, art, rep = dcdc
    assert rep.cells == 800 * 799 and rep.inputs == 2
    assert rep.transitions == 3_782_927  # SCOTS v0.2's count
    assert rep.safe_cells == 799 * 799  # the last x1 column reaches 1.55025 > 1.55
    assert rep.winning_cells == 593_089  # SCOTS v0.2's solve_invariance_game
    assert art.controller.winning.sum() == 593_089


def test_dcdc_grid_is_scots():
    """SCOTS's grid points: the multiples of eta in [1.15, 1.55] x [5.45,
    5.85] by its rounding rule; symctl's cell centres equal them."""
    g = Grid.from_states(load_spec(SCOTS / "dcdc.yaml").states)
    eta = 2.0 / 4e3

    def llround(x):  # C's llround: halves away from zero (Python's round: to even)
        return int(math.floor(x + 0.5)) if x >= 0 else -int(math.floor(-x + 0.5))

    for i, (lb, ub) in enumerate([(1.15, 1.55), (5.45, 5.85)]):
        no_l = llround(abs(lb) / eta + (0.5 - eta / 1e10))
        no_u = llround(abs(ub) / eta - (0.5 - eta / 1e10))
        assert g.counts[i] == no_u - no_l + 1
        centres = g.lower[i] + (np.arange(g.counts[i]) + 0.5) * g.width[i]
        np.testing.assert_allclose(centres, no_l * eta + np.arange(g.counts[i]) * eta,
                                   rtol=0, atol=1e-12)


def test_dcdc_growth_bound_is_scots_matrix():
    spec = load_spec(SCOTS / "dcdc.yaml")
    U = input_grid(spec.inputs)
    L = spec.growth_bound(U.T)
    xc, xl, rc, rl, ro = 70, 3, 0.005, 0.05, 1
    A1 = np.array([[-rl / xl, 0], [0, -1 / (xc * (ro + rc))]])
    A2 = np.array([[-(1 / xl) * (rl + ro * rc / (ro + rc)), (1 / xl) * ro / (5 * (ro + rc))],
                   [5 * (1 / xc) * ro / (ro + rc), -(1 / xc) * (1 / (ro + rc))]])
    for k, want in enumerate([A1, A2]):
        np.testing.assert_allclose(L[k], want, rtol=0, atol=1e-15)
        assert np.all(L[k] >= want)  # rounded outward


AFFINE_CASES = [
    ("x1: 2*x1 - x2 + u\n  x2: -x1*u + 3", True),
    ("x1: (1 - u)*(x1 + 1) + u*(2*x2)\n  x2: sin(u)*x1", True),
    ("x1: x1*x2\n  x2: x1", False),
    ("x1: sin(x1)\n  x2: x2", False),
    ("x1: abs(x1)\n  x2: x2", False),
    ("x1: 0*log(x1) + x2\n  x2: x1", False),  # log of a state: undefined at x1 <= 0
    ("x1: x2/u\n  x2: x1/(x2 + 4)", False),   # a divisor that reads a state
    ("x1: x2/u\n  x2: x1", True),             # a divisor that reads the input only
]


@pytest.mark.parametrize("dyn,affine", AFFINE_CASES)
def test_is_affine(dyn, affine):
    text = f"""\
symctl: 1
name: a
states:
  - {{name: x1, lower: 0, upper: 1, cells: 4}}
  - {{name: x2, lower: 0, upper: 1, cells: 4}}
inputs: [{{name: u, values: [1, 2]}}]
sampling_time: 0.1
dynamics:
  {dyn}
growth_bound: {{}}
target: [{{x1: [0, 0.5]}}]
"""
    spec = load_spec(text)
    assert is_affine(spec.dynamics_trees, spec.state_names) is affine


@pytest.mark.parametrize("name", ["dcdc-small", "dcdc"])
def test_affine_path_equals_integrating_every_pair(name):
    path = (ROOT / "specs" / "tiny" / f"{name}.yaml") if name != "dcdc" else SCOTS / "dcdc.yaml"
    spec = load_spec(path)
    fast = build_abstraction(spec)
    old = A.AFFINE
    try:
        A.AFFINE = False
        slow = build_abstraction(spec)
    finally:
        A.AFFINE = old
    assert np.array_equal(fast.valid, slow.valid)
    same = np.all((fast.off_lo == slow.off_lo) & (fast.ext == slow.ext), axis=2)
    # rounding may move a face across a cell boundary only where it lies
    # within the rounding allowance of it: never seen on these specs
    assert same.all(), np.argwhere(~same)[:5]


def test_affine_maps_agree_with_rk4_to_rounding():
    from symctl.abstraction import affine_maps
    from symctl.dynamics import rk4

    spec = load_spec(SCOTS / "dcdc.yaml")
    g = Grid.from_states(spec.states)
    U = input_grid(spec.inputs)
    mid = (g.lower + g.upper) / 2
    P1, c1, _, _, mag = affine_maps(spec, U, mid, g.upper - g.lower)
    rng = np.random.default_rng(0)
    X = g.lower + rng.random((2000, 2)) * (g.upper - g.lower)
    for k in range(U.shape[0]):
        want = rk4(spec.f, X.T, np.repeat(U[k][:, None], len(X), axis=1), spec.tau,
                   spec.substeps).T
        got = c1[k] + (X - mid) @ P1[k].T
        err = np.abs(got - want)
        tol = A.AFFINE_ULPS * np.finfo(float).eps * (mag[k] + np.abs(X))
        assert np.all(err <= tol), (err / tol).max()


# -- the aircraft --------------------------------------------------------------

@pytest.fixture(scope="module")
def aircraft():
    spec = load_spec(SCOTS / "aircraft.yaml")
    return spec, Grid.from_states(spec.states)


def test_aircraft_grid_and_inputs_are_scots(aircraft):
    spec, g = aircraft
    assert list(g.counts) == [362, 67, 335] and g.size == 8_125_090
    U = input_grid(spec.inputs)
    assert U.shape == (16, 2)
    np.testing.assert_allclose(g.lower + g.width / 2, [840 * 25 / 362, -3 * math.pi / 180, 0],
                               rtol=0, atol=1e-12)


@pytest.mark.slow
def test_aircraft_transitions_with_scots_bound_are_scots(aircraft):
    spec, _ = aircraft
    scots = load_spec(SF.aircraft_scots_l(spec.text))
    assert count_transitions(build_abstraction(scots)) == 4_689_263_004  # SCOTS v0.2's count


def test_scots_aircraft_bound_is_too_small_where_the_speed_is_lowest(aircraft):
    """dgam'/dv = 68.6 c/m + g cos(gam)/v^2 - T sin(a)/(m v^2): at the lowest
    speed of the domain, T = 0, a = 0 (c = 1.25), gam = 0 it exceeds SCOTS's
    L[1][0] = 0.002933 (the bound must hold over the whole domain, and
    beyond: solutions run outside it between samples)."""
    spec, g = aircraft
    v = g.lower[0]
    dfdv = 68.6 * 1.25 / 60000 + 9.81 / v**2
    assert dfdv > 0.0043 > 0.002933
    U = input_grid(spec.inputs)
    L = spec.growth_bound(U.T)  # auto
    assert np.all(L[:, 1, 0] >= dfdv)


def test_scots_aircraft_bound_fails_by_sampling_and_auto_holds(aircraft):
    """Trajectories from the corners of the cells (inflated by z) at the
    lowest speeds, with corner disturbances: |phi(x) - phi(c)| exceeds the
    radius of SCOTS's L in gam, never that of symctl's."""
    from symctl.dynamics import growth_radius

    spec, g = aircraft
    rng = np.random.default_rng(5)
    U = input_grid(spec.inputs)
    M, d = 20_000, 3
    j = rng.integers(0, g.counts, (M, d))
    j[:, 0] = rng.integers(0, 20, M)
    c = g.lower + (j + 0.5) * g.width
    r0 = g.width / 2 + spec.measurement_error
    x0 = c + rng.choice([-1.0, 1.0], (M, d)) * r0
    k = rng.integers(0, U.shape[0], M)
    w = (rng.choice([-1.0, 1.0], (M, d)) * spec.disturbance).T

    def rk4(x, disturbed, n=50):
        h = spec.tau / n
        wk = w if disturbed else 0.0
        for _ in range(n):
            k1 = spec.f(x, U[k].T) + wk
            k2 = spec.f(x + 0.5 * h * k1, U[k].T) + wk
            k3 = spec.f(x + 0.5 * h * k2, U[k].T) + wk
            k4 = spec.f(x + h * k3, U[k].T) + wk
            x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    dev = np.abs(rk4(x0.T, True) - rk4(c.T, False)).T
    for text, fails in ((SF.aircraft_scots_l(spec.text), True), (spec.text, False)):
        s = load_spec(text)
        L = s.growth_bound(U.T)
        rad = np.array([growth_radius(L[q], r0, s.disturbance, s.tau) for q in range(len(U))])
        out = dev > rad[k] * (1 + 1e-9)
        assert bool(out.any()) is fails
        if fails:
            assert out[:, 1].sum() > 100 and not out[:, [0, 2]].any()


def test_aircraft_target_contains_scots_and_every_extra_cell_is_sound(aircraft):
    """symctl's target (interval arithmetic over each cell inflated by z)
    contains every cell of SCOTS's hand-decided target; each cell only
    symctl accepts satisfies v sin(gam) >= -0.91 on its whole inflated cell
    (the minimum is at the corner of largest speed and steepest descent: v >
    0 and sin(gam) < 0 there), while SCOTS's bound, a linearization with the
    margin eta0/2 + z0 on the speed, rejects it."""
    spec, g = aircraft
    mine = region_mask(g, spec.targets, inner=True, margin=spec.measurement_error)
    theirs = SF.scots_aircraft_target(g)
    assert theirs.sum() > 30_000
    assert not (theirs & ~mine).any()
    extra = np.flatnonzero(mine & ~theirs)
    assert extra.size > 0
    j = np.array(np.unravel_index(extra, tuple(g.counts)))
    eta = [25 / 362, 3 * math.pi / 180 / 66]
    z = spec.measurement_error
    first = [840 * eta[0], -66 * eta[1]]
    for i0, i1 in zip(j[0], j[1]):
        v0 = first[0] + i0 * eta[0]
        g1 = first[1] + i1 * eta[1]
        v_hi, g_lo = v0 + eta[0] / 2 + z[0], g1 - eta[1] / 2 - z[1]
        assert math.sin(g_lo) < 0 < v_hi
        assert v_hi * math.sin(g_lo) >= -0.91 + 1e-12
        scots = v0 * math.sin(g1) - eta[0] / 2 - z[0] - v_hi * (eta[1] / 2 - z[1])
        assert scots < -0.91


# -- side by side with SCOTS itself -------------------------------------------

def _scots_dir():
    for d in (os.environ.get("SYMCTL_SCOTS_DIR"), ROOT.parent / "shared" / "anchors" / "scots-v0.2",
              "/work/shared/anchors/scots-v0.2"):
        if d and os.path.isfile(os.path.join(d, "src", "scots.hh")):
            return str(d)
    return None


def _run_scots(name, tmp_path):
    scots = _scots_dir()
    if scots is None or shutil.which("g++") is None:
        pytest.skip("no SCOTS v0.2 checkout or no g++ (set SYMCTL_SCOTS_DIR)")
    exe = tmp_path / name
    subprocess.run(["g++", "-O3", "-std=c++11", "-include", "limits", "-Isrc", "-Iutils",
                    f"examples/{name}/{name}.cc", "-o", str(exe)], cwd=scots, check=True,
                   capture_output=True)
    run = tmp_path / "run"
    run.mkdir()
    r = subprocess.run([str(exe)], cwd=run, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr  # SCOTS's examples return 1 on success
    return SF.parse_stdout(r.stdout), run / "controller.scs"


@pytest.mark.slow
def test_dcdc_cell_by_cell_against_scots(dcdc, tmp_path):
    from symctl import artifact

    _, art, rep = dcdc
    (win, trans), scs = _run_scots("dcdc", tmp_path)
    assert win == rep.winning_cells and trans == rep.transitions
    h5 = tmp_path / "dcdc.h5"
    artifact.save(h5, art)
    cmp = SF.compare_cells(str(h5), str(scs), "safety")
    assert cmp["same_cells"] and cmp["same_inputs"], cmp


@pytest.mark.slow
def test_maze_cell_by_cell_against_scots(tmp_path):
    from symctl import artifact

    art, rep = synthesize(load_spec(SCOTS / "vehicle.yaml"))
    (win, _), scs = _run_scots("vehicle", tmp_path)
    assert win == rep.winning_cells - rep.target_cells
    h5 = tmp_path / "vehicle.h5"
    artifact.save(h5, art)
    cmp = SF.compare_cells(str(h5), str(scs), "reach-avoid")
    assert cmp["same_cells"], cmp


def test_scots_index_order():
    """SCOTS's ids run the first dimension fastest; symctl's the last."""
    counts = [3, 4, 5]
    ids = np.arange(60)
    flat = SF.scots_to_flat(ids, counts)
    i0, i1, i2 = ids % 3, (ids // 3) % 4, ids // 12
    assert np.array_equal(flat, (i0 * 4 + i1) * 5 + i2)
    assert np.array_equal(np.sort(flat), ids)
