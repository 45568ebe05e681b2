"""The successor boxes of an affine vector field (the abstraction's hot loop).

For a vector field that is affine in the state (:func:`symctl.abstraction.affine_maps`),
the successor of a cell centre ``c`` under input ``u`` after one sampling
period is ``P1[u] (c - mid) + c1[u]``, and a second map ``P2, c2`` (the same
flow with twice the substeps) bounds the integration error.
:func:`affine_boxes` computes, per (class, input) pair, exactly the
doubles that the numpy path of :func:`symctl.abstraction.class_boxes` computes
(the same elementwise operations in the same order: the products summed over
``j`` in index order, then the offset; the truncation allowance; the box in
cells as :func:`symctl.abstraction._box_offsets` rounds it), in one pass
over the pairs without temporaries: ``tests/test_abstraction.py`` compares
the two bit for bit.
"""

from __future__ import annotations

import numpy as np
from ._jit import njit

#: The clip of the offsets (as :func:`symctl.abstraction._box_offsets`).
_BIG = np.iinfo(np.int32).max // 4


@njit(cache=True, nogil=True)
def affine_boxes(coords, lower, mid, P1, c1, P2, c2, mag, ulps_eps, radius, width, counts,
                 periodic, off_lo, ext):
    """Offsets and extents of the successor boxes of every class and input.

    For class ``k``, input ``u`` and dimension ``i``, with the centre
    ``centres[k, i] = lower_i + (coords[k, i] + 0.5) width_i`` (the grid's
    cell centre, the same doubles as numpy's) and ``dx = centres[k] - mid``:

        x1    = sum_j P1[u, i, j] dx_j + c1[u, i]
        trunc = 2 |sum_j P2[u, i, j] dx_j + c2[u, i] - x1|
                + ulps_eps (mag[u, i] + |centres[k, i]|) + radius[u, i]
        disp  = x1 - centres[k, i]
        off_lo = ceil(0.5 + (disp - trunc) / width_i) - 1
        ext    = min(floor(0.5 + (disp + trunc) / width_i) - off_lo + 1, cap_i)

    with ``cap_i`` the count (periodic) or the count + 1, ``off_lo``
    clipped to +- 2**31 / 4.

    Parameters
    ----------
    coords : (n, d) int64
        Cell indices of one cell per class.
    lower : (d,) float64
        The grid's lower corner.
    mid : (d,) float64
    P1, P2 : (nu, d, d) float64
    c1, c2, mag, radius : (nu, d) float64
    ulps_eps : float
        ``AFFINE_ULPS * eps``.
    width : (d,) float64
    counts : (d,) int64
    periodic : (d,) bool or uint8
    off_lo, ext : (n, nu, d) int32, out
    """
    n, d = coords.shape
    nu = P1.shape[0]
    big = float(_BIG)
    dx = np.empty(d, dtype=np.float64)
    c = np.empty(d, dtype=np.float64)
    for k in range(n):
        for j in range(d):
            c[j] = lower[j] + (float(coords[k, j]) + 0.5) * width[j]
            dx[j] = c[j] - mid[j]
        for u in range(nu):
            for i in range(d):
                x1 = P1[u, i, 0] * dx[0]
                t2 = P2[u, i, 0] * dx[0]
                for j in range(1, d):
                    x1 = x1 + P1[u, i, j] * dx[j]
                    t2 = t2 + P2[u, i, j] * dx[j]
                x1 = x1 + c1[u, i]
                t2 = t2 + c2[u, i]
                trunc = abs(t2 - x1) * 2.0
                trunc = trunc + ulps_eps * (mag[u, i] + abs(c[i]))
                disp = x1 - c[i]
                trunc = trunc + radius[u, i]
                lo = (disp - trunc) / width[i] + 0.5
                lo = np.ceil(lo) - 1.0
                e = (disp + trunc) / width[i] + 0.5
                e = np.floor(e) - lo + 1.0
                cap = float(counts[i]) if periodic[i] else float(counts[i] + 1)
                if e > cap:
                    e = cap
                if lo < -big:
                    lo = -big
                elif lo > big:
                    lo = big
                off_lo[k, u, i] = np.int32(lo)
                ext[k, u, i] = np.int32(e)
