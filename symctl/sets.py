"""Sets of a spec on the grid: boxes and conditions, inner or outer.

An entry of a set is a box, optionally cut by a condition (``where:``,
:class:`symctl.expr.Predicate`).  With the measurement error ``z`` every
cell is first inflated by ``z`` (the true state of a measurement in the cell
lies in the inflated cell):

* **inner** (targets, safe sets): a cell counts when its inflated box lies
  inside the entry's box *and* the condition is certainly true (and defined)
  on all of it;
* **outer** (obstacles): a cell counts when its inflated box meets the
  entry's box *and* the condition may be true, or undefined, somewhere on
  their intersection.

Conditions are decided by interval arithmetic (:mod:`symctl.intervals`) over
each cell's box, on the sub-grid of the dimensions the condition reads (one
evaluation per class of cells, as for the transitions).  Cell faces are
enclosed outward by a few ulps.  In a periodic dimension a condition is read
at the representative in ``[lower, upper]``: an inflated cell that crosses
the domain's end is split into its pieces, wrapped into the domain.
"""

from __future__ import annotations

import itertools

import numpy as np

from . import intervals as I

#: Outward rounding (ulps) of the cell faces given to the interval evaluator.
FACE_ULPS = 4


def _cell_bounds(grid, i, margin):
    """Enclosures of the cells of dimension ``i`` inflated by ``margin``:
    (count,) lo and hi."""
    j = np.arange(int(grid.counts[i]), dtype=np.float64)
    w = grid.width[i]
    lo = grid.lower[i] + j * w - margin
    hi = grid.lower[i] + (j + 1) * w + margin
    return I._down(lo, FACE_ULPS), I._up(hi, FACE_ULPS)


def _pieces(grid, i, lo, hi):
    """In a periodic dimension, the inflated cells ``[lo, hi]`` as up to three
    intervals inside ``[lower, upper]``: a list of (lo, hi, valid)."""
    L, U = grid.lower[i], grid.upper[i]
    P = U - L
    whole = hi - lo >= P
    main = (np.where(whole, L, np.maximum(lo, L)), np.where(whole, U, np.minimum(hi, U)),
            np.ones(lo.shape, bool))
    below = lo < L  # wraps to the top end
    low = (I._down(lo + P, FACE_ULPS), np.full(lo.shape, U), below & ~whole)
    above = hi > U  # wraps to the bottom end
    high = (np.full(lo.shape, L), I._up(hi - P, FACE_ULPS), above & ~whole)
    return [main, low, high]


def predicate_mask(grid, box, inner, margin=None, index=None):
    """Cells where the condition ``box.where`` is certainly true (inner) or
    may be true (outer) on the cell inflated by ``margin``, intersected with
    the box in non-periodic dimensions (outer).

    ``index`` (a list of d int arrays of cell indices per dimension) restricts
    the mask to the product of these indices, in their order (see
    :func:`region_mask`); every cell is decided on its own, so the result is
    the corresponding part of the whole mask.

    Returns
    -------
    ndarray (N,), bool  (``prod(len(index[i]))`` entries with ``index``)
    """
    pred = box.where
    d = grid.ndim
    m = np.zeros(d) if margin is None else np.broadcast_to(np.asarray(margin, float), (d,))
    names = list(grid.names)
    counts = (tuple(int(c) for c in grid.counts) if index is None
              else tuple(len(ix) for ix in index))
    size = int(np.prod(counts))
    dims = sorted(names.index(n) for n in pred.names)
    if not dims:  # a constant condition
        t, f, u = I.decide(pred.tree, {})
        ok = bool(t & ~f & ~u) if inner else bool(t | u)
        return np.full(size, ok)
    per_dim = []
    for i in dims:
        lo, hi = _cell_bounds(grid, i, m[i])
        if index is not None:
            lo, hi = lo[index[i]], hi[index[i]]
        if not inner and not grid.periodic[i]:
            blo, bhi = box.bounds[i]
            lo, hi = np.maximum(lo, blo), np.minimum(hi, bhi)
            hi = np.maximum(lo, hi)  # cells that miss the box are excluded by the box mask
        if grid.periodic[i]:
            per_dim.append(_pieces(grid, i, lo, hi))
        else:
            per_dim.append([(lo, hi, np.ones(lo.shape, bool))])
    shape = tuple(counts[i] for i in dims)
    result = np.full(shape, inner)
    for combo in itertools.product(*per_dim):
        env, valid = {}, np.ones(shape, bool)
        for k, (i, (lo, hi, ok)) in enumerate(zip(dims, combo)):
            sh = [1] * len(dims)
            sh[k] = -1
            env[names[i]] = I.box(lo.reshape(sh), hi.reshape(sh))
            valid = valid & ok.reshape(sh)
        if not valid.any():
            continue
        t, f, u = I.decide(pred.tree, env)
        if inner:
            result &= ~valid | (t & ~f & ~u)
        else:
            result |= valid & (t | u)
    full_shape = [1] * d
    for k, i in enumerate(dims):
        full_shape[i] = shape[k]
    return np.broadcast_to(result.reshape(full_shape), counts).reshape(-1)


def region_mask(grid, boxes, inner, margin=None, index=None):
    """Cells of a set (a union of entries), inner or outer.

    Parameters
    ----------
    grid : Grid
    boxes : sequence of Box
        Entries, each a box with an optional ``where`` condition.
    inner : bool
        True for targets and safe sets, False for obstacles.
    margin : array_like (d,), optional
        The measurement error ``z``.
    index : list of d ndarray of int, optional
        Only the cells whose indices along dimension ``i`` are in
        ``index[i]`` (a window of the grid, e.g. one block of a decomposed
        synthesis, :mod:`symctl.blocks`): the mask over the product of these
        index lists, row-major in their order.  Each cell is decided as in
        the whole mask.

    Returns
    -------
    ndarray (N,), bool  (``prod(len(index[i]))`` entries with ``index``)
    """
    if index is None:
        mask = np.zeros(grid.size, dtype=bool)
        for b in boxes:
            m = grid.box_mask(b.bounds, inner, margin)
            if getattr(b, "where", None) is not None and m.any():
                m &= predicate_mask(grid, b, inner, margin)
            mask |= m
        return mask
    index = [np.asarray(ix, dtype=np.int64) for ix in index]
    d = grid.ndim
    mz = np.zeros(d) if margin is None else np.broadcast_to(np.asarray(margin, float), (d,))
    shape = tuple(len(ix) for ix in index)
    mask = np.zeros(shape, dtype=bool)
    for b in boxes:
        per = [np.isin(index[i], grid._interval_cells(i, lo, hi, inner, mz[i]))
               for i, (lo, hi) in enumerate(b.bounds)]
        if not all(p.any() for p in per):
            continue
        m = np.zeros(shape, dtype=bool)
        m[np.ix_(*[np.flatnonzero(p) for p in per])] = True
        if getattr(b, "where", None) is not None:
            m &= predicate_mask(grid, b, inner, margin, index).reshape(shape)
        mask |= m
    return mask.reshape(-1)


def contains(grid, boxes, points):
    """Whether each point lies in a set (a union of entries), exactly: the
    closed boxes (read modulo the period in periodic dimensions) and the
    conditions evaluated pointwise in float64 (an undefined condition is
    false).  For checking states against the spec's own sets (``symctl
    simulate``), not for deciding cells.

    Parameters
    ----------
    grid : Grid
    boxes : sequence of Box
    points : array_like (M, d)

    Returns
    -------
    ndarray (M,), bool
    """
    X = np.atleast_2d(np.asarray(points, dtype=np.float64))
    names = list(grid.names)
    out = np.zeros(X.shape[0], dtype=bool)
    with np.errstate(all="ignore"):
        for b in boxes:
            m = np.ones(X.shape[0], dtype=bool)
            for i, (lo, hi) in enumerate(b.bounds):
                x = X[:, i]
                if grid.periodic[i] and np.isfinite(lo) and np.isfinite(hi):
                    P = grid.upper[i] - grid.lower[i]
                    if hi - lo < P:
                        m &= np.mod(x - lo, P) <= hi - lo
                else:
                    m &= (x >= lo) & (x <= hi)
            if getattr(b, "where", None) is not None:
                m &= b.where({n: X[:, names.index(n)] for n in b.where.names})
            out |= m
    return out
