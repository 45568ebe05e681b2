"""Uniform grids over a box of the state space.

Cells are half-open boxes ``[lower + j*width, lower + (j+1)*width)``; for the
set conventions they are read as *closed* boxes (a box that only touches a
cell meets it).  A flat cell index is the row-major (C order, last dimension
fastest) combination of the per-dimension indices.  Periodic dimensions wrap:
their index arithmetic is modulo the count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Snap tolerance, in cells: a box face within this distance of a grid face is
#: taken to lie on it.  It only absorbs the rounding of decimal input
#: (``0.1 * 3 != 0.3``): a target may thus gain a cell that sticks out of it by
#: at most 1e-9 cell widths; obstacles are snapped outwards.
SNAP = 1e-9


@dataclass(frozen=True)
class Grid:
    """A uniform grid.

    Attributes
    ----------
    lower, upper : ndarray (d,), float64
    counts : ndarray (d,), int64
    periodic : ndarray (d,), bool
    names : tuple of str
    """

    lower: np.ndarray
    upper: np.ndarray
    counts: np.ndarray
    periodic: np.ndarray
    names: tuple

    @classmethod
    def from_states(cls, states):
        """Build the grid of a spec's ``states`` (a sequence of StateDim)."""
        return cls(
            lower=np.array([s.lower for s in states], dtype=np.float64),
            upper=np.array([s.upper for s in states], dtype=np.float64),
            counts=np.array([s.count for s in states], dtype=np.int64),
            periodic=np.array([bool(s.periodic) for s in states], dtype=bool),
            names=tuple(s.name for s in states),
        )

    @property
    def ndim(self) -> int:
        return len(self.counts)

    @property
    def width(self) -> np.ndarray:
        return (self.upper - self.lower) / self.counts

    @property
    def size(self) -> int:
        return int(np.prod(self.counts))

    @property
    def strides(self) -> np.ndarray:
        """Row-major strides of the flat index, int64 (d,)."""
        s = np.ones(self.ndim, dtype=np.int64)
        for i in range(self.ndim - 2, -1, -1):
            s[i] = s[i + 1] * self.counts[i + 1]
        return s

    def unravel(self, flat):
        """Per-dimension indices of flat cell indices: (d, M) int64."""
        return np.array(np.unravel_index(np.asarray(flat, dtype=np.int64), tuple(self.counts)))

    def centers(self, flat):
        """Centres of cells ``flat``: (d, M) float64."""
        idx = self.unravel(flat)
        return self.lower[:, None] + (idx + 0.5) * self.width[:, None]

    def locate(self, points):
        """Flat index of the cell containing each point, or -1 outside.

        Parameters
        ----------
        points : array_like (M, d)

        Returns
        -------
        ndarray (M,), int64
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        w = self.width
        rel = (p - self.lower) / w
        per = self.periodic
        if per.any():
            rel[:, per] = np.mod(rel[:, per], self.counts[per])
        idx = np.floor(rel).astype(np.int64)
        # rounding may land a point just below the upper bound (or a periodic
        # point just below lower, via mod) on index `count`
        inside = per | ((p >= self.lower) & (p <= self.upper))
        idx = np.where(inside & (idx == self.counts), self.counts - 1, idx)
        idx = np.where(inside & (idx == -1), 0, idx)
        ok = np.all((idx >= 0) & (idx < self.counts) & np.isfinite(p), axis=1)
        flat = np.where(ok, (np.clip(idx, 0, self.counts - 1) * self.strides).sum(axis=1), -1)
        return flat

    # ------------------------------------------------------------------ sets
    def _interval_cells(self, i, lo, hi, inner, margin=0.0):
        """Indices along dimension ``i`` of the cells inside (inner) or
        meeting (outer) the closed interval [lo, hi]; int64, sorted, unique.

        In cell units ``a = (lo - lower)/width``, ``b = (hi - lower)/width``,
        the closed cell ``[j, j+1]`` lies inside ``[a, b]`` iff ``ceil(a) <= j
        <= floor(b) - 1`` and meets it iff ``ceil(a) - 1 <= j <= floor(b)``
        (touching included).  With a ``margin`` ``m`` (in state units; the
        measurement error) the cell is inflated to ``[j - m/w, j + 1 + m/w]``:
        inside iff ``ceil(a + m/w) <= j <= floor(b - m/w) - 1``, meeting iff
        ``ceil(a - m/w) - 1 <= j <= floor(b + m/w)``.  Faces within
        :data:`SNAP` cells of a grid face are snapped onto it, towards more
        cells: decimal input such as ``0.3`` on cells of width ``0.1`` is read
        as the face it names.  On a periodic dimension both sets are taken
        on the circle (modulo the period): an interval of a period or more
        is the whole circle, inside which every cell lies, inflated or not.
        """
        n = int(self.counts[i])
        if lo == -np.inf and hi == np.inf:
            return np.arange(n)
        w = self.width[i]
        mz = float(margin) / w
        a = (lo - self.lower[i]) / w
        b = (hi - self.lower[i]) / w
        if inner:
            j0 = np.ceil(a + mz - SNAP) if np.isfinite(a) else -np.inf
            j1 = np.floor(b - mz + SNAP) - 1 if np.isfinite(b) else np.inf
        else:
            j0 = np.ceil(a - mz - SNAP) - 1 if np.isfinite(a) else -np.inf
            j1 = np.floor(b + mz + SNAP) if np.isfinite(b) else np.inf
        if self.periodic[i]:
            if not (np.isfinite(j0) and np.isfinite(j1)) or \
                    hi - lo >= self.upper[i] - self.lower[i]:
                # a closed interval of a period or more covers the whole
                # circle, so every (inflated) cell lies in it
                return np.arange(n)
            j0, j1 = int(j0), int(j1)
            if j1 < j0:
                return np.zeros(0, dtype=np.int64)
            if j1 - j0 + 1 >= n:
                return np.arange(n)
            return np.unique(np.mod(np.arange(j0, j1 + 1), n))
        j0 = int(max(j0, 0))
        j1 = int(min(j1, n - 1))
        return np.arange(j0, j1 + 1) if j1 >= j0 else np.zeros(0, dtype=np.int64)

    def box_mask(self, box, inner, margin=None):
        """Cells of a :class:`~symctl.spec.Box` (its bounds only; a box with a
        ``where`` condition goes through :func:`symctl.sets.region_mask`).

        Parameters
        ----------
        box : Box or sequence of (lo, hi)
        inner : bool
            ``True``: cells contained in the box (inner approximation, for
            targets).  ``False``: cells meeting the closed box, touching
            included (outer approximation, for obstacles).
        margin : array_like (d,), optional
            Inflate every cell by this much per dimension first (the
            measurement error ``z``): inner cells lie inside the box with
            their margin, outer cells meet it within their margin.

        Returns
        -------
        ndarray (N,), bool
        """
        if getattr(box, "where", None) is not None:
            raise ValueError("box_mask: this box has a 'where' condition; use symctl.sets.region_mask")
        bounds = box.bounds if hasattr(box, "bounds") else box
        m = np.zeros(self.ndim) if margin is None else np.broadcast_to(np.asarray(margin, float), (self.ndim,))
        per_dim = [self._interval_cells(i, lo, hi, inner, m[i]) for i, (lo, hi) in enumerate(bounds)]
        mask = np.zeros(tuple(self.counts), dtype=bool)
        if all(len(ix) for ix in per_dim):
            mask[np.ix_(*per_dim)] = True
        return mask.reshape(-1)

    def union_mask(self, boxes, inner, margin=None):
        """Union of :meth:`box_mask` over ``boxes``: (N,) bool."""
        mask = np.zeros(self.size, dtype=bool)
        for b in boxes:
            mask |= self.box_mask(b, inner, margin)
        return mask

    def box_inside_domain(self, box):
        """Whether a box meets the domain at all (periodic dims always do)."""
        bounds = box.bounds if hasattr(box, "bounds") else box
        for i, (lo, hi) in enumerate(bounds):
            if self.periodic[i]:
                continue
            if hi < self.lower[i] or lo > self.upper[i]:
                return False
        return True
