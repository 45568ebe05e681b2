"""numba kernels over flat arrays (the hot loops of abstraction and solver).

Conventions shared by every kernel
----------------------------------
* A grid has ``d`` dimensions with ``counts`` (d,) int64, ``periodic`` (d,)
  uint8 and row-major ``strides`` (d,) int64.
* A pair ``(x, u)`` has the flat id ``p = x * nu + u``.
* Box transitions are factored (see :mod:`symctl.abstraction`): ``cls_of``
  (N,) int32 maps a cell to its class; ``off_lo``/``ext`` (n_class, nu, d)
  int32 give the successor box relative to the cell; ``valid`` (n_class, nu)
  uint8.
* ``inv_ptr``/``inv_k`` (CSR over ``q * nu + u`` for a class ``q``) list the
  classes ``k`` whose box under ``u``, restricted to the dependent dimensions,
  contains the dependent coordinates of class ``q``: the predecessors of a
  cell, factored.

``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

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


# ---------------------------------------------------------------- inverse
@njit(cache=True)
def build_inverse(counts, periodic, dep, cls_coords, off_lo, ext, valid):
    """Factored predecessors in the sub-grid of the dependent dimensions.

    Returns ``inv_ptr`` (n_class * nu + 1,) int64 and ``inv_k`` int32: the
    classes ``k`` whose box under ``u`` covers class ``q`` in every dependent
    dimension are ``inv_k[inv_ptr[q*nu+u]:inv_ptr[q*nu+u+1]]``.
    """
    n_class, nu, d = ext.shape
    nd = dep.shape[0]
    sub_counts = np.ones(max(nd, 1), dtype=np.int64)
    sub_per = np.zeros(max(nd, 1), dtype=np.int64)
    sub_strides = np.ones(max(nd, 1), dtype=np.int64)
    for a in range(nd):
        sub_counts[a] = counts[dep[a]]
        sub_per[a] = periodic[dep[a]]
    for a in range(nd - 2, -1, -1):
        sub_strides[a] = sub_strides[a + 1] * sub_counts[a + 1]
    cnt = np.zeros(n_class * nu + 1, dtype=np.int64)
    lo = np.zeros(max(nd, 1), dtype=np.int64)
    ex = np.ones(max(nd, 1), dtype=np.int64)
    maxv = 1
    for k in range(n_class):
        for u in range(nu):
            v = 1
            for a in range(nd):
                v *= ext[k, u, dep[a]]
            if v > maxv:
                maxv = v
    buf = np.empty(maxv, dtype=np.int64)
    for sweep in range(2):
        if sweep == 1:
            for t in range(1, cnt.shape[0]):
                cnt[t] += cnt[t - 1]
            inv_ptr = np.zeros(n_class * nu + 1, dtype=np.int64)
            inv_ptr[1:] = cnt[:-1]
            fill = inv_ptr[:-1].copy()
            inv_k = np.empty(cnt[-2] if cnt.shape[0] > 1 else 0, dtype=np.int32)
        for k in range(n_class):
            for u in range(nu):
                if not valid[k, u]:
                    continue
                bad = False
                for a in range(nd):
                    i = dep[a]
                    lo[a] = cls_coords[k, i] + off_lo[k, u, i]
                    ex[a] = ext[k, u, i]
                    if (not periodic[i]) and (lo[a] < 0 or lo[a] + ex[a] > counts[i]):
                        bad = True
                if bad:
                    continue
                if nd == 0:
                    m = 1
                    buf[0] = 0
                else:
                    m = box_cells(lo[:nd], ex[:nd], sub_counts[:nd], sub_per[:nd], sub_strides[:nd], buf)
                for t in range(m):
                    q = buf[t]
                    if sweep == 0:
                        cnt[q * nu + u] += 1
                    else:
                        inv_k[fill[q * nu + u]] = k
                        fill[q * nu + u] += 1
    return inv_ptr, inv_k


@njit(cache=True)
def build_inverse_deltas(counts, periodic, strides, dep_mask, cls_coords, off_lo, ext, inv_ptr,
                         inv_k):
    """Flat offsets ``x - y`` of the predecessors listed by each inverse entry.

    For entry ``e`` (class ``q``, input ``u``, class ``k``), the cells ``x``
    of class ``k`` whose box under ``u`` contains a cell ``y`` of class ``q``
    are ``y + delta[dptr[e]:dptr[e+1]]`` whenever ``y``'s indices lie in
    ``[ylo[e], yhi[e]]`` (no clipping at the border, no wrap); other cells
    take the general path (:func:`pred_box`).

    Returns ``dptr`` (n_entries + 1,) int64, ``delta`` int64, ``ylo``/``yhi``
    (n_entries, d) int64.
    """
    n_class, nu, d = ext.shape
    ne = inv_k.shape[0]
    dptr = np.zeros(ne + 1, dtype=np.int64)
    ylo = np.zeros((ne, d), dtype=np.int64)
    yhi = np.zeros((ne, d), dtype=np.int64)
    qs = np.empty(ne, dtype=np.int64)
    us = np.empty(ne, dtype=np.int64)
    for q in range(n_class):
        for u in range(nu):
            for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                qs[e] = q
                us[e] = u
    for e in range(ne):
        k = inv_k[e]
        u = us[e]
        v = 1
        for i in range(d):
            if dep_mask[i]:
                ylo[e, i] = 0
                yhi[e, i] = counts[i] - 1
            else:
                lo = ext[k, u, i]
                # y_i - off_hi >= 0 and y_i - off_lo <= n - 1
                ylo[e, i] = off_lo[k, u, i] + ext[k, u, i] - 1
                yhi[e, i] = counts[i] - 1 + off_lo[k, u, i]
                if ext[k, u, i] >= counts[i]:
                    ylo[e, i] = 1
                    yhi[e, i] = 0  # never: always the general path
                v *= lo
        dptr[e + 1] = dptr[e] + v
    delta = np.empty(dptr[ne], dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    ex = np.empty(d, dtype=np.int64)
    idx = np.zeros(d, dtype=np.int64)
    for e in range(ne):
        k = inv_k[e]
        u = us[e]
        q = qs[e]
        n = dptr[e + 1] - dptr[e]
        for i in range(d):
            if dep_mask[i]:
                lo[i] = cls_coords[k, i] - cls_coords[q, i]
                ex[i] = 1
            else:
                lo[i] = -(off_lo[k, u, i] + ext[k, u, i] - 1)
                ex[i] = ext[k, u, i]
            idx[i] = 0
        for t in range(n):
            f = 0
            for i in range(d):
                f += (lo[i] + idx[i]) * strides[i]
            delta[dptr[e] + t] = f
            i = d - 1
            while i >= 0:
                idx[i] += 1
                if idx[i] < ex[i]:
                    break
                idx[i] = 0
                i -= 1
    return dptr, delta, ylo, yhi


# ---------------------------------------------------------------- heap
@njit(cache=True, nogil=True)
def heap_push(hv, hx, n, v, x):
    if n == hv.shape[0]:
        hv2 = np.empty(2 * n + 16, dtype=hv.dtype)
        hx2 = np.empty(2 * n + 16, dtype=hx.dtype)
        hv2[:n] = hv[:n]
        hx2[:n] = hx[:n]
        hv, hx = hv2, hx2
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
    return hv, hx, n + 1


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
BOX = 0
CSR = 1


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


@njit(cache=True, nogil=True, inline='always')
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


@njit(cache=True, nogil=True, inline='always')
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


@njit(cache=True, nogil=True, inline='always')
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


# ---------------------------------------------------------------- solver
@njit(cache=True, nogil=True)
def dijkstra(S, cells, final, final_list, V, inp, scan, fixed, prog):
    """Worst-case shortest paths (Gallo's hypergraph Dijkstra, as in SCOTS)
    on the cells ``cells``, given the values of the ``final`` cells:

        V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]   for x in cells

    with the minimizing input in ``inp`` (the first pair to finish with the
    least value).  Each cell is finalized once, in order of value; a pair is
    evaluated when its last non-final successor is finalized.  A cell whose
    tentative value cannot improve any more (``V[x] <= v + min_u g(x, u)``
    with ``v`` the value being finalized) is skipped.

    Parameters
    ----------
    S : system tuple
    cells : (M,) int64
        Cells to solve; not final, ``V = inf`` on entry.
    final : (N,) uint8, in/out
    final_list : (F,) int64
        When given (F > 0), the final cells whose predecessors' counters
        start at the box volume minus these (fast when few cells are final,
        as in a full synthesis); when empty, every box is scanned.
    V : (N,) float64, in/out
    inp : (N,) int32, in/out
    scan : bool
        Take the max over the whole successor set when a pair finishes
        (needed when final cells may exceed the popped value, as in a local
        repair); otherwise the last finalized successor's value.
    fixed : (N,) int32 or (0,)
        When given, only the pair (x, fixed[x]) of each cell is used: the
        closed-loop cost of a fixed controller (policy evaluation).
    prog : (1,) int64
        Progress: the number of cells finalized so far, updated as it runs
        (the kernel releases the GIL, so another thread can report it).

    Returns
    -------
    int : number of cells finalized.
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    M = cells.shape[0]
    buf, j, lo, ex, sc = workspace(S)
    buf2, j2, lo2, ex2, sc2 = workspace(S)
    use_fixed = fixed.shape[0] > 0
    d = counts.shape[0]
    # per-pair arrays are indexed by the cell itself when the region is a large
    # part of the grid (dense), else by the cell's position in ``cells``
    dense = M > N // 8
    if dense:
        ridx = np.empty(0, dtype=np.int64)
        counter = np.full(N * nu, -1, dtype=np.int32)
        gmin = np.full(N, INF)
    else:
        ridx = np.full(N, -1, dtype=np.int64)
        for i in range(M):
            ridx[cells[i]] = i
        counter = np.full(M * nu, -1, dtype=np.int32)
        gmin = np.full(M, INF)
    by_inverse = final_list.shape[0] > 0
    for i in range(M):
        x = cells[i]
        r = x if dense else i
        k = 0
        for u in range(nu):
            if use_fixed and fixed[x] != u:
                continue
            if by_inverse:
                if kind == BOX:
                    if u == 0 or use_fixed:
                        decode(x, cellco, j)
                        k = cls_of[x]
                    if not valid[k, u] or box_fails(j, off_lo[k, u], ext[k, u], counts,
                                                    periodic):
                        continue
                    m = 1
                    for a in range(counts.shape[0]):
                        m *= ext[k, u, a]
                else:
                    m = succ_count(kind, nu, counts, periodic, cellco, cls_of, off_lo, ext,
                                   valid, succ_ptr, x, u, j)
                    if m < 0:
                        continue
                counter[r * nu + u] = m
            elif kind == BOX:
                # the successor box walked by hand (a call with this many
                # arrays costs more than the walk): its non-final cells
                if u == 0 or use_fixed:
                    decode(x, cellco, j)
                    k = cls_of[x]
                if not valid[k, u]:
                    continue
                # (inlined by hand: calls that pass this many arrays cost
                # more than the walk)
                total = 1
                inside = True
                for i in range(d):
                    a0 = j[i] + off_lo[k, u, i]
                    if not periodic[i] and (a0 < 0 or a0 + ext[k, u, i] > counts[i]):
                        inside = False
                    total *= ext[k, u, i]
                    sc[i] = 0
                if not inside:
                    continue
                c = 0
                for _ in range(total):
                    yy = 0
                    for i in range(d):
                        a0 = j[i] + off_lo[k, u, i] + sc[i]
                        if periodic[i]:
                            a0 = a0 % counts[i]
                        yy += a0 * strides[i]
                    if not final[yy]:
                        c += 1
                    for i in range(d - 1, -1, -1):
                        sc[i] += 1
                        if sc[i] < ext[k, u, i]:
                            break
                        sc[i] = 0
                counter[r * nu + u] = c
            else:
                m = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid, succ_ptr, succ, cellco, x, u, buf, j, lo, ex, sc)
                if m < 0:
                    continue
                c = 0
                for t in range(m):
                    if not final[buf[t]]:
                        c += 1
                counter[r * nu + u] = c
            g = pair_cost(kind, nu, ccls_of, cost2d, cost1d, x, u)
            if g < gmin[r]:
                gmin[r] = g
    if by_inverse:
        for f in range(final_list.shape[0]):
            y = final_list[f]
            for u in range(nu):
                m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, cellco, y, u, buf, j, lo, ex, sc)
                for t in range(m):
                    r = buf[t] if dense else ridx[buf[t]]
                    if r >= 0 and counter[r * nu + u] > 0:
                        counter[r * nu + u] -= 1
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    for i in range(M):
        x = cells[i]
        r = x if dense else i
        for u in range(nu):
            if counter[r * nu + u] != 0:
                continue
            m = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid, succ_ptr, succ, cellco, x, u, buf2, j2, lo2, ex2, sc2)
            mx = -INF
            for t in range(m):
                if V[buf2[t]] > mx:
                    mx = V[buf2[t]]
            cand = pair_cost(kind, nu, ccls_of, cost2d, cost1d, x, u) + mx
            if cand < V[x] or (cand == V[x] and u < inp[x]):
                V[x] = cand
                inp[x] = u
                hv, hx, n = heap_push(hv, hx, n, cand, x)
    done = 0
    d = counts.shape[0]
    while n > 0:
        v, y, n = heap_pop(hv, hx, n)
        if final[y] or v > V[y]:
            continue
        final[y] = 1
        done += 1
        if (done & 1023) == 0:
            prog[0] = done
        if kind == BOX:
            decode(y, cellco, j)
            q = cls_of[y]
        for u in range(nu):
            if kind == BOX:
                # pred_cells, inlined by hand: this is the hottest loop of symctl
                m = 0
                for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                    fast = True
                    for i in range(d):
                        if j[i] < ylo[e, i] or j[i] > yhi[e, i]:
                            fast = False
                            break
                    if fast:
                        o = dptr[e]
                        for a in range(dptr[e + 1] - o):
                            buf[m] = y + delta[o + a]
                            m += 1
                    elif pred_box(j, u, inv_k[e], counts, periodic, dep_mask, cls_coords,
                                  off_lo, ext, lo, ex):
                        m += box_cells_s(lo, ex, counts, periodic, strides, buf[m:], sc)
            else:
                m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, cellco, y, u, buf, j, lo, ex, sc)
            for t in range(m):
                x = buf[t]
                if dense:
                    r = x
                else:
                    r = ridx[x]
                    if r < 0:
                        continue
                if V[x] <= v + gmin[r]:
                    continue
                c = counter[r * nu + u]
                if c <= 0:
                    continue
                c -= 1
                counter[r * nu + u] = c
                if c == 0 and not final[x]:
                    if scan and kind == BOX:
                        decode(x, cellco, j2)
                        kx = cls_of[x]
                        total = 1
                        for i in range(d):
                            total *= ext[kx, u, i]
                            sc2[i] = 0
                        mx = -INF
                        for _ in range(total):
                            yy = 0
                            for i in range(d):
                                a0 = j2[i] + off_lo[kx, u, i] + sc2[i]
                                if periodic[i]:
                                    a0 = a0 % counts[i]
                                yy += a0 * strides[i]
                            if V[yy] > mx:
                                mx = V[yy]
                            for i in range(d - 1, -1, -1):
                                sc2[i] += 1
                                if sc2[i] < ext[kx, u, i]:
                                    break
                                sc2[i] = 0
                    elif scan:
                        m2 = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid, succ_ptr, succ, cellco, x, u, buf2, j2, lo2, ex2, sc2)
                        mx = -INF
                        for a in range(m2):
                            if V[buf2[a]] > mx:
                                mx = V[buf2[a]]
                    else:
                        mx = v
                    cand = pair_cost(kind, nu, ccls_of, cost2d, cost1d, x, u) + mx
                    if cand < V[x] or (cand == V[x] and u < inp[x]):
                        V[x] = cand
                        inp[x] = u
                        hv, hx, n = heap_push(hv, hx, n, cand, x)
    return done


# ---------------------------------------------------------------- prefix sums
@njit(cache=True, nogil=True)
def sat_count(sat, sst, counts, periodic, lo, ex, ia, ib, nint):
    """Number of marked cells in the cell box ``lo .. lo + ex - 1`` (wrapped
    in periodic dims) from the summed-area table ``sat`` of the mask
    (padded shape ``counts + 1``, flat strides ``sst``): O(2^d) per box piece.
    ``ia``/``ib`` (2, d) and ``nint`` (d,) are scratch."""
    d = counts.shape[0]
    for i in range(d):
        n = counts[i]
        s = lo[i]
        ln = ex[i]
        if periodic[i]:
            s = s % n
            if ln >= n:
                ia[0, i] = 0
                ib[0, i] = n - 1
                nint[i] = 1
            elif s + ln <= n:
                ia[0, i] = s
                ib[0, i] = s + ln - 1
                nint[i] = 1
            else:
                ia[0, i] = s
                ib[0, i] = n - 1
                ia[1, i] = 0
                ib[1, i] = s + ln - 1 - n
                nint[i] = 2
        else:
            ia[0, i] = s
            ib[0, i] = s + ln - 1
            nint[i] = 1
    ncombo = 1
    for i in range(d):
        ncombo *= nint[i]
    total = 0
    for c in range(ncombo):
        for corner in range(1 << d):
            idx = 0
            sign = 1
            r = c
            for i in range(d):
                pick = r % nint[i]
                r //= nint[i]
                if (corner >> i) & 1:
                    idx += (ib[pick, i] + 1) * sst[i]
                else:
                    idx += ia[pick, i] * sst[i]
                    sign = -sign
            total += sign * sat[idx]
    return total


# ---------------------------------------------------------------- insertion
@njit(cache=True, nogil=True)
def _grow(a, n):
    if n < a.shape[0]:
        return a
    b = np.empty(2 * a.shape[0] + 16, dtype=a.dtype)
    b[:n] = a[:n]
    return b


@njit(cache=True)
def backward_closure(S, seeds, inp, mark):
    """Cells whose closed loop under ``inp`` can reach ``seeds``:

        A = mu A'. seeds  u  { x : inp[x] = u >= 0, F(x, u) meets A' }

    ``mark`` (N,) uint8 is set on A (and must be 0 on entry outside the
    seeds); returns the cells of A, seeds first, int64.
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    q = np.empty(max(16, 4 * seeds.shape[0]), dtype=np.int64)
    n = 0
    for s in seeds:
        if not mark[s]:
            mark[s] = 1
            q = _grow(q, n)
            q[n] = s
            n += 1
    h = 0
    while h < n:
        y = q[h]
        h += 1
        for u in range(nu):
            m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, cellco, y, u, buf, j, lo, ex, sc)
            for t in range(m):
                x = buf[t]
                if mark[x] or inp[x] != u:
                    continue
                mark[x] = 1
                q = _grow(q, n)
                q[n] = x
                n += 1
    return q[:n].copy()


@njit(cache=True)
def affected_region(S, new, V, inp, forbidden):
    """Cells whose optimal value must increase when ``new`` becomes forbidden.

    With ``V`` the optimal values before, a cell keeps its value exactly when
    some input attains ``V(x) = g(x, u) + max V(F(x, u))`` with no successor
    affected (obstacles only grow, so ``V`` is a lower bound of the new
    optimum); otherwise it is affected.  The successors of an attaining input
    have smaller values (``g > 0``), so examining, in increasing order of
    ``V``, the cells whose own input (which attains ``V``) reaches an
    affected cell decides every cell after its successors; a cell whose own
    input reaches none keeps its value and input.  Unaffected cells whose input lost its optimality take an
    attaining one (written to ``inp``).

    ``forbidden`` (N,) uint8: obstacles, with ``new`` already marked.
    Returns the affected cells other than ``new`` (int64); re-solving them
    with the other values fixed gives the new optimum.
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    out2, j2, lo2, ex2, sc2 = workspace(S)
    d = counts.shape[0]
    state = np.zeros(N, dtype=np.uint8)  # 1 queued, 2 affected, 3 kept
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    for t in range(new.shape[0]):
        state[new[t]] = 2
    res = np.empty(16, dtype=np.int64)
    nres = 0
    # seeds: predecessors of the new cells
    q = new.copy()
    nq = q.shape[0]
    h = 0
    while True:
        while h < nq:
            z = q[h]
            h += 1
            if kind == BOX:
                decode(z, cellco, j)
                qz = cls_of[z]
            for u in range(nu):
                if kind == BOX:
                    # pred_cells, inlined by hand (a call with this many
                    # arrays costs more than the loop)
                    m = 0
                    for e in range(inv_ptr[qz * nu + u], inv_ptr[qz * nu + u + 1]):
                        fast = True
                        for i in range(d):
                            if j[i] < ylo[e, i] or j[i] > yhi[e, i]:
                                fast = False
                                break
                        if fast:
                            o = dptr[e]
                            for a in range(dptr[e + 1] - o):
                                buf[m] = z + delta[o + a]
                                m += 1
                        elif pred_box(j, u, inv_k[e], counts, periodic, dep_mask, cls_coords,
                                      off_lo, ext, lo, ex):
                            m += box_cells_s(lo, ex, counts, periodic, strides, buf[m:], sc)
                else:
                    m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords,
                                   dep_mask, off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi,
                                   pred_ptr, pred_x, cellco, z, u, buf, j, lo, ex, sc)
                for t in range(m):
                    x = buf[t]
                    # only a cell whose own (attaining) input may reach z
                    # can lose its value
                    if state[x] != 0 or inp[x] != u or forbidden[x]:
                        continue
                    state[x] = 1
                    hv, hx, n = heap_push(hv, hx, n, V[x], x)
        if n == 0:
            break
        v, x, n = heap_pop(hv, hx, n)
        keep = -1
        if kind == BOX:
            decode(x, cellco, j2)
            kx = cls_of[x]
        cx = ccls_of[x] if kind == BOX else 0
        for u in range(nu):
            if u == inp[x]:
                continue  # it reaches an affected cell
            g = cost2d[cx, u] if kind == BOX else cost1d[x * nu + u]
            mx = -INF
            ok = True
            if kind == BOX:
                # the successor box, walked by hand with an early exit
                if not valid[kx, u]:
                    continue
                total = 1
                for i in range(d):
                    lo2[i] = j2[i] + off_lo[kx, u, i]
                    ex2[i] = ext[kx, u, i]
                    if not periodic[i] and (lo2[i] < 0 or lo2[i] + ex2[i] > counts[i]):
                        ok = False
                    total *= ex2[i]
                    sc2[i] = 0
                if not ok:
                    continue
                for _ in range(total):
                    y = 0
                    for i in range(d):
                        c = lo2[i] + sc2[i]
                        if periodic[i]:
                            c = c % counts[i]
                        y += c * strides[i]
                    # an affected or forbidden successor, or one whose value
                    # already exceeds V(x) - g: the pair cannot attain V(x)
                    if state[y] == 2 or forbidden[y] or g + V[y] > v:
                        ok = False
                        break
                    if V[y] > mx:
                        mx = V[y]
                    for i in range(d - 1, -1, -1):
                        sc2[i] += 1
                        if sc2[i] < ex2[i]:
                            break
                        sc2[i] = 0
            else:
                m2 = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid,
                                succ_ptr, succ, cellco, x, u, out2, j2, lo2, ex2, sc2)
                if m2 < 0:
                    continue
                for b in range(m2):
                    y = out2[b]
                    if state[y] == 2 or forbidden[y] or g + V[y] > v:
                        ok = False
                        break
                    if V[y] > mx:
                        mx = V[y]
            if ok and g + mx == v:
                keep = u
                break
        if keep >= 0:
            state[x] = 3
            inp[x] = keep
        else:
            state[x] = 2
            res = _grow(res, nres)
            res[nres] = x
            nres += 1
            q = _grow(q, nq)
            q[nq] = x
            nq += 1
    return res[:nres].copy()


@njit(cache=True, nogil=True)
def _is_dead(dead, nw, y, u):
    return (dead[y * nw + u // 64] >> np.uint64(u % 64)) & np.uint64(1)


@njit(cache=True, nogil=True)
def _kill(dead, nw, y, u):
    dead[y * nw + u // 64] |= np.uint64(1) << np.uint64(u % 64)


@njit(cache=True)
def first_values(cells, vals, N):
    """The distinct cells of ``cells`` (int64, in ``0 .. N-1``), in order of
    first appearance, with the value of ``vals`` (int32) at their first
    appearance."""
    seen = np.zeros(N, dtype=np.uint8)
    oc = np.empty(cells.shape[0], dtype=np.int64)
    ov = np.empty(cells.shape[0], dtype=np.int32)
    n = 0
    for i in range(cells.shape[0]):
        c = cells[i]
        if not seen[c]:
            seen[c] = 1
            oc[n] = c
            ov[n] = vals[i]
            n += 1
    return oc[:n].copy(), ov[:n].copy()


def set_threads(n):
    """Set the number of threads of the parallel kernels; returns the old one."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return old


@njit(cache=True)
def stopgap_wave(S, F, inp, forbidden, dead):
    """One wave of Algorithm 1 (restated in ``algorithm-1.md``).

    For every cell ``z`` of ``F`` (forbidden in the previous wave) and every
    cell ``y`` whose *current* input ``u = inp[y]`` may reach ``z``
    (``y in pred(z, u)``): TRYFINDALTERNATIVE(y) takes the first other input
    whose successors are all valid (not forbidden, and a target or a cell with
    a symbol), or else ``y`` loses its symbol and is forbidden.

    ``dead`` (N * ceil(nu / 64),) uint64 marks pairs known to reach a
    forbidden cell; forbidden cells only grow, so a dead pair is never
    scanned again (each pair is scanned at most twice over all waves).

    Returns the cells forbidden in this wave, the cells whose input was
    rewritten (both int64; the latter may repeat) and, per rewrite, the input
    it replaced (int32).
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    out2, j2, lo2, ex2, sc2 = workspace(S)
    nw = (nu + 63) // 64
    Fn = np.empty(16, dtype=np.int64)
    nn = 0
    changed = np.empty(16, dtype=np.int64)
    was = np.empty(16, dtype=np.int32)
    nch = 0
    d = counts.shape[0]
    for a in range(F.shape[0]):
        z = F[a]
        if kind == BOX:
            decode(z, cellco, j)
            qz = cls_of[z]
        for u in range(nu):
            if kind == BOX:
                # pred_cells, inlined by hand (a call with this many arrays
                # costs more than the loop)
                m = 0
                for e in range(inv_ptr[qz * nu + u], inv_ptr[qz * nu + u + 1]):
                    fast = True
                    for i in range(d):
                        if j[i] < ylo[e, i] or j[i] > yhi[e, i]:
                            fast = False
                            break
                    if fast:
                        o = dptr[e]
                        for t in range(dptr[e + 1] - o):
                            buf[m] = z + delta[o + t]
                            m += 1
                    elif pred_box(j, u, inv_k[e], counts, periodic, dep_mask, cls_coords,
                                  off_lo, ext, lo, ex):
                        m += box_cells_s(lo, ex, counts, periodic, strides, buf[m:], sc)
            else:
                m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords,
                               dep_mask, off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi,
                               pred_ptr, pred_x, cellco, z, u, buf, j, lo, ex, sc)
            for t in range(m):
                y = buf[t]
                if inp[y] != u or forbidden[y]:
                    continue
                _kill(dead, nw, y, u)
                found = False
                if kind == BOX:
                    decode(y, cellco, j2)
                    ky = cls_of[y]
                for u2 in range(nu):
                    if u2 == u or _is_dead(dead, nw, y, u2):
                        continue
                    if kind == BOX:
                        # the successor box, walked by hand with an early exit
                        ok = valid[ky, u2] != 0
                        total = 1
                        for i in range(d):
                            lo2[i] = j2[i] + off_lo[ky, u2, i]
                            ex2[i] = ext[ky, u2, i]
                            if not periodic[i] and (lo2[i] < 0 or lo2[i] + ex2[i] > counts[i]):
                                ok = False
                            total *= ex2[i]
                            sc2[i] = 0
                        if ok:
                            for _ in range(total):
                                w = 0
                                for i in range(d):
                                    c = lo2[i] + sc2[i]
                                    if periodic[i]:
                                        c = c % counts[i]
                                    w += c * strides[i]
                                if forbidden[w] or inp[w] == -1:
                                    ok = False
                                    break
                                for i in range(d - 1, -1, -1):
                                    sc2[i] += 1
                                    if sc2[i] < ex2[i]:
                                        break
                                    sc2[i] = 0
                    else:
                        m2 = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext,
                                        valid, succ_ptr, succ, cellco, y, u2, out2, j2, lo2, ex2,
                                        sc2)
                        ok = m2 >= 0
                        for b in range(max(m2, 0)):
                            w = out2[b]
                            if forbidden[w] or inp[w] == -1:
                                ok = False
                                break
                    if ok:
                        inp[y] = u2
                        found = True
                        break
                    _kill(dead, nw, y, u2)
                changed = _grow(changed, nch)
                was = _grow(was, nch)
                changed[nch] = y
                was[nch] = u
                nch += 1
                if not found:
                    inp[y] = -1
                    forbidden[y] = 1
                    Fn = _grow(Fn, nn)
                    Fn[nn] = y
                    nn += 1
    return Fn[:nn].copy(), changed[:nch].copy(), was[:nch].copy()


@njit(cache=True, parallel=True)
def stopgap_wave_sat(S, cand, inp, forbidden, dead, sat, sst, wlo, wcounts):
    """The same wave by box-meets-set queries (box systems): every cell of
    ``cand`` (unique; a superset of the cells whose current box meets the
    last wave's forbidden cells) whose current box meets an invalid cell, per
    the summed-area table ``sat`` of the invalid cells at the start of the
    wave over the window ``wlo .. wlo + wcounts - 1`` (full in periodic dims;
    strides ``sst``), takes the first other input whose box meets none, or is
    forbidden.  Cells forbidden during the wave are found again by the next
    one, so the waves reach the same fixpoint as :func:`stopgap_wave`.

    Each candidate's decision reads only the table, so the candidates are
    examined in parallel (and the result does not depend on the threads).
    Returns what :func:`stopgap_wave` returns."""
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    d = counts.shape[0]
    nw = (nu + 63) // 64
    M = cand.shape[0]
    status = np.zeros(M, dtype=np.int8)  # 1: input rewritten, 2: forbidden
    old = np.empty(M, dtype=np.int32)
    nchunk = 64
    for ch in prange(nchunk):
        j = np.empty(d, dtype=np.int64)
        lo = np.empty(d, dtype=np.int64)
        ex = np.empty(d, dtype=np.int64)
        ia = np.zeros((2, d), dtype=np.int64)
        ib = np.zeros((2, d), dtype=np.int64)
        nint = np.ones(d, dtype=np.int64)
        for a in range(ch * M // nchunk, (ch + 1) * M // nchunk):
            y = cand[a]
            if forbidden[y] or inp[y] < 0:
                continue
            u = inp[y]
            old[a] = u
            decode(y, cellco, j)
            k = cls_of[y]
            for i in range(d):
                lo[i] = j[i] + off_lo[k, u, i] - wlo[i]
                ex[i] = ext[k, u, i]
            if sat_count(sat, sst, wcounts, periodic, lo, ex, ia, ib, nint) == 0:
                continue
            _kill(dead, nw, y, u)
            found = False
            for u2 in range(nu):
                if u2 == u or _is_dead(dead, nw, y, u2):
                    continue
                ok = valid[k, u2] and not box_fails(j, off_lo[k, u2], ext[k, u2], counts,
                                                    periodic)
                if ok:
                    for i in range(d):
                        lo[i] = j[i] + off_lo[k, u2, i] - wlo[i]
                        ex[i] = ext[k, u2, i]
                    ok = sat_count(sat, sst, wcounts, periodic, lo, ex, ia, ib, nint) == 0
                if ok:
                    inp[y] = u2
                    found = True
                    break
                _kill(dead, nw, y, u2)
            if found:
                status[a] = 1
            else:
                inp[y] = -1
                forbidden[y] = 1
                status[a] = 2
    nF = 0
    nch = 0
    for a in range(M):
        if status[a] == 2:
            nF += 1
        if status[a] != 0:
            nch += 1
    Fn = np.empty(nF, dtype=np.int64)
    changed = np.empty(nch, dtype=np.int64)
    was = np.empty(nch, dtype=np.int32)
    nF = 0
    nch = 0
    for a in range(M):
        if status[a] == 2:
            Fn[nF] = cand[a]
            nF += 1
        if status[a] != 0:
            changed[nch] = cand[a]
            was[nch] = old[a]
            nch += 1
    return Fn, changed, was
