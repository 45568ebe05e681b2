"""Grids, cell sets and point location (symctl.grid).

Proves against brute force over cell corners:

* ``box_mask(box, inner=True)`` is the set of cells whose closed box lies in
  the closed target box; ``inner=False`` the cells whose closed box meets it
  (touching included);
* periodic dimensions read boxes modulo the period (as sets on the
  circle): boxes a period long or longer cover every cell, unbounded
  dimensions cover every cell;
* a margin (the measurement error) only shrinks the inner set and grows
  the outer one;
* ``locate`` maps a point to the cell that contains it and to -1 outside.

Grids in the property tests have dyadic widths and integer lower bounds, and
boxes/points dyadic coordinates: every face, every box end and every shift
by a period is then exactly representable, so the brute force can compare
exactly (and "touching" means exactly touching).
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from conftest import make_grid, prop_settings
from symctl.grid import Grid
from symctl.spec import Box

INF = math.inf


# ---------------------------------------------------------------- brute force
def faces(g, i):
    """Faces of dimension i as the grid defines its cells: lower + j*width."""
    return [g.lower[i] + j * g.width[i] for j in range(int(g.counts[i]) + 1)]


def brute_interval(g, i, lo, hi, inner):
    """Cells along dim i inside (inner) / meeting (outer) the closed [lo, hi]."""
    n = int(g.counts[i])
    f = faces(g, i)
    P = g.upper[i] - g.lower[i]
    if g.periodic[i]:
        # sets on the circle: a closed interval of a period or more is all of it
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi - lo >= P:
            return set(range(n))
        ks = range(int(math.floor((lo - g.upper[i]) / P)) - 2,
                   int(math.ceil((hi - g.lower[i]) / P)) + 3)
    else:
        ks = [0]
    out = set()
    for j in range(n):
        for k in ks:
            a, b = f[j] + k * P, f[j + 1] + k * P
            if (inner and lo <= a and b <= hi) or (not inner and a <= hi and b >= lo):
                out.add(j)
    return out


def brute_mask(g, bounds, inner):
    per_dim = [brute_interval(g, i, lo, hi, inner) for i, (lo, hi) in enumerate(bounds)]
    mask = np.zeros(g.size, dtype=bool)
    for flat in range(g.size):
        j = np.unravel_index(flat, tuple(g.counts))
        mask[flat] = all(int(j[i]) in per_dim[i] for i in range(g.ndim))
    return mask


def brute_locate(g, p):
    """Flat cell of point p (half-open cells, closed top face of a
    non-periodic domain), -1 outside."""
    idx = []
    for i in range(g.ndim):
        x = p[i]
        if not math.isfinite(x):
            return -1
        n = int(g.counts[i])
        f = faces(g, i)
        P = g.upper[i] - g.lower[i]
        found = None
        ks = range(int(math.floor((x - g.upper[i]) / P)) - 2,
                   int(math.ceil((x - g.lower[i]) / P)) + 3) if g.periodic[i] else [0]
        for k in ks:
            for j in range(n):
                if f[j] + k * P <= x < f[j + 1] + k * P:
                    found = j
        if found is None and not g.periodic[i] and x == g.upper[i]:
            found = n - 1
        if found is None:
            return -1
        idx.append(found)
    return int(np.ravel_multi_index(idx, tuple(g.counts)))


# ---------------------------------------------------------------- strategies
WIDTHS = [0.25, 0.5, 1.0, 2.0]


@st.composite
def dyadic_grids(draw, max_dims=3, max_count=7):
    d = draw(st.integers(1, max_dims))
    counts = [draw(st.integers(1, max_count)) for _ in range(d)]
    lower = [float(draw(st.integers(-5, 5))) for _ in range(d)]
    width = [draw(st.sampled_from(WIDTHS)) for _ in range(d)]
    upper = [lo + n * w for lo, n, w in zip(lower, counts, width)]
    periodic = [draw(st.booleans()) for _ in range(d)]
    return make_grid(lower, upper, counts, periodic)


def _end(draw, g, i, on_face):
    """A dyadic coordinate, in cells, around (and beyond) the domain."""
    n = int(g.counts[i])
    span = 3 * n if g.periodic[i] else n + 2
    t = draw(st.integers(-span, span))
    if not on_face:
        t += draw(st.integers(1, 7)) / 8.0
    return g.lower[i] + t * g.width[i]


@st.composite
def grid_and_box(draw, faces_allowed, half_unbounded="periodic"):
    """``half_unbounded``: in which dims a box may be [-inf, b] or [a, inf]:
    "periodic" (there it is longer than the period) or "all"."""
    g = draw(dyadic_grids())
    bounds = []
    for i in range(g.ndim):
        kinds = ["finite", "finite", "finite", "finite", "all", "long"]
        if half_unbounded == "all" or g.periodic[i]:
            kinds += ["below", "above"]
        if half_unbounded == "all" and not g.periodic[i]:
            kinds += ["below", "above"] * 4
        kind = draw(st.sampled_from(kinds))
        if kind == "all":
            bounds.append((-INF, INF))
            continue
        a = _end(draw, g, i, faces_allowed and draw(st.booleans()))
        b = _end(draw, g, i, faces_allowed and draw(st.booleans()))
        if kind == "below":
            bounds.append((-INF, max(a, b)))
        elif kind == "above":
            bounds.append((min(a, b), INF))
        elif kind == "long":   # at least one period long
            lo = min(a, b)
            extra = draw(st.integers(0, 8)) / 8.0 * g.width[i]
            bounds.append((lo, lo + (g.upper[i] - g.lower[i]) + extra))
        else:
            bounds.append((min(a, b), max(a, b)))
    if not faces_allowed:
        # generic boxes: no finite end exactly on a (shifted) grid face
        for i, (lo, hi) in enumerate(bounds):
            for v in (lo, hi):
                if math.isfinite(v):
                    t = (v - g.lower[i]) / g.width[i]
                    assume(t != math.floor(t))
    return g, bounds


# ---------------------------------------------------------------- box_mask
@pytest.mark.property
@prop_settings(400)
@given(grid_and_box(faces_allowed=True))
def test_inner_mask_equals_brute_force(case):
    g, bounds = case
    np.testing.assert_array_equal(g.box_mask(bounds, inner=True), brute_mask(g, bounds, True))


@pytest.mark.property
@prop_settings(400)
@given(grid_and_box(faces_allowed=False))
def test_outer_mask_equals_brute_force_generic_boxes(case):
    g, bounds = case
    np.testing.assert_array_equal(g.box_mask(bounds, inner=False), brute_mask(g, bounds, False))


@pytest.mark.property
@prop_settings(300)
@given(grid_and_box(faces_allowed=True))
def test_outer_mask_equals_brute_force_with_faces(case):
    g, bounds = case
    np.testing.assert_array_equal(g.box_mask(bounds, inner=False), brute_mask(g, bounds, False))


@pytest.mark.property
@prop_settings(200)
@given(grid_and_box(faces_allowed=True, half_unbounded="all"))
def test_masks_equal_brute_force_half_unbounded(case):
    g, bounds = case
    for inner in (True, False):
        np.testing.assert_array_equal(g.box_mask(bounds, inner=inner),
                                      brute_mask(g, bounds, inner))


@pytest.mark.property
@prop_settings(300)
@given(grid_and_box(faces_allowed=True), st.data())
def test_a_larger_margin_shrinks_the_inner_set_and_grows_the_outer(case, data):
    """Inflating every cell by more (a larger measurement error) can only
    take cells out of a box's inner set and put cells into its outer set;
    with no margin the masks are those of the plain call."""
    g, bounds = case
    m1 = np.array([data.draw(st.integers(0, 12)) / 8.0 * g.width[i] for i in range(g.ndim)])
    m2 = m1 + np.array([data.draw(st.integers(0, 12)) / 8.0 * g.width[i] for i in range(g.ndim)])
    for inner in (True, False):
        assert np.array_equal(g.box_mask(bounds, inner, np.zeros(g.ndim)),
                              g.box_mask(bounds, inner))
    i1, i2 = g.box_mask(bounds, True, m1), g.box_mask(bounds, True, m2)
    o1, o2 = g.box_mask(bounds, False, m1), g.box_mask(bounds, False, m2)
    assert not (i2 & ~i1).any(), "a larger margin added inner cells"
    assert not (o1 & ~o2).any(), "a larger margin dropped outer cells"
    assert not (i1 & ~o1).any()


def test_half_unbounded_box_non_periodic():
    g = make_grid([0.0], [1.0], [4], [False])
    assert np.flatnonzero(g.box_mask([(0.5, INF)], inner=True)).tolist() == [2, 3]
    assert np.flatnonzero(g.box_mask([(-INF, 0.2)], inner=False)).tolist() == [0]


def test_inner_mask_decimal_faces():
    """Box ends given in decimals land on the grid faces despite rounding
    (0.1 * 3 != 0.3): [0.3, 0.7] on cells of width 0.1 holds cells 3..6."""
    g = make_grid([0.0], [1.0], [10], [False])
    assert np.flatnonzero(g.box_mask([(0.3, 0.7)], inner=True)).tolist() == [3, 4, 5, 6]
    # the bench grid, width 0.2: cells [9.1, 9.3] and [9.3, 9.5]
    g = make_grid([-0.1], [10.1], [51], [False])
    assert np.flatnonzero(g.box_mask([(9.1, 9.5)], inner=True)).tolist() == [46, 47]
    assert np.flatnonzero(g.box_mask([(9.0, 9.5)], inner=True)).tolist() == [46, 47]


def test_outer_mask_includes_touching_cells():
    """docs/spec-format.md: every cell that meets an obstacle box counts,
    touching (a shared boundary) included.  Obstacle [0.4, 0.6] on cells of
    width 0.2 over [0, 1] meets cells [0.2, 0.4], [0.4, 0.6] and [0.6, 0.8]."""
    g = make_grid([0.0], [1.0], [5], [False])
    assert np.flatnonzero(g.box_mask([(0.4, 0.6)], inner=False)).tolist() == [1, 2, 3]


def test_outer_mask_includes_touching_cells_periodic():
    g = make_grid([0.0], [4.0], [4], [True])
    # [1, 2] touches cells 0 and 2; [3.5, 4] touches cell 0 (= cell 4 mod 4)
    assert np.flatnonzero(g.box_mask([(1.0, 2.0)], inner=False)).tolist() == [0, 1, 2]
    assert np.flatnonzero(g.box_mask([(3.5, 4.0)], inner=False)).tolist() == [0, 3]


def test_periodic_wrap_and_long_boxes():
    g = make_grid([-math.pi], [math.pi], [8], [True])
    w = 2 * math.pi / 8
    # [3, 4] wraps around pi: it meets the last cell [3pi/4, pi] and, as
    # 4 - 2pi = -2.28 > -3pi/4, the first two; it holds the first cell
    # [-pi, -3pi/4] + 2pi = [pi, 5pi/4]
    assert np.flatnonzero(g.box_mask([(3.0, 4.0)], inner=False)).tolist() == [0, 1, 7]
    assert np.flatnonzero(g.box_mask([(3.0, 4.0)], inner=True)).tolist() == [0]
    assert np.flatnonzero(g.box_mask([(2.0, 4.0)], inner=True)).tolist() == [0, 7]
    # shifting a box by whole periods changes nothing
    for k in (-3, -1, 1, 2):
        for inner in (True, False):
            a = g.box_mask([(0.1, 1.7)], inner=inner)
            b = g.box_mask([(0.1 + k * 2 * math.pi, 1.7 + k * 2 * math.pi)], inner=inner)
            np.testing.assert_array_equal(a, b)
    # a box longer than the period (by more than a cell) holds every cell
    assert g.box_mask([(0.3, 0.3 + 2 * math.pi + 1.01 * w)], inner=True).all()
    # so does a box exactly one period long, off the faces: on the circle it
    # is the whole circle (it used to hold every cell but the one its ends
    # fall in, and all of them once a margin inflated the cells)
    assert g.box_mask([(0.3, 0.3 + 2 * math.pi)], inner=True).all()
    assert g.box_mask([(0.3, 0.3 + 2 * math.pi)], inner=True, margin=[0.0]).all()
    assert g.box_mask([(0.3, 0.3 + 2 * math.pi)], inner=False).all()
    assert g.box_mask([(-INF, INF)], inner=True).all()
    assert g.box_mask([(-INF, -100.0)], inner=True).all()


def test_unbounded_dims_and_box_objects():
    g = make_grid([0.0, 0.0], [1.0, 2.0], [4, 4], [False, False])
    box = Box(bounds=((-INF, INF), (0.5, 1.5)))
    m = g.box_mask(box, inner=True).reshape(4, 4)
    assert m[:, 1:3].all() and not m[:, [0, 3]].any()
    assert g.box_mask(Box(bounds=((-INF, INF), (-INF, INF))), inner=True).all()
    # a box beside the domain holds nothing, inner or outer
    assert not g.box_mask([(2.0, 3.0), (-INF, INF)], inner=False).any()
    assert not g.box_mask([(2.0, 3.0), (-INF, INF)], inner=True).any()
    # union_mask is the union of the masks
    b1, b2 = [(0.0, 0.5), (0.0, 2.0)], [(0.6, 0.9), (1.1, 1.9)]
    np.testing.assert_array_equal(g.union_mask([b1, b2], inner=False),
                                  g.box_mask(b1, inner=False) | g.box_mask(b2, inner=False))


# ---------------------------------------------------------------- locate
@st.composite
def grid_and_points(draw):
    g = draw(dyadic_grids())
    pts = []
    for _ in range(draw(st.integers(1, 20))):
        p = []
        for i in range(g.ndim):
            n = int(g.counts[i])
            span = 3 * n if g.periodic[i] else n + 2
            t = draw(st.integers(-16 * span, 16 * span)) / 16.0
            p.append(g.lower[i] + t * g.width[i])
        pts.append(p)
    return g, np.array(pts)


@pytest.mark.property
@prop_settings(300)
@given(grid_and_points())
def test_locate_equals_brute_force(case):
    g, pts = case
    got = g.locate(pts)
    assert got.shape == (len(pts),)
    assert got.tolist() == [brute_locate(g, p) for p in pts]


@pytest.mark.property
@prop_settings(200)
@given(dyadic_grids(), st.data())
def test_locate_arbitrary_points_lie_in_their_cell(g, data):
    """A point drawn inside a known cell (anywhere but within 1e-6 cells of
    its faces; on a periodic dimension shifted by whole periods) is located
    in that cell, and a point beyond a non-periodic dimension's domain at -1.
    Points on faces are covered exactly by test_locate_equals_brute_force."""
    d = g.ndim
    w = g.width
    P = g.upper - g.lower
    frac = st.floats(1e-6, 1 - 1e-6)
    for _ in range(10):
        j = [data.draw(st.integers(0, int(g.counts[i]) - 1)) for i in range(d)]
        x = [g.lower[i] + (j[i] + data.draw(frac)) * w[i]
             + (data.draw(st.integers(-3, 3)) * P[i] if g.periodic[i] else 0.0)
             for i in range(d)]
        assert int(g.locate(np.array([x]))[0]) == int(np.ravel_multi_index(j, tuple(g.counts)))
        flat = [i for i in range(d) if not g.periodic[i]]
        if flat:
            i = data.draw(st.sampled_from(flat))
            out = data.draw(st.floats(1e-6, 3.0)) * P[i]
            x[i] = g.upper[i] + out if data.draw(st.booleans()) else g.lower[i] - out
            assert int(g.locate(np.array([x]))[0]) == -1


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_locate_outside_and_non_finite():
    g = make_grid([0.0, -1.0], [1.0, 1.0], [4, 3], [False, True])
    pts = [[-0.01, 0.0], [1.01, 0.0], [np.nan, 0.0], [0.5, np.nan], [0.5, np.inf],
           [np.inf, 0.0]]
    assert g.locate(pts).tolist() == [-1] * len(pts)
    # the closed top face of a non-periodic domain belongs to the last cell
    assert g.locate([[1.0, 0.0]]).tolist() == [g.locate([[0.9, 0.0]])[0]]
    # periodic: the top face is the bottom face
    assert g.locate([[0.5, 1.0]]).tolist() == g.locate([[0.5, -1.0]]).tolist()


def test_locate_centres():
    g = make_grid([0.0, -math.pi, 0.0], [60.0, math.pi, 18.0], [24, 16, 6],
                  [False, True, False])
    cells = np.arange(g.size)
    np.testing.assert_array_equal(g.locate(g.centers(cells).T), cells)


def test_locate_just_below_upper_bound():
    g = make_grid([0.0], [1.0], [3], [False])
    p = np.nextafter(1.0, 0.0)
    assert g.locate([[p]]).tolist() == [2]


def test_locate_periodic_just_below_lower_bound():
    g = make_grid([0.0], [1.0], [3], [True])
    assert g.locate([[-1e-20]]).tolist() == [2]


def test_grid_from_states_and_strides():
    from symctl.spec import StateDim

    g = Grid.from_states([StateDim("a", 0.0, 1.0, 3), StateDim("b", -1.0, 1.0, 4, True),
                          StateDim("c", 0.0, 2.0, 5)])
    assert g.size == 60 and g.ndim == 3 and g.names == ("a", "b", "c")
    # flat index is row-major, last dimension fastest
    for flat in range(g.size):
        j = g.unravel([flat])[:, 0]
        assert (j * g.strides).sum() == flat
        assert flat == (j[0] * 4 + j[1]) * 5 + j[2]
