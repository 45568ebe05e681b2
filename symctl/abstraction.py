"""Sound grid abstraction of an ODE spec by a growth bound, stored as boxes.

For a cell with centre ``c``, radius ``r0 = width/2`` and input ``u``, the
reachable set after ``tau`` under every disturbance ``|w| <= w_max`` lies in
the closed box ``[phi(tau; c, u) - r, phi(tau; c, u) + r]`` with ``r`` the
growth-bound radius (:mod:`symctl.dynamics`).  The successors of the pair are
the cells that meet that box, touching included; a box that leaves a
non-periodic domain makes the pair fail.

Factored storage
----------------
The vector field usually reads only some state dimensions (the vehicle's
dynamics do not depend on its position).  Along a dimension that ``f`` does
not read, the flow is a translation, so the successor box *relative to the
cell*, in cells, is the same for every cell that agrees on the dimensions
``f`` reads.  Those dimensions (``dep_dims``) span a sub-grid of *classes*;
the abstraction stores, per class and input, the box offset ``off_lo``
(first successor index minus the cell index, per dimension) and extent
``ext`` (number of cells).  The successor box of cell ``j`` under ``u`` is
``[j + off_lo, j + off_lo + ext - 1]`` per dimension, wrapped in periodic
dimensions, failing when it leaves a non-periodic one.  When ``f`` reads every
dimension each cell is its own class: the ordinary per-pair table.

With a measurement error ``z`` (SCOTS's ``set_measurement_error_bound``) the
initial radius is ``width/2 + z`` and the box is inflated by ``z`` at the end:
the controller sees a measurement within ``z`` of the true state.

Beyond SCOTS, the radius is inflated by an estimate of the RK4 truncation
error (twice the difference between ``substeps`` and ``2*substeps``), and the
growth bound is integrated by an upper-bounding matrix exponential.

Affine dynamics
---------------
When ``f`` is affine in the state for every input (its symbolic Jacobian
reads no state, and no state enters a function that is undefined somewhere:
a divisor, a power, ``log``, ``sqrt``, ...), one RK4 step is an affine map,
and so are ``substeps`` of them: ``phi(x) = phi(c) + P (x - c)``.
:func:`affine_maps` computes ``P`` and ``phi(c)`` per input from ``d + 1``
integrated points (``c`` the domain's centre), for ``substeps`` and
``2*substeps``, and the abstraction applies them to every cell centre
instead of integrating each one (SCOTS's dcdc converter: 1.3 million pairs).
The result differs from integrating each centre by rounding only; a bound
of that rounding (``64`` ulps of the terms of the affine map) is added to
the truncation estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .derivative import NotDifferentiable, depends, diff
from .dynamics import growth_radius, growth_radius_batch, rk4
from .errors import SynthesisError
from .grid import Grid

#: Functions (and operators) whose argument may not be a state in an affine
#: vector field handled by :func:`affine_maps`: undefined or discontinuous
#: somewhere (a state there would make some cell's successor undefined).
_PARTIAL = frozenset({"/", "**", "%", "log", "log10", "sqrt", "asin", "acos", "tan", "atan2",
                      "mod", "floor", "ceil", "sign"})

#: Rounding allowance of the affine maps, in units of the terms' magnitude.
AFFINE_ULPS = 64

#: Use the affine maps where the vector field is affine (False: integrate
#: every pair; for tests, which compare the two).
AFFINE = True

#: Compute the affine maps' boxes with the kernel
#: (:func:`symctl.kernels.affine.affine_boxes`: one pass, no temporaries;
#: False: elementwise numpy in batches, the reference the tests compare it
#: with bit for bit).
AFFINE_KERNEL = True

#: Relative inflation of the radius at the start and at the end (SCOTS: 1e-10).
MARGIN = 1e-10

#: The RK4 error estimate ``2 |x_n - x_2n|`` of the nominal successor (``n``
#: the spec's substeps) presumes the asymptotic regime, where halving the
#: step divides the error by 16 (by 4 where ``f`` has a kink): the
#: abstraction also integrates with ``4 n`` substeps, and a pair fails (is
#: not available at its cell, as one whose integration is not finite) where
#: ``|x_n - x_2n| < RK4_MIN_RATIO * |x_2n - x_4n|`` (the estimate could be
#: too small) in a coordinate where the larger change exceeds
#: :data:`RK4_FLOOR` cell widths (below, a coordinate whose leading error
#: term happens to cancel is not taken for a failure: what the estimate
#: could then miss is below a millionth of a cell): a check of the
#: estimate's premise, not a proof.
RK4_MIN_RATIO = 4.0
RK4_FLOOR = 1e-6


#: (class, input) pairs per batch of :func:`class_boxes`: small enough that
#: the batch's float64 temporaries (RK4 stages) stay in the cache and below
#: glibc's initial mmap threshold (128 KiB: a state component of 4,096
#: pairs is 32 KiB, the stages' (d, n) arrays 96-128 KiB).  A Dask worker
#: runs with ``MALLOC_TRIM_THRESHOLD_`` set, which fixes that threshold: a
#: larger temporary is then a fresh mmap that page-faults on first touch,
#: and a block's set-up ran 2x slower there (SCOTS's aircraft's abstraction
#: with that variable set, fastest of 3: 1.65 s at 2**15, 1.25 s at 2**13,
#: 0.67 s at 2**12; without it 0.64, 0.58 and 0.61 s; the 4-D vehicle 0.48,
#: 0.46, 0.22 s with and 0.22, 0.20, 0.20 s without).  The boxes do not
#: depend on it (every class is computed elementwise on its own).
CHUNK = 1 << 12
#: The same with ``growth_bound: auto-per-class``, whose interval bounds
#: cost more numpy calls per batch (SCOTS's aircraft: 4.93 s at 2**15, 5.32
#: s at 2**12).
CHUNK_PER_CLASS = 1 << 15


def subgrid_strides(counts, dims):
    """Strides of the row-major sub-grid over ``dims``; 0 elsewhere: (d,) int64."""
    s = np.zeros(len(counts), dtype=np.int64)
    acc = 1
    for i in sorted(dims, reverse=True):
        s[i] = acc
        acc *= int(counts[i])
    return s


def subgrid_coords(counts, dims, dtype=np.int64):
    """Per-class cell coordinates of the row-major sub-grid over ``dims``:
    (n_class, d) ``dtype``, zero in the other dimensions (with every
    dimension: every cell's grid indices)."""
    dims = sorted(dims)
    sub = [int(counts[i]) for i in dims]
    n = int(np.prod(sub)) if dims else 1
    coords = np.zeros((n, len(counts)), dtype=dtype)
    if dims:
        # by broadcasting into the (sub-grid, d) view: no unravel temporaries
        view = coords.reshape(*sub, len(counts))
        for row, i in enumerate(dims):
            sh = [1] * len(sub)
            sh[row] = sub[row]
            view[..., i] = np.arange(sub[row], dtype=dtype).reshape(sh)
    return coords


@dataclass
class BoxAbstraction:
    """Transitions of a grid abstraction in factored box form.

    Attributes
    ----------
    grid : Grid
    inputs : ndarray (nu, m), float64
        Input values, one row per input symbol (row-major over input dims).
    dep_dims : ndarray (k,), int64
        Dimensions the successor boxes depend on (sorted).
    off_lo : ndarray (n_class, nu, d), int32
        First successor index minus the cell's index.
    ext : ndarray (n_class, nu, d), int32
        Number of successor cells per dimension (capped at the count in a
        periodic dimension).
    valid : ndarray (n_class, nu), bool
        ``False`` where the nominal successor is not finite: the pair fails.
    cost_dims : ndarray (k',), int64
        Dimensions the running cost depends on.
    cost : ndarray (n_cost_class, nu), float64
        Running cost per step, evaluated at the cell centre, > 0.
    radius : ndarray (nu, d), float64
        Growth-bound radius per input (for reports and tests; with
        ``growth_bound: auto-per-class`` the largest over the classes); with a
        measurement error ``z`` it includes the initial ``+ z`` and the final
        ``+ z`` (SCOTS's semantics).
    measurement_error : ndarray (d,), float64
        The bound ``z`` of the measurement error (zeros: exact state).
    """

    grid: Grid
    inputs: np.ndarray
    dep_dims: np.ndarray
    off_lo: np.ndarray
    ext: np.ndarray
    valid: np.ndarray
    cost_dims: np.ndarray
    cost: np.ndarray
    radius: np.ndarray
    measurement_error: np.ndarray = None

    def __post_init__(self):
        if self.measurement_error is None:
            self.measurement_error = np.zeros(self.grid.ndim)
        self.measurement_error = np.asarray(self.measurement_error, dtype=np.float64)

    @property
    def n_inputs(self) -> int:
        return self.inputs.shape[0]

    @property
    def cls_stride(self):
        return subgrid_strides(self.grid.counts, self.dep_dims)

    @property
    def cost_stride(self):
        return subgrid_strides(self.grid.counts, self.cost_dims)

    @cached_property
    def cls_coords(self):
        """(n_class, d) int64: the cell coordinates of each class (computed
        once)."""
        return subgrid_coords(self.grid.counts, self.dep_dims)

    def cell_class(self, flat):
        """Class index of cells: (M,) int64."""
        idx = self.grid.unravel(flat)
        return (idx * self.cls_stride[:, None]).sum(axis=0)

    def cell_cost_class(self, flat):
        idx = self.grid.unravel(flat)
        return (idx * self.cost_stride[:, None]).sum(axis=0)

    def successor_box(self, cell, u):
        """Successor box of one pair: ``(lo (d,), ext (d,), ok)`` in cell
        indices, ``lo`` not yet wrapped; ``ok`` is False when the pair fails."""
        g = self.grid
        j = g.unravel([cell])[:, 0]
        k = int((j * self.cls_stride).sum())
        lo = j + self.off_lo[k, u].astype(np.int64)
        ext = self.ext[k, u].astype(np.int64)
        ok = bool(self.valid[k, u])
        per = g.periodic
        ok = ok and bool(np.all(per | ((lo >= 0) & (lo + ext <= g.counts))))
        return lo, ext, ok


def input_grid(inputs):
    """All input symbols as rows: (nu, m) float64, row-major over dims."""
    axes = [np.asarray(u.values, dtype=np.float64) for u in inputs]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def rk4_unreliable(x1, x2, x4, width):
    """Pairs whose RK4 error estimate is outside its asymptotic regime
    (:data:`RK4_MIN_RATIO`): ``x1``, ``x2``, ``x4`` (d, M) the nominal
    successors with ``n``, ``2 n`` and ``4 n`` substeps; ``width`` (d,).
    Returns (M,) bool: where some coordinate changes by less than
    ``RK4_MIN_RATIO`` times as much from ``n`` to ``2 n`` substeps as from
    ``2 n`` to ``4 n``, above the floor (:data:`RK4_FLOOR` cell widths plus
    the doubles' noise)."""
    d1 = np.abs(x1 - x2)
    d2 = np.abs(x2 - x4)
    floor = RK4_FLOOR * width[:, None] + 1e3 * np.finfo(np.float64).eps * np.abs(x4)
    bad = (np.maximum(d1, d2) > floor) & (d1 < RK4_MIN_RATIO * d2)
    bad &= np.isfinite(d1) & np.isfinite(d2)
    # (finite with n and 2n substeps, not with 4n: no regime at all)
    bad |= np.isfinite(d1) & ~np.isfinite(d2)
    return np.any(bad, axis=0)


def _box_offsets(disp, radius, width, counts, periodic):
    """Offsets and extents in cells of the closed boxes ``disp +- radius``
    relative to a cell centre.

    Cell ``j + o`` (closed) meets ``[c + disp - r, c + disp + r]`` iff
    ``ceil(t_lo) - 1 <= o <= floor(t_hi)`` with ``t = 0.5 + (disp -+ r)/width``.
    """
    # (in place, in the order of 0.5 + (disp -+ r) / width: the same doubles)
    lo = np.subtract(disp, radius)
    lo /= width
    lo += 0.5
    np.ceil(lo, out=lo)
    lo -= 1
    ext = np.add(disp, radius)
    ext /= width
    ext += 0.5
    np.floor(ext, out=ext)
    ext -= lo
    ext += 1
    # a box wider than a non-periodic domain fails at every cell: its extent
    # is capped at counts + 1 (any wider one means the same)
    cap = np.where(periodic, counts, counts + 1).astype(np.float64)
    np.minimum(ext, cap, out=ext)
    big = np.iinfo(np.int32).max // 4
    np.clip(lo, -big, big, out=lo)
    return lo.astype(np.int32), ext.astype(np.int32)


def is_affine(trees, state_names):
    """Whether the vector field (trees with definitions inlined) is affine in
    the state for every fixed input: every partial derivative reads no
    state, and no state enters a function in :data:`_PARTIAL` (a divisor
    that reads a state counts; a numerator does not).  bool."""
    states = set(state_names)

    def partial_of_state(n):
        if not n.args:
            return False
        if n.op == "/":
            if n.args[1].names() & states:
                return True
        elif n.op in _PARTIAL and any(a.names() & states for a in n.args):
            return True
        return any(partial_of_state(a) for a in n.args)

    for t in trees:
        if partial_of_state(t):
            return False
        for x in state_names:
            try:
                dt = diff(t, x)
            except NotDifferentiable:
                return False
            if any(depends(dt, y) for y in state_names):
                return False
    return True


def affine_maps(spec, U, centre, scale, width=None):
    """The RK4 maps of an affine vector field, per input, for ``substeps``
    and ``2 * substeps``: ``phi(x) = phi_c + P (x - centre)``.

    Parameters
    ----------
    spec : OdeSpec
    U : ndarray (nu, m)
    centre : ndarray (d,)
    scale : ndarray (d,)
        Step of the difference quotients per dimension (the domain's width).
    width : ndarray (d,), optional
        The cell widths, for the floor of the RK4 check (default ``scale``).

    Returns
    -------
    (P1, c1, P2, c2, mag) : ndarray (nu, d, d), (nu, d), (nu, d, d), (nu, d), (nu, d)
        ``mag`` bounds the magnitude of the terms (``|phi_c| + |P| scale``),
        for the rounding allowance.  ``None`` where the error estimate is
        outside RK4's regime at one of the ``d + 1`` points
        (:func:`rk4_unreliable`, with ``4 * substeps`` too): the caller then
        integrates every pair, and checks each.
    """
    nu, d = U.shape[0], centre.shape[0]
    pts = np.repeat(centre[:, None], d + 1, axis=1)  # (d, d + 1)
    pts[np.arange(d), np.arange(1, d + 1)] += scale
    x0 = np.repeat(pts[None], nu, axis=0).transpose(1, 0, 2).reshape(d, nu * (d + 1))
    uu = np.repeat(U.T, d + 1, axis=1)
    out, ends = [], []
    with np.errstate(all="ignore"):
        for n in (spec.substeps, 2 * spec.substeps, 4 * spec.substeps):
            xe = rk4(spec.f, x0, uu, spec.tau, n)
            ends.append(xe)
            x1 = xe.reshape(d, nu, d + 1).transpose(1, 0, 2)
            phi_c = x1[:, :, 0]  # (nu, d)
            P = (x1[:, :, 1:] - phi_c[:, :, None]) / scale[None, None, :]
            out += [P, phi_c]
        if rk4_unreliable(*ends, scale if width is None else width).any():
            return None
    P1, c1, P2, c2 = out[:4]
    mag = np.abs(c1) + np.abs(c2) + (np.abs(P1) + np.abs(P2)) @ scale
    return P1, c1, P2, c2, mag


def growth_radii(spec, grid, U):
    """Growth-bound radius per input, margins and the measurement error
    included: (nu, d) float64.

    With ``growth_bound: auto-per-class`` this is the radius of ``L(u)`` over
    the whole domain; :func:`class_boxes` replaces it by one radius per class
    and input.

    Raises
    ------
    SynthesisError
        When ``L(u)`` is not finite at some input.
    """
    nu, d = U.shape[0], grid.ndim
    width = grid.width
    L = np.asarray(spec.growth_bound(U.T), dtype=np.float64).reshape(nu, d, d)
    if not np.all(np.isfinite(L)):
        bad = int(np.argwhere(~np.isfinite(L))[0][0])
        raise SynthesisError(f"growth_bound is not finite at input {U[bad].tolist()}")
    z = _measurement_error(spec, d)
    r0 = _initial_radius(grid, z)
    w = np.asarray(spec.disturbance, dtype=np.float64)
    radius = np.empty((nu, d))
    for k in range(nu):
        radius[k] = growth_radius(L[k], r0, w, spec.tau) + MARGIN * width + z
    return radius


def _measurement_error(spec, d):
    return np.asarray(getattr(spec, "measurement_error", np.zeros(d)), dtype=np.float64)


def _initial_radius(grid, z):
    """Measurement error z (SCOTS): the true state of a measurement in the
    cell lies within ``width/2 + z`` of its centre, and the next measurement
    within the reachable box inflated by ``z``."""
    return grid.width / 2 + MARGIN * grid.width + z


def class_boxes(spec, grid, U, radius, coords, progress=None, chunk=None, stats=None):
    """Successor boxes of the classes with the given cell coordinates.

    Every class is computed on its own (elementwise numpy, and the growth
    radius of ``auto-per-class`` per matrix), so a subset of the classes (one
    block of a decomposed grid, :mod:`symctl.blocks`) gets bit-identical
    boxes.

    Parameters
    ----------
    spec : OdeSpec
    grid : Grid
    U : ndarray (nu, m), float64
        Input values (:func:`input_grid`).
    radius : ndarray (nu, d), float64
        :func:`growth_radii` (not used with ``growth_bound: auto-per-class``).
    coords : ndarray (n, d), int64
        Cell indices of one representative cell per class (zero in the
        dimensions ``f`` does not read).
    progress : callable, optional
        ``progress(done, total)`` over the (class, input) pairs.
    chunk : int, optional
        (Class, input) pairs integrated at once (default :data:`CHUNK`, or
        :data:`CHUNK_PER_CLASS` with ``growth_bound: auto-per-class``).

    Returns
    -------
    off_lo, ext : ndarray (n, nu, d), int32
    valid : ndarray (n, nu), bool
    radius : ndarray (nu, d), float64
        The radius per input: ``radius`` itself, or with ``auto-per-class``
        the largest radius over these classes (0 where there are none).
    """
    nu, d = U.shape[0], grid.ndim
    width = grid.width
    n_class = coords.shape[0]
    # growth_bound: auto-per-class: L per class of cells and input, over the
    # enclosure of the solutions from the class's cells (their extent in the
    # dimensions f reads, the whole domain in the others)
    gb = spec.growth_bound
    per_class = bool(getattr(gb, "per_class", False))
    z = _measurement_error(spec, d)
    r0 = _initial_radius(grid, z)
    if per_class:
        dep_mask = np.zeros(d, dtype=bool)
        dep_mask[sorted(spec.f_deps)] = True
        r_cls = np.where(dep_mask, r0, np.inf)
        w = np.asarray(spec.disturbance, dtype=np.float64)
        radius = np.zeros((nu, d))
    if chunk is None:
        chunk = CHUNK_PER_CLASS if per_class else CHUNK
    total = n_class * nu
    off_lo = np.empty((n_class, nu, d), dtype=np.int32)
    ext = np.empty((n_class, nu, d), dtype=np.int32)
    valid = np.empty((n_class, nu), dtype=bool)
    trees = getattr(spec, "dynamics_trees", None)
    affine = None
    # (decided on the whole grid, not on these classes: every block of a
    # decomposed grid takes the same path and gets the same bits)
    n_all = int(np.prod(grid.counts[sorted(spec.f_deps)])) * nu if spec.f_deps else nu
    if AFFINE and trees is not None and n_all > 64 and is_affine(trees, spec.state_names):
        mid = (grid.lower + grid.upper) / 2
        maps = affine_maps(spec, U, mid, grid.upper - grid.lower, grid.width)
        affine = None if maps is None else (mid,) + maps
        if affine is not None and not all(np.all(np.isfinite(a)) for a in affine[1:]):
            affine = None  # (undefined for some input: integrate each pair)
    eps = np.finfo(np.float64).eps
    if affine is not None and not per_class and AFFINE_KERNEL and n_class:
        from .kernels.compiled import get

        mid, P1, c1, P2, c2, mag = (np.ascontiguousarray(a, dtype=np.float64) for a in affine)
        get("affine").affine_boxes(
            np.ascontiguousarray(coords, dtype=np.int64), np.asarray(grid.lower, np.float64),
            mid, P1, c1, P2, c2, mag, float(AFFINE_ULPS * eps),
            np.ascontiguousarray(radius, dtype=np.float64), np.asarray(width, np.float64),
            np.asarray(grid.counts, np.int64), np.asarray(grid.periodic, np.uint8), off_lo, ext)
        valid[:] = True  # (finite maps: finite everywhere)
        if progress:
            progress(total, total)
        return off_lo, ext, valid, radius
    centres = grid.lower[None, :] + (coords + 0.5) * width[None, :]  # (n_class, d)
    step = max(1, chunk // nu)  # classes per chunk, every input
    with np.errstate(all="ignore"):
        for s in range(0, n_class, step):
            e = min(n_class, s + step)
            nc = e - s
            c = centres[s:e]  # (nc, d)
            if affine is not None:
                mid, P1, c1, P2, c2, mag = affine
                dx = c - mid
                x1 = _affine_apply(P1, c1, dx)  # (nc, nu, d)
                trunc = _affine_apply(P2, c2, dx)
                trunc -= x1
                np.abs(trunc, out=trunc)
                trunc *= 2.0
                trunc += AFFINE_ULPS * eps * (mag[None] + np.abs(c)[:, None])
                x1 -= c[:, None, :]
                disp = x1
            else:
                x0 = np.repeat(c, nu, axis=0).T  # (d, nc * nu), class-major
                uu = np.tile(U, (nc, 1)).T
                x1 = rk4(spec.f, x0, uu, spec.tau, spec.substeps)
                x2 = rk4(spec.f, x0, uu, spec.tau, 2 * spec.substeps)
                x4 = rk4(spec.f, x0, uu, spec.tau, 4 * spec.substeps)
                unsure = rk4_unreliable(x1, x2, x4, width).reshape(nc, nu)
                if stats is not None:
                    stats["rk4_unreliable"] = stats.get("rk4_unreliable", 0) + int(unsure.sum())
                disp = (x1 - x0).T.reshape(nc, nu, d)
                trunc = 2.0 * np.abs(x1 - x2).T.reshape(nc, nu, d)
            if affine is not None:  # (finite maps: finite everywhere)
                ok = np.ones((nc, nu), dtype=bool)
            else:
                # (a pair whose estimate is unreliable fails, as one whose
                # integration is not finite: fewer transitions, never a wrong one)
                ok = (np.all(np.isfinite(disp), axis=2) & np.all(np.isfinite(trunc), axis=2)
                      & ~unsure)
            if not ok.all():
                disp = np.where(ok[..., None], disp, 0.0)
                trunc = np.where(ok[..., None], trunc, 0.0)
            if per_class:
                kc = np.repeat(np.arange(s, e), nu)
                ku = np.tile(np.arange(nu), nc)
                bl, bh = gb.initial_boxes(centres[kc], r_cls)
                Lp, _, _ = gb.bound(bl, bh, U[ku].T)
                rp = growth_radius_batch(Lp, r0, w, spec.tau) + MARGIN * width + z
                np.maximum.at(radius, ku, rp)
                rp = rp.reshape(nc, nu, d)
            else:
                rp = radius[None]
            trunc += rp
            lo, ex = _box_offsets(disp, trunc, width, grid.counts, grid.periodic)
            off_lo[s:e] = lo
            ext[s:e] = ex
            valid[s:e] = ok
            if progress:
                progress(e * nu, total)
    return off_lo, ext, valid, radius


def cost_table(spec, grid, U, ccoords):
    """Running cost at the centres of the cost classes with the given cell
    coordinates: (n, nu) float64, elementwise (see :func:`class_boxes`).

    Raises
    ------
    SynthesisError
        When the cost is not positive and finite somewhere.
    """
    nu = U.shape[0]
    ccent = grid.lower[None, :] + (ccoords + 0.5) * grid.width[None, :]
    nc = ccent.shape[0]
    xs = np.repeat(ccent, nu, axis=0).T
    us = np.tile(U, (nc, 1)).T
    with np.errstate(all="ignore"):
        cost = np.asarray(spec.cost(xs, us), dtype=np.float64)
    cost = np.broadcast_to(cost, (nc * nu,)).reshape(nc, nu).copy()
    bad = ~(np.isfinite(cost) & (cost > 0))
    if bad.any():
        c, u = np.argwhere(bad)[0]
        raise SynthesisError(
            f"cost is {float(cost[c, u]):g} at state {ccent[c].tolist()} and input {U[u].tolist()}; "
            "the running cost must be positive and finite everywhere")
    return cost


def _affine_apply(P, c, dx):
    """``P dx + c`` for every input and class: the products summed over ``j``
    in one fixed order, then ``c`` added, with elementwise operations only
    (the same bits for a class in any batch, as :func:`class_boxes`
    promises; for ``d = 2`` the same bits as ``einsum``): (nc, nu, d) float64.

    P : (nu, d, d); c : (nu, d); dx : (nc, d)."""
    out = P[None, :, :, 0] * dx[:, None, None, 0]
    for j in range(1, dx.shape[1]):
        out += P[None, :, :, j] * dx[:, None, None, j]
    out += c[None]
    return out


def build_abstraction(spec, progress=None, chunk=None):
    """Compute the growth-bound abstraction of an :class:`~symctl.spec.OdeSpec`.

    Parameters
    ----------
    spec : OdeSpec
    progress : callable, optional
        ``progress(done, total)`` called while integrating.
    chunk : int, optional
        Number of (class, input) pairs integrated at once
        (:func:`class_boxes`).

    Returns
    -------
    BoxAbstraction
    """
    grid = Grid.from_states(spec.states)
    U = input_grid(spec.inputs)
    dep = np.array(sorted(spec.f_deps), dtype=np.int64)
    coords = subgrid_coords(grid.counts, dep)
    radius = growth_radii(spec, grid, U)
    stats = {}
    off_lo, ext, valid, radius = class_boxes(spec, grid, U, radius, coords, progress, chunk,
                                             stats)
    if not valid.any():
        k, total = int(stats.get("rk4_unreliable", 0)), int(valid.size)
        if k:
            rest = "" if k == total else "; the others are not finite"
            raise SynthesisError(
                f"no (cell, input) pair has a reliable RK4 error estimate ({k} of the "
                f"{total} pairs of the abstraction's classes fail the check{rest}): raise "
                f"integration.substeps (now {spec.substeps}) or shorten sampling_time")
        centres = grid.lower[None, :] + (coords + 0.5) * grid.width[None, :]
        raise SynthesisError(
            "the dynamics are not finite at any cell and input (e.g. at state "
            f"{centres[0].tolist()} and input {U[0].tolist()}): check the dynamics expressions")
    cost_dims = np.array(sorted(spec.cost_deps), dtype=np.int64)
    cost = cost_table(spec, grid, U, subgrid_coords(grid.counts, cost_dims))
    ab = BoxAbstraction(grid=grid, inputs=U, dep_dims=dep, off_lo=off_lo, ext=ext,
                        valid=valid, cost_dims=cost_dims, cost=cost, radius=radius,
                        measurement_error=_measurement_error(spec, grid.ndim))
    ab.__dict__["cls_coords"] = coords  # (the cached property's value: computed once)
    # (cell, input) pairs that fail because their RK4 error estimate is
    # outside its regime (each class stands for the cells it factors)
    per_class = grid.size // max(int(coords.shape[0]), 1)
    ab.__dict__["rk4_unreliable_pairs"] = int(stats.get("rk4_unreliable", 0)) * per_class
    return ab
