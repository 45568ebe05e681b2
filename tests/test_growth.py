"""``growth_bound: auto`` (symctl.growth, symctl.derivative).

* the symbolic derivatives agree with mpmath's numerical differentiation of
  the exact function, for every differentiable function of the language;
* on SCOTS's maze (specs/scots/vehicle.yaml) L(u) equals the example's hand
  formula |u1| sqrt(tan(u2)^2/4 + 1) to 1e-12 and the winning set equals the
  one of the hand formula (48,018 cells besides the 140 targets, SCOTS's
  count);
* soundness by sampling, >= 10^5 samples each on the maze, the paper's 4-D
  vehicle and SCOTS's aircraft: J_ii(x) <= L_ii(u) and |J_ij(x)| <= L_ij(u)
  at random x of the a-priori enclosure, and end to end
  |phi(tau, x) - phi(tau, c)| <= r(tau) for x within r0 of c, under random
  disturbances, integrated finely; the enclosure itself holds every sampled
  trajectory.
"""

from __future__ import annotations

from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

import mp_oracle as O
from symctl.abstraction import input_grid
from symctl.derivative import diff
from symctl.dynamics import growth_radius
from symctl.errors import SpecError
from symctl.expr import compile_expr, eval_tree
from symctl.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = 100_000

AIRCRAFT = """\
symctl: 1
name: scots-aircraft-dynamics
description: SCOTS v0.2 aircraft landing (examples/aircraft), its grid and inputs
states:
  - {name: x0, lower: 840*25/362 - 25/362/2, upper: 840*25/362 + 361.5*25/362, cells: 362}
  - {name: x1, lower: -3*pi/180 - 3*pi/180/66/2, upper: 3*pi/180/66/2, cells: 67}
  - {name: x2, lower: -56/334/2, upper: 56 + 56/334/2, cells: 335}
inputs:
  - {name: u0, values: [0, 32000]}
  - {name: u1, values: [0, 9/8*pi/180, 18/8*pi/180, 27/8*pi/180, 36/8*pi/180, 45/8*pi/180,
                        54/8*pi/180, 63/8*pi/180]}
sampling_time: 0.25
integration: {substeps: 5}
define:
  c: 1.25 + 4.2*u1
dynamics:
  x0: (u0*cos(u1) - (2.7 + 3.08*c**2)*x0**2 - 60000*9.81*sin(x1)) / 60000
  x1: (u0*sin(u1) + 68.6*c*x0**2 - 60000*9.81*cos(x1)) / (60000*x0)
  x2: x0*sin(x1)
disturbance: {x0: 0.108, x1: 0.002}
measurement_error: {x0: 0.0125, x1: 0.0025/180*pi, x2: 0.05}
growth_bound: auto
target: [{x0: [63, 75], x1: [-3*pi/180, 0], x2: [0, 2.5], where: "x0*sin(x1) >= -0.91"}]
"""


def spec_of(name):
    if name == "maze":
        return load_spec(ROOT / "specs" / "scots" / "vehicle.yaml")
    if name == "vehicle":
        text = (ROOT / "specs" / "vehicle.yaml").read_text()
        head, rest = text.split("\ngrowth_bound:", 1)
        tail = rest[rest.index("\ntarget:"):]
        return load_spec(head + "\ngrowth_bound: auto" + tail)
    return load_spec(AIRCRAFT)


# -- the differentiator -------------------------------------------------------

DIFF_CASES = [
    "x*y + x/y - x**3 + y**-2", "sin(x)*cos(y) + tan(x/3)", "asin(x/4) + acos(y/4) + atan(x*y)",
    "atan2(y, x) + hypot(x, y)", "sinh(x/3) + cosh(y/3) + tanh(x*y)", "exp(x/4)*log(y**2 + 1)",
    "log10(x**2 + 2) + sqrt(y**2 + 1)", "abs(x - 0.3)*y", "min(x, y) + max(x, 2*y, 0.5)",
    "clip(x, -1, 1)*y", "x**y**0.5 if False else (x**2 + 1)**(y/3)", "-(x**2) + +y",
    "mod(3, 2)*x + floor(2.5)*y + sign(-1)*x",
]


@pytest.mark.parametrize("text", DIFF_CASES)
def test_derivatives_match_mpmath(text):
    if " if " in text:
        text = text.split(" if ")[1].split(" else ")[1]
    t = compile_expr(text, ["x", "y"]).tree
    rng = np.random.default_rng(len(text))
    pts = rng.uniform(-3, 3, (60, 2))
    for v in ("x", "y"):
        dt = diff(t, v)
        checked = 0
        for px, py in pts:
            env = {"x": px, "y": py}
            got = eval_tree(dt, env)
            if any(abs(a - b) < 1e-3 for a, b in ((px, py), (px, 2 * py), (px, 0.5), (px, 0.3),
                                                   (px, 1), (px, -1))) or not np.isfinite(got):
                continue  # kinks of abs/min/max/clip, poles
            f = (lambda s: O.value(t, {"x": s, "y": py})) if v == "x" else \
                (lambda s: O.value(t, {"x": px, "y": s}))
            at = px if v == "x" else py
            try:
                want = mp.diff(f, mp.mpf(at))
            except (TypeError, ValueError):
                continue
            assert abs(got - float(want)) <= 1e-9 * (1 + abs(float(want))), (text, v, px, py)
            checked += 1
        # every case is defined and differentiable on [-3, 3]^2 but on lines
        # (the kinks and x/y's pole at y = 0): the kink bands skipped above
        # cover about 0.2 % of the square, so a skipped point is rare; require
        # nine in ten of the points drawn
        assert checked >= 0.9 * len(pts), f"{text}, d/d{v}: only {checked} of {len(pts)} checked"


def test_discontinuous_dynamics_are_rejected():
    text = (ROOT / "specs" / "scots" / "vehicle.yaml").read_text()
    bad = text.replace("x3: u1 * tan(u2)", "x3: u1 * floor(x1)")
    with pytest.raises(SpecError) as ei:
        load_spec(bad)
    assert ei.value.key == "dynamics.x3" and "discontinuous in x1" in str(ei.value)
    # on inputs they are fine
    load_spec(text.replace("x3: u1 * tan(u2)", "x3: sign(u1) * tan(u2)"))


def test_blow_up_is_reported():
    text = (ROOT / "specs" / "scots" / "vehicle.yaml").read_text()
    bad = text.replace("x3: u1 * tan(u2)", "x3: exp(x3**2) * 100").replace("sampling_time: 0.3",
                                                                            "sampling_time: 30")
    with pytest.raises(SpecError) as ei:
        load_spec(bad)
    assert ei.value.key == "growth_bound" and "cannot enclose" in str(ei.value)
    with pytest.raises(SpecError) as ei:
        load_spec(text.replace("growth_bound: auto", "growth_bound: automatic"))
    assert "expected 'auto'" in str(ei.value)


AFFINE = """\
symctl: 1
name: affine
states:
  - {name: a, lower: -1, upper: 2, cells: 6}
  - {name: b, lower: 0, upper: 1, cells: 5}
inputs:
  - {name: u, values: [-1, 0, 0.5, 2]}
sampling_time: 0.2
dynamics:
  a: -0.5*a + 0.3*u*b + 1/(3 + u)
  b: 0.2*(u - 1)*a - 0.4*b*u**2
disturbance: {a: 0.01, b: 0}
growth_bound: auto
target:
  - {a: [0, 1], b: [0, 1]}
"""


@pytest.mark.parametrize("text", [AFFINE, (ROOT / "specs" / "scots" / "dcdc.yaml").read_text()])
def test_affine_jacobian_skips_the_enclosure_with_the_same_bound(text):
    """A Jacobian that reads no state: L over the domain (the shortcut) is
    the same doubles as L over the a-priori enclosure; a field that is not
    affine takes the enclosure."""
    spec = load_spec(text)
    gb = spec.growth_bound
    assert gb.state_free
    U = input_grid(spec.inputs).T
    L_short = gb(U)
    L_encl = gb._compute(U)[0]
    np.testing.assert_array_equal(L_short, L_encl)
    assert not spec_of("maze").growth_bound.state_free


def test_affine_field_undefined_at_an_input_is_reported():
    with pytest.raises(SpecError) as ei:
        load_spec(AFFINE.replace("1/(3 + u)", "1/(2 + u)").replace("[-1, 0, 0.5, 2]",
                                                                   "[-2, 0, 0.5, 2]"))
    assert ei.value.key == "growth_bound" and "not defined everywhere" in str(ei.value)


# -- the maze -----------------------------------------------------------------

def test_maze_equals_scots_hand_formula():
    spec = spec_of("maze")
    U = input_grid(spec.inputs)
    L = spec.growth_bound(U.T)
    c = np.abs(U[:, 0]) * np.sqrt(np.tan(U[:, 1]) ** 2 / 4 + 1)
    want = np.zeros_like(L)
    want[:, 0, 2] = want[:, 1, 2] = c
    np.testing.assert_allclose(L, want, rtol=0, atol=1e-12)
    assert np.all(L >= want)  # rounded outward


@pytest.mark.slow
def test_maze_winning_set_is_scots(tmp_path):
    from symctl.synthesis import synthesize

    auto = spec_of("maze")
    art, rep = synthesize(auto)
    assert rep.target_cells == 140
    assert rep.winning_cells - rep.target_cells == 48_018  # SCOTS v0.2's count
    text = (ROOT / "specs" / "scots" / "vehicle.yaml").read_text().replace(
        "growth_bound: auto",
        "growth_bound:\n  x1: {x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}\n"
        "  x2: {x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}")
    hand, _ = synthesize(load_spec(text))
    assert (np.isfinite(hand.controller.value) == np.isfinite(art.controller.value)).all()
    assert (hand.controller.input == art.controller.input).all()


# -- soundness by sampling ----------------------------------------------------

def _grid_cells(spec, rng, n):
    lo = np.array([s.lower for s in spec.states])
    hi = np.array([s.upper for s in spec.states])
    cnt = np.array([s.count for s in spec.states])
    w = (hi - lo) / cnt
    j = rng.integers(0, cnt, (n, len(cnt)))
    return lo + (j + 0.5) * w, w


def _rk4(f, x, u, w, tau, n, path=None):
    """RK4 with the disturbance ``w[k % len(w)]`` on substep ``k``; the
    states after each substep appended to ``path`` when given."""
    h = tau / n
    for k in range(n):
        wk = w[k % w.shape[0]]
        k1 = f(x, u) + wk
        k2 = f(x + 0.5 * h * k1, u) + wk
        k3 = f(x + 0.5 * h * k2, u) + wk
        k4 = f(x + h * k3, u) + wk
        x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
        if path is not None:
            path.append(x)
    return x


@pytest.mark.slow
@pytest.mark.parametrize("name", ["maze", "vehicle", "aircraft"])
def test_auto_growth_bound_is_sound_by_sampling(name):
    spec = spec_of(name)
    gb = spec.growth_bound
    names = spec.state_names
    d = len(names)
    U = input_grid(spec.inputs)
    L = gb(U.T)
    elo, ehi = gb.enclosure(U.T)
    rng = np.random.default_rng(2024)

    # 1. the Jacobian at random points of the enclosure, evaluated from the
    #    derivative trees, themselves checked against central differences of f
    k = rng.integers(0, U.shape[0], SAMPLES)
    x = elo[k] + rng.random((SAMPLES, d)) * (ehi[k] - elo[k])
    u = U[k]
    env = {n: x[:, i] for i, n in enumerate(names)}
    env.update({n: u[:, j] for j, n in enumerate(spec.input_names)})
    violations = 0
    for i in range(d):
        for j in range(d):
            t = gb.derivs.get((i, j))
            J = np.zeros(SAMPLES) if t is None else np.broadcast_to(eval_tree(t, env), (SAMPLES,))
            bound = L[k, i, j]  # no tolerance: L is rounded outward
            violations += int((J > bound).sum()) if i == j else int((np.abs(J) > bound).sum())
    assert violations == 0
    h = 1e-6 * np.maximum(1.0, np.abs(x[:200]))
    for j in range(d):
        e = np.zeros((200, d))
        e[:, j] = h[:, j]
        fd = (spec.f((x[:200] + e).T, u[:200].T) - spec.f((x[:200] - e).T, u[:200].T)) / (2 * h[:, j])
        for i in range(d):
            t = gb.derivs.get((i, j))
            J = np.zeros(200) if t is None else np.broadcast_to(
                eval_tree(t, {**{n: x[:200, q] for q, n in enumerate(names)},
                              **{n: u[:200, q] for q, n in enumerate(spec.input_names)}}), (200,))
            np.testing.assert_allclose(J, fd[i], rtol=1e-5, atol=1e-6 * (1 + np.abs(fd[i]).max()))

    # 2. end to end: |phi(tau, x) - phi(tau, c)| <= r(tau), r0 = eta/2 + z.
    #    Start points: a third at corners of the start box (where the
    #    deviation is largest), the rest inside; disturbances: a third
    #    random pieces, a third a constant corner of W, a third bang-bang
    #    between opposite corners (where the growth bound's w-term is tight)
    c, width = _grid_cells(spec, rng, SAMPLES)
    z = spec.measurement_error
    r0 = width / 2 + z
    x0 = c + rng.uniform(-1, 1, (SAMPLES, d)) * r0
    corner = rng.random(SAMPLES) < 1 / 3
    x0[corner] = c[corner] + rng.choice([-1.0, 1.0], (int(corner.sum()), d)) * r0
    k = rng.integers(0, U.shape[0], SAMPLES)
    u = U[k]
    n_sub = 40
    wmax = spec.disturbance[None, :, None]
    wpieces = rng.uniform(-1, 1, (8, d, SAMPLES)) * wmax
    mode = rng.integers(0, 3, SAMPLES)
    sign = rng.choice([-1.0, 1.0], (1, d, SAMPLES))
    flip = np.where(np.arange(8) % 2 == 0, 1.0, -1.0)[:, None, None]
    wpieces = np.where(mode == 1, sign * wmax, wpieces)
    wpieces = np.where(mode == 2, sign * flip * wmax, wpieces)
    path = []
    with np.errstate(all="ignore"):
        xt = _rk4(spec.f, x0.T, u.T, wpieces, spec.tau, n_sub, path).T
        ct = _rk4(spec.f, c.T, u.T, np.zeros((1, d, 1)), spec.tau, n_sub).T
    radius = np.array([growth_radius(L[q], r0, spec.disturbance, spec.tau) for q in range(U.shape[0])])
    dev = np.abs(xt - ct)
    assert np.isfinite(dev).all()
    # (1e-9: the error of the fine RK4 solutions themselves)
    assert np.all(dev <= radius[k] + 1e-9), np.max(dev - radius[k])
    # every sampled trajectory lies in the enclosure of its input at every
    # substep of [0, tau], not only at its end
    for xs in path:
        xs = xs.T
        assert np.all((xs >= elo[k]) & (xs <= ehi[k]))


def test_aircraft_bound_resembles_scots_helper():
    """SCOTS's aircraft hard-codes L from its helper (vnodelp over one
    enclosure for all inputs); symctl encloses per input, so its entries come
    out near them (within 15 %), smaller or larger with the input."""
    spec = spec_of("aircraft")
    U = input_grid(spec.inputs)
    L = spec.growth_bound(U.T)
    u1 = U[:, 1]
    scots = np.zeros_like(L)
    scots[:, 0, 0] = -0.00191867 * (2.7 + 3.08 * (1.25 + 4.2 * u1) ** 2)
    scots[:, 0, 1] = 9.81
    scots[:, 1, 0] = 0.002933 + 0.004802 * u1
    scots[:, 1, 1] = 0.003623
    scots[:, 2, 0] = 0.07483
    scots[:, 2, 1] = 83.22
    assert np.all(L[:, 0, 0] < 0)  # a negative diagonal, as SCOTS's
    for i, j in [(0, 0), (0, 1), (2, 0), (2, 1)]:
        np.testing.assert_allclose(L[:, i, j], scots[:, i, j], rtol=0.15)


# -- auto-per-class -----------------------------------------------------------

def _per_class_spec(name):
    if name == "maze":
        text = (ROOT / "specs" / "scots" / "vehicle.yaml").read_text()
        return load_spec(text.replace("growth_bound: auto", "growth_bound: auto-per-class"))
    text = (ROOT / "specs" / "tiny" / f"{name}.yaml").read_text()
    head, rest = text.split("\ngrowth_bound:", 1)
    return load_spec(head + "\ngrowth_bound: auto-per-class" + rest[rest.index("\ntarget"):])


def test_growth_radius_batch_bounds_like_the_single_one():
    from symctl.dynamics import growth_radius_batch

    rng = np.random.default_rng(5)
    P, d = 300, 4
    L = rng.uniform(0, 2, (P, d, d)) * (rng.random((P, d, d)) < 0.6)
    for p in range(P):
        np.fill_diagonal(L[p], rng.uniform(-3, 3, d))
    r0, w = rng.uniform(0, 1, d), rng.uniform(0, 0.5, d)
    got = growth_radius_batch(L, r0, w, 0.4)
    one = np.array([growth_radius(L[p], r0, w, 0.4) for p in range(P)])
    # both are upper bounds of the same exact radius, equal to rounding
    np.testing.assert_allclose(got, one, rtol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["maze", "vehicle-small"])
def test_per_class_bound_is_sound_by_sampling(name):
    """Per class of cells: J within L over the class's enclosure; L never
    above the per-input bound; the abstraction by trajectory sampling."""
    import test_abstraction as TA
    from symctl.abstraction import build_abstraction, subgrid_coords

    spec = _per_class_spec(name)
    gb = spec.growth_bound
    assert gb.per_class
    ab = build_abstraction(spec)
    g = ab.grid
    U = ab.inputs
    rng = np.random.default_rng(9)
    coords = subgrid_coords(g.counts, ab.dep_dims)
    n = 20000
    kc = rng.integers(0, coords.shape[0], n)
    ku = rng.integers(0, U.shape[0], n)
    centres = g.lower + (coords[kc] + 0.5) * g.width
    dep = np.zeros(g.ndim, bool)
    dep[ab.dep_dims] = True
    r0 = g.width / 2 + 1e-10 * g.width + spec.measurement_error
    bl, bh = gb.initial_boxes(centres, np.where(dep, r0, np.inf))
    Lp, elo, ehi = gb.bound(bl, bh, U[ku].T)
    Lg = gb(U.T)[ku]
    assert np.all(Lp <= Lg + 1e-12 * (1 + np.abs(Lg)))
    assert (Lp < Lg - 1e-9).any()  # it is tighter somewhere
    names = spec.state_names
    x = elo + rng.random(elo.shape) * (ehi - elo)
    env = {n_: x[:, i] for i, n_ in enumerate(names)}
    env.update({n_: U[ku][:, j] for j, n_ in enumerate(spec.input_names)})
    for (i, j), t in gb.derivs.items():
        J = np.broadcast_to(eval_tree(t, env), (n,))
        assert np.all(J <= Lp[:, i, j]) if i == j else np.all(np.abs(J) <= Lp[:, i, j])
    viol, slack, m, pairs, x1, bad = TA.check_sound(spec, ab, 100_000, seed=77)
    assert viol == 0, f"{viol} of {m} sampled end states leave their successor boxes"
