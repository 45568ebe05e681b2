"""The independent check of ``symctl verify``: the successors of given pairs.

Written from the definitions of the transition systems alone (the
:mod:`symctl.abstraction` docstring for boxes, CSR lists for finite
systems), sharing no code with the solver's or the insertion's kernels: the
checker must not inherit their mistakes.  :mod:`symctl.verification` holds
the same contract in plain numpy (``engine="numpy"``), and the tests compare
the two bit for bit.

For each pair ``(cells[i], inputs[i])`` both kernels write

* ``fail[i]``: the pair has no successor set (a box system: ``valid`` is
  false, or the box leaves a non-periodic dimension; a finite system: an
  empty list);
* ``vmax[i]``: ``max V(y)`` over the successors ``y`` (``-inf`` when the
  pair fails);
* ``allok[i]``: every successor ``y`` has ``ok_mask[y]`` set (1 when the
  pair fails, or when ``ok_mask`` is empty: no mask).

A box pair's successors: with ``j`` the cell's index per dimension and ``k``
its class (the row-major index of ``j`` over ``dep_dims``, i.e.
``sum(j * cls_stride)``), the cells ``c`` with ``j + off_lo[k, u] <= c <=
j + off_lo[k, u] + ext[k, u] - 1`` per dimension, taken modulo the count in
a periodic dimension.  A cell or an input out of range, or a class beyond
the tables, fails; an extent below 1 (which file validation rejects) makes
an empty box, one beyond the count of a periodic dimension the whole
circle: no index is ever out of bounds, and the work per pair is at most
the grid.
"""

from __future__ import annotations

import numpy as np
from ._jit import njit


@njit(cache=True, nogil=True)
def box_pairs(counts, periodic, strides, cls_stride, off_lo, ext, valid, cells, inputs, values,
              ok_mask, fail, vmax, allok):
    """Successor checks of pairs of a factored box system.

    Parameters
    ----------
    counts : (d,) int64
    periodic : (d,) uint8
    strides : (d,) int64
        Row-major strides of the flat cell index.
    cls_stride : (d,) int64
        Stride of each dimension in the class index (0 outside ``dep_dims``).
    off_lo, ext : (n_class, nu, d) int32
    valid : (n_class, nu) uint8
    cells, inputs : (M,) int64
    values : (N,) float64
    ok_mask : (N,) uint8, or (0,) for no mask
    fail, vmax, allok : (M,) uint8, float64, uint8, out
    """
    d = counts.shape[0]
    n_class = valid.shape[0]
    nu = valid.shape[1]
    N = values.shape[0]
    ncell = 1
    for t in range(d):
        ncell *= counts[t]
    if (d < 1 or ncell != N or (ok_mask.shape[0] != 0 and ok_mask.shape[0] != N) or off_lo.shape[0] != n_class
            or ext.shape[0] != n_class or off_lo.shape[1] != nu or ext.shape[1] != nu
            or off_lo.shape[2] != d or ext.shape[2] != d or periodic.shape[0] != d
            or strides.shape[0] != d or cls_stride.shape[0] != d):
        raise ValueError("box_pairs: inconsistent array shapes")
    check = ok_mask.shape[0] == N
    last = d - 1
    n_last = counts[last]
    s_last = strides[last]
    lo = np.empty(d, dtype=np.int64)   # the box's first cell, wrapped
    ex = np.empty(d, dtype=np.int64)
    cur = np.empty(d, dtype=np.int64)  # the cell visited (dimensions 0 .. d-2)
    pos = np.empty(d, dtype=np.int64)  # its position in the box
    j = np.zeros(d, dtype=np.int64)    # the index per dimension of cell `prev`
    prev = -2  # (no cell: the first one is decoded by division)
    k = 0
    for i in range(cells.shape[0]):
        x = cells[i]
        u = inputs[i]
        fail[i] = 1
        vmax[i] = -np.inf
        allok[i] = 1
        if x < 0 or x >= N or u < 0 or u >= nu:
            continue
        # the cell's index per dimension (row-major) and its class: counted
        # on from the previous pair's cell when it is the next one (the
        # callers pass runs of consecutive cells), else by division
        if x != prev:
            if x == prev + 1:
                t = last
                j[t] += 1
                while j[t] == counts[t]:
                    j[t] = 0
                    t -= 1
                    j[t] += 1
            else:
                r = x
                for t in range(last, -1, -1):
                    j[t] = r % counts[t]
                    r //= counts[t]
            k = 0
            for t in range(d):
                k += j[t] * cls_stride[t]
            prev = x
        if k < 0 or k >= n_class or valid[k, u] == 0:
            continue
        leaves = False
        empty = False
        base = 0  # flat index of the visited cell without the last dimension
        for t in range(d):
            a = j[t] + off_lo[k, u, t]
            e = ext[k, u, t]
            if periodic[t]:
                a = a % counts[t]  # (Python's modulo: in 0 .. count - 1)
                if e > counts[t]:
                    e = counts[t]  # the same cells (a wider box repeats them)
            elif a < 0 or a + e > counts[t]:
                leaves = True
            if e < 1:
                empty = True
            lo[t] = a
            cur[t] = a
            ex[t] = e
            pos[t] = 0
            if t < last:
                base += a * strides[t]
        if leaves:
            continue
        fail[i] = 0
        if empty:
            continue
        m = -np.inf
        ok = True
        while True:
            # a run along the last dimension, wrapping at its count
            c = lo[last]
            if check:
                for _ in range(ex[last]):
                    y = base + c * s_last
                    v = values[y]
                    if v > m:
                        m = v
                    if ok_mask[y] == 0:
                        ok = False
                    c += 1
                    if c == n_last:
                        c = 0
            else:
                for _ in range(ex[last]):
                    v = values[base + c * s_last]
                    if v > m:
                        m = v
                    c += 1
                    if c == n_last:
                        c = 0
            # the next run: dimensions d-2 .. 0 count like an odometer
            t = last - 1
            while t >= 0:
                pos[t] += 1
                if pos[t] < ex[t]:
                    cur[t] += 1
                    base += strides[t]
                    if cur[t] == counts[t]:
                        cur[t] = 0
                        base -= counts[t] * strides[t]
                    break
                base += (lo[t] - cur[t]) * strides[t]
                cur[t] = lo[t]
                pos[t] = 0
                t -= 1
            if t < 0:
                break
        vmax[i] = m
        allok[i] = 1 if ok else 0


@njit(cache=True, nogil=True)
def csr_pairs(nu, succ_ptr, succ, cells, inputs, values, ok_mask, fail, vmax, allok):
    """Successor checks of pairs of a finite system (CSR lists over ``p = x *
    nu + u``; an empty list is an unavailable input).

    Parameters
    ----------
    nu : int
    succ_ptr : (N * nu + 1,) int64
    succ : (T,) int64
    cells, inputs : (M,) int64
    values : (N,) float64
    ok_mask : (N,) uint8, or (0,) for no mask
    fail, vmax, allok : (M,) uint8, float64, uint8, out

    A pair out of range fails; a list that runs beyond ``succ``, or a
    successor out of range (both rejected by file validation), counts as a
    successor of value ``inf`` outside the mask.
    """
    N = values.shape[0]
    T = succ.shape[0]
    P = succ_ptr.shape[0] - 1
    if ok_mask.shape[0] != 0 and ok_mask.shape[0] != N:
        raise ValueError("csr_pairs: inconsistent array shapes")
    check = ok_mask.shape[0] == N
    for i in range(cells.shape[0]):
        x = cells[i]
        u = inputs[i]
        fail[i] = 1
        vmax[i] = -np.inf
        allok[i] = 1
        if x < 0 or x >= N or u < 0 or u >= nu:
            continue
        p = x * nu + u
        if p >= P:
            continue
        a = succ_ptr[p]
        b = succ_ptr[p + 1]
        if a == b:
            continue
        fail[i] = 0
        m = -np.inf
        ok = True
        for t in range(a, b):
            if t < 0 or t >= T:
                m = np.inf
                ok = False
                continue
            y = succ[t]
            if y < 0 or y >= N:
                m = np.inf
                ok = False
                continue
            v = values[y]
            if v > m:
                m = v
            if check and ok_mask[y] == 0:
                ok = False
        vmax[i] = m
        allok[i] = 1 if ok else 0
