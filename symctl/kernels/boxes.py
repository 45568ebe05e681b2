"""Box walks, the kernels' system tuple, successor/predecessor enumeration and a binary heap."""

from __future__ import annotations

import numpy as np
from ._jit import njit
from .codes import BOX, CSR  # noqa: F401  (the system tuple's kinds)

INF = np.inf


@njit(cache=True, nogil=True, inline='always')
def decode(x, cellco, out):
    """Per-dimension indices of flat cell ``x`` into ``out`` (d,) int64, read
    from the precomputed ``cellco`` (N, d) int32 (integer division is slow)."""
    for i in range(cellco.shape[1]):
        out[i] = cellco[x, i]


@njit(cache=True, nogil=True, inline='always')
def box_fails(j, lo_off, ext, counts, periodic):
    """Whether the box ``j + lo_off .. + ext - 1`` leaves a non-periodic dimension."""
    for i in range(counts.shape[0]):
        if periodic[i]:
            continue
        lo = j[i] + lo_off[i]
        if lo < 0 or lo + ext[i] > counts[i]:
            return True
    return False


@njit(cache=True, nogil=True)
def box_cells(lo, ext, counts, periodic, strides, out):
    idx = np.zeros(counts.shape[0], dtype=np.int64)
    return box_cells_s(lo, ext, counts, periodic, strides, out, idx)


@njit(cache=True, nogil=True, inline='always')
def box_cells_s(lo, ext, counts, periodic, strides, out, idx):
    """Write the flat indices of the cell box ``lo .. lo + ext - 1`` into
    ``out`` (row-major order) and return how many.  ``lo`` may be unwrapped in
    periodic dims; in non-periodic dims the box must lie inside the grid."""
    d = counts.shape[0]
    n = 1
    for i in range(d):
        n *= ext[i]
    if n <= 0:
        return 0
    last = d - 1
    # innermost dimension: a contiguous run unless it wraps
    l0 = lo[last]
    e0 = ext[last]
    if periodic[last]:
        l0 = l0 % counts[last]
    wrap = l0 + e0 > counts[last]
    for i in range(d):
        idx[i] = 0
    t = 0
    outer = n // e0
    for _ in range(outer):
        base = 0
        for i in range(last):
            c = lo[i] + idx[i]
            if periodic[i]:
                c = c % counts[i]
            base += c * strides[i]
        if wrap:
            cl = counts[last]
            for a in range(e0):
                c = l0 + a
                if c >= cl:
                    c -= cl
                out[t] = base + c * strides[last]
                t += 1
        else:
            b = base + l0 * strides[last]
            sl = strides[last]
            for a in range(e0):
                out[t] = b + a * sl
                t += 1
        i = last - 1
        while i >= 0:
            idx[i] += 1
            if idx[i] < ext[i]:
                break
            idx[i] = 0
            i -= 1
    return n


@njit(cache=True, nogil=True, inline='always')
def advance(idx, ext, top):
    """One odometer step of ``idx[0..top]`` (the last index fastest) within
    ``0 <= idx[i] < ext[i]``: False once it has wrapped past the last one
    (``idx`` is then all zeros again)."""
    i = top
    while i >= 0:
        idx[i] += 1
        if idx[i] < ext[i]:
            return True
        idx[i] = 0
        i -= 1
    return False


@njit(cache=True, nogil=True)
def max_box_volume(ext):
    n_class, nu, d = ext.shape
    best = 1
    for k in range(n_class):
        for u in range(nu):
            v = 1
            for i in range(d):
                v *= ext[k, u, i]
            if v > best:
                best = v
    return best


@njit(cache=True, nogil=True)
def count_transitions(counts, periodic, dep_mask, cls_coords, off_lo, ext, valid):
    """Number of (cell, input, successor) triples of the pairs that do not
    fail: the pair's flag is set and its box stays inside every
    non-periodic dimension.

    Per class ``k`` and input ``u`` the box volume times the number of the
    class's cells whose box stays in the domain: per dimension all of them
    where it is periodic and not read (``counts[i]``), the class's own
    position where it is read (0 or 1), and where it is neither, the
    positions ``c`` with ``0 <= c + off_lo <= counts - ext``.

    Parameters
    ----------
    counts : (d,) int64
    periodic, dep_mask : (d,) uint8
    cls_coords : (n_class, d) int64
        The cell coordinates of each class in the dimensions it reads.
    off_lo, ext : (n_class, nu, d) int32
    valid : (n_class, nu) bool

    Returns
    -------
    int64
    """
    n_class, nu, d = ext.shape
    total = 0
    for k in range(n_class):
        for u in range(nu):
            if not valid[k, u]:
                continue
            w = 1
            for i in range(d):
                lo = np.int64(off_lo[k, u, i])
                ex = np.int64(ext[k, u, i])
                n = counts[i]
                w *= ex
                if periodic[i]:
                    if not dep_mask[i]:
                        w *= n
                elif dep_mask[i]:
                    first = lo + cls_coords[k, i]
                    if first < 0 or first > n - ex:
                        w = 0
                else:
                    m = min(n - 1, n - lo - ex) - max(0, -lo) + 1
                    w *= m if m > 0 else 0
                if w == 0:
                    break
            total += w
    return total


# ---------------------------------------------------------------- heap
@njit(cache=True, nogil=True)
def heap_push(hv, hx, n, v, x):
    """Push ``(v, x)``, growing the heap arrays when they are full; returns
    them and the new size."""
    if n == hv.shape[0]:
        hv, hx = heap_room(hv, hx, n, 1)
    return hv, hx, heap_add(hv, hx, n, v, x)


@njit(cache=True, nogil=True, inline='always')
def heap_add(hv, hx, n, v, x):
    """Push ``(v, x)`` on a heap with room for it (no reallocation: a loop
    that pushes need not rebind the arrays); returns the new size."""
    i = n
    hv[i] = v
    hx[i] = x
    while i > 0:
        p = (i - 1) // 2
        if hv[p] <= hv[i]:
            break
        hv[p], hv[i] = hv[i], hv[p]
        hx[p], hx[i] = hx[i], hx[p]
        i = p
    return n + 1


@njit(cache=True, nogil=True)
def heap_room(hv, hx, n, room):
    """The heap arrays (of any heap whose first ``n`` entries are used),
    reallocated (at least doubled) when fewer than ``room`` places are
    free."""
    if n + room <= hv.shape[0]:
        return hv, hx
    m = max(2 * hv.shape[0] + 16, n + room)
    hv2 = np.empty(m, dtype=hv.dtype)
    hx2 = np.empty(m, dtype=hx.dtype)
    hv2[:n] = hv[:n]
    hx2[:n] = hx[:n]
    return hv2, hx2


@njit(cache=True, nogil=True)
def heap_pop(hv, hx, n):
    v, x = hv[0], hx[0]
    n -= 1
    hv[0], hx[0] = hv[n], hx[n]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= n:
            break
        c = l
        r = l + 1
        if r < n and hv[r] < hv[l]:
            c = r
        if hv[i] <= hv[c]:
            break
        hv[c], hv[i] = hv[i], hv[c]
        hx[c], hx[i] = hx[i], hx[c]
        i = c
    return v, x, n


# ---------------------------------------------------------------- systems
# A *system* is a tuple of flat arrays that the generic kernels below read
# through succ_cells / pred_cells / pair_cost; ``kind`` selects the layout:
#
#   (kind, nu, N,
#    counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext, valid,
#    inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d,          # BOX
#    succ_ptr, succ, pred_ptr, pred_x, cost1d,                          # CSR
#    maxsucc, maxpred, cellco)
#
# Unused arrays of the other kind are empty.  The Python side builds them in
# :mod:`symctl.solver` (``BoxArrays.system()`` and ``CsrArrays.system()``).
# The kinds BOX and CSR live in :mod:`.codes` (imported above).


@njit(cache=True, nogil=True, inline='always')
def pred_box(yj, u, k, counts, periodic, dep_mask, cls_coords, off_lo, ext, lo, ex):
    """Cells ``x`` of class ``k`` whose box under ``u`` contains the cell with
    indices ``yj`` (given that class ``k`` covers it in the dependent dims):
    a box ``lo .. lo + ex - 1`` written into ``lo``/``ex``.  Returns False
    when it is empty."""
    d = counts.shape[0]
    for i in range(d):
        if dep_mask[i]:
            lo[i] = cls_coords[k, i]
            ex[i] = 1
        else:
            e_i = ext[k, u, i]
            hi_i = yj[i] - off_lo[k, u, i]
            lo_i = hi_i - e_i + 1
            if periodic[i]:
                lo[i] = lo_i
                ex[i] = e_i if e_i < counts[i] else counts[i]
            else:
                if lo_i < 0:
                    lo_i = 0
                if hi_i > counts[i] - 1:
                    hi_i = counts[i] - 1
                lo[i] = lo_i
                ex[i] = hi_i - lo_i + 1
                if ex[i] <= 0:
                    return False
    return True


# Each kernel unpacks the system's arrays once and passes them on explicitly:
# taking arrays out of a tuple inside a hot loop costs reference counting.


@njit(cache=True, nogil=True)
def workspace(S):
    """Scratch buffers for succ_cells / pred_cells: (out, j, lo, ex, scratch)."""
    d = max(S[3].shape[0], 1)
    n = max(S[25], S[26], 1)
    return (np.empty(n, dtype=np.int64), np.empty(d, dtype=np.int64),
            np.empty(d, dtype=np.int64), np.empty(d, dtype=np.int64),
            np.zeros(d, dtype=np.int64))


@njit(cache=True, nogil=True)
def succ_count(kind, nu, counts, periodic, cellco, cls_of, off_lo, ext, valid, succ_ptr, x, u, j):
    """Number of successors of pair (x, u), or -1 when the pair fails
    (its box leaves the domain, its successor is not finite, or the input is
    not available)."""
    if kind == BOX:
        k = cls_of[x]
        if not valid[k, u]:
            return -1
        decode(x, cellco, j)
        if box_fails(j, off_lo[k, u], ext[k, u], counts, periodic):
            return -1
        v = 1
        for i in range(counts.shape[0]):
            v *= ext[k, u, i]
        return v
    p = x * nu + u
    m = succ_ptr[p + 1] - succ_ptr[p]
    return m if m > 0 else -1


@njit(cache=True, nogil=True)
def succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid, succ_ptr, succ,
               cellco, x, u, out, j, lo, ex, sc):
    """Successors of pair (x, u) written into ``out``; returns their number,
    or -1 when the pair fails."""
    if kind == BOX:
        k = cls_of[x]
        if not valid[k, u]:
            return -1
        decode(x, cellco, j)
        if box_fails(j, off_lo[k, u], ext[k, u], counts, periodic):
            return -1
        for i in range(counts.shape[0]):
            lo[i] = j[i] + off_lo[k, u, i]
            ex[i] = ext[k, u, i]
        return box_cells_s(lo, ex, counts, periodic, strides, out, sc)
    p = x * nu + u
    a, b = succ_ptr[p], succ_ptr[p + 1]
    if b == a:
        return -1
    for t in range(b - a):
        out[t] = succ[a + t]
    return b - a


@njit(cache=True, nogil=True)
def pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
               inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, cellco, y, u, out, j, lo,
               ex, sc):
    """Cells ``x`` with ``y`` in the successor set of (x, u), written into
    ``out``; returns their number.  Pairs that fail may be listed: callers
    check the pair."""
    if kind == BOX:
        d = counts.shape[0]
        decode(y, cellco, j)
        q = cls_of[y]
        t = 0
        for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
            fast = True
            for i in range(d):
                if j[i] < ylo[e, i] or j[i] > yhi[e, i]:
                    fast = False
                    break
            if fast:
                o = dptr[e]
                for a in range(dptr[e + 1] - o):
                    out[t] = y + delta[o + a]
                    t += 1
            else:
                if not pred_box(j, u, inv_k[e], counts, periodic, dep_mask, cls_coords, off_lo,
                                ext, lo, ex):
                    continue
                t += box_cells_s(lo, ex, counts, periodic, strides, out[t:], sc)
        return t
    p = y * nu + u
    a, b = pred_ptr[p], pred_ptr[p + 1]
    for t in range(b - a):
        out[t] = pred_x[a + t]
    return b - a


@njit(cache=True, nogil=True, inline='always')
def pair_cost(kind, nu, ccls_of, cost2d, cost1d, x, u):
    if kind == BOX:
        return cost2d[ccls_of[x], u]
    return cost1d[x * nu + u]
