"""numba kernels over flat arrays (the hot loops of abstraction and solver).

Conventions shared by every kernel
----------------------------------
* A grid has ``d`` dimensions with ``counts`` (d,) int64, ``periodic`` (d,)
  uint8 and row-major ``strides`` (d,) int64.
* A pair ``(x, u)`` has the flat id ``p = x * nu + u`` in explicit systems;
  box kernels lay per-pair arrays out input-major, ``p = u * N + x``.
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
from numba import njit

INF = np.inf


@njit(cache=True, nogil=True)
def decode(x, counts, strides, out):
    """Per-dimension indices of flat cell ``x`` into ``out`` (d,) int64."""
    for i in range(counts.shape[0]):
        out[i] = (x // strides[i]) % counts[i]


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


# ---------------------------------------------------------------- solver
@njit(cache=True, nogil=True)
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


@njit(cache=True)
def box_pair_counters(counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
                      valid, inv_ptr, inv_k, final, solve, by_inverse):
    """Per pair, the number of successors that are not final yet.

    Pairs are laid out input-major: ``p = u * N + x``.  ``-1`` marks a pair
    that is not solved (its cell is not in ``solve``, its box leaves the
    domain, or its successor is not finite).  With ``by_inverse`` the count
    starts at the box volume and the final cells' predecessors are
    subtracted (fast when few cells are final); otherwise every box is
    scanned.  Returns ``counter`` (nu * N,) int32.
    """
    N = cls_of.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    counter = np.full(N * nu, -1, dtype=np.int32)
    buf = np.empty(max_box_volume(ext), dtype=np.int64)
    j = np.empty(d, dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    ex = np.empty(d, dtype=np.int64)
    for x in range(N):
        if not solve[x]:
            continue
        decode(x, counts, strides, j)
        k = cls_of[x]
        for u in range(nu):
            if not valid[k, u]:
                continue
            if box_fails(j, off_lo[k, u], ext[k, u], counts, periodic):
                continue
            if by_inverse:
                v = 1
                for i in range(d):
                    v *= ext[k, u, i]
                counter[u * N + x] = v
            else:
                for i in range(d):
                    lo[i] = j[i] + off_lo[k, u, i]
                    ex[i] = ext[k, u, i]
                m = box_cells(lo, ex, counts, periodic, strides, buf)
                c = 0
                for t in range(m):
                    if not final[buf[t]]:
                        c += 1
                counter[u * N + x] = c
    if by_inverse:
        for y in range(N):
            if not final[y]:
                continue
            decode(y, counts, strides, j)
            q = cls_of[y]
            for u in range(nu):
                for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                    if not pred_box(j, u, inv_k[e], counts, periodic, dep_mask, cls_coords,
                                    off_lo, ext, lo, ex):
                        continue
                    m = box_cells(lo, ex, counts, periodic, strides, buf)
                    for t in range(m):
                        p = u * N + buf[t]
                        if counter[p] > 0:
                            counter[p] -= 1
    return counter


@njit(cache=True)
def box_pair_max(x, u, counts, periodic, strides, cls_of, off_lo, ext, V, j, lo, ex, buf):
    """max of ``V`` over the successor box of pair (x, u)."""
    d = counts.shape[0]
    decode(x, counts, strides, j)
    k = cls_of[x]
    for i in range(d):
        lo[i] = j[i] + off_lo[k, u, i]
        ex[i] = ext[k, u, i]
    m = box_cells(lo, ex, counts, periodic, strides, buf)
    best = -INF
    for t in range(m):
        v = V[buf[t]]
        if v > best:
            best = v
    return best


@njit(cache=True)
def dijkstra_box(counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
                 inv_ptr, inv_k, ccls_of, cost, counter, V, inp, final, scan):
    """Worst-case shortest paths on a factored box abstraction (Gallo's
    hypergraph Dijkstra, as in SCOTS).

    Computes, for every cell with a solved pair, ``V(x) = min_u [g(x, u) +
    max_{y in F(x, u)} V(y)]`` given the values of the ``final`` cells, and
    the minimizing input (smallest index on ties at the moment of update).

    Parameters
    ----------
    counter : (nu * N,) int32, from :func:`box_pair_counters`; consumed.
    V : (N,) float64, in/out: final values on ``final`` cells, ``inf`` elsewhere.
    inp : (N,) int32, out: chosen input (unchanged where no pair finishes).
    final : (N,) uint8, in/out.
    scan : bool
        Recompute the pair's max over its whole box when it finishes
        (needed when final cells have values above the popped value, as in
        a local repair); ``False`` uses the last finalized successor's value.

    Returns
    -------
    int : number of cells finalized.
    """
    N = cls_of.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    buf = np.empty(max_box_volume(ext), dtype=np.int64)
    j = np.empty(d, dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    ex = np.empty(d, dtype=np.int64)
    yj = np.empty(d, dtype=np.int64)
    lo2 = np.empty(d, dtype=np.int64)
    ex2 = np.empty(d, dtype=np.int64)
    buf2 = np.empty(buf.shape[0], dtype=np.int64)
    scratch = np.zeros(d, dtype=np.int64)
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    # pairs whose successors are all final already
    for p in range(N * nu):
        if counter[p] == 0:
            u = p // N
            x = p - u * N
            if final[x]:
                continue
            cand = cost[ccls_of[x], u] + box_pair_max(x, u, counts, periodic, strides, cls_of,
                                                      off_lo, ext, V, j, lo, ex, buf)
            if cand < V[x] or (cand == V[x] and u < inp[x]):
                V[x] = cand
                inp[x] = u
                hv, hx, n = heap_push(hv, hx, n, cand, x)
    done = 0
    while n > 0:
        v, y, n = heap_pop(hv, hx, n)
        if final[y] or v > V[y]:
            continue
        final[y] = 1
        done += 1
        decode(y, counts, strides, yj)
        q = cls_of[y]
        for u in range(nu):
            base = u * N
            for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                k = inv_k[e]
                if not pred_box(yj, u, k, counts, periodic, dep_mask, cls_coords, off_lo, ext,
                                lo, ex):
                    continue
                m = box_cells_s(lo, ex, counts, periodic, strides, buf, scratch)
                for t in range(m):
                    x = buf[t]
                    c = counter[base + x]
                    if c <= 0:
                        continue
                    c -= 1
                    counter[base + x] = c
                    if c == 0 and not final[x]:
                        if scan:
                            mx = box_pair_max(x, u, counts, periodic, strides, cls_of,
                                              off_lo, ext, V, j, lo2, ex2, buf2)
                        else:
                            mx = v
                        cand = cost[ccls_of[x], u] + mx
                        if cand < V[x] or (cand == V[x] and u < inp[x]):
                            V[x] = cand
                            inp[x] = u
                            hv, hx, n = heap_push(hv, hx, n, cand, x)
    return done


@njit(cache=True)
def dijkstra_csr(nu, succ_ptr, succ, pred_ptr, pred_pair, cost, counter, V, inp, final, scan):
    """The same worst-case Dijkstra on an explicit transition system.

    ``succ_ptr``/``succ``: successors per pair; ``pred_ptr``/``pred_pair``:
    per cell, the pairs that have it as a successor (CSR); ``counter`` (n_pairs,)
    int32 counts non-final successors (-1: not solved); other arguments as in
    :func:`dijkstra_box`.
    """
    npairs = counter.shape[0]
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    for p in range(npairs):
        if counter[p] == 0:
            x = p // nu
            u = p - x * nu
            if final[x]:
                continue
            mx = -INF
            for t in range(succ_ptr[p], succ_ptr[p + 1]):
                if V[succ[t]] > mx:
                    mx = V[succ[t]]
            cand = cost[p] + mx
            if cand < V[x] or (cand == V[x] and u < inp[x]):
                V[x] = cand
                inp[x] = u
                hv, hx, n = heap_push(hv, hx, n, cand, x)
    done = 0
    while n > 0:
        v, y, n = heap_pop(hv, hx, n)
        if final[y] or v > V[y]:
            continue
        final[y] = 1
        done += 1
        for e in range(pred_ptr[y], pred_ptr[y + 1]):
            p = pred_pair[e]
            c = counter[p]
            if c <= 0:
                continue
            c -= 1
            counter[p] = c
            x = p // nu
            u = p - x * nu
            if c == 0 and not final[x]:
                if scan:
                    mx = -INF
                    for t in range(succ_ptr[p], succ_ptr[p + 1]):
                        if V[succ[t]] > mx:
                            mx = V[succ[t]]
                else:
                    mx = v
                cand = cost[p] + mx
                if cand < V[x] or (cand == V[x] and u < inp[x]):
                    V[x] = cand
                    inp[x] = u
                    hv, hx, n = heap_push(hv, hx, n, cand, x)
    return done
