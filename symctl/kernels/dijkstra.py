"""The solver: Gallo's hypergraph Dijkstra over a system tuple."""

from __future__ import annotations

import numpy as np
from ._jit import njit

from .boxes import (  # noqa: F401
    BOX,
    INF,
    box_cells_s,
    box_fails,
    decode,
    heap_add,
    heap_pop,
    heap_push,
    heap_room,
    pair_cost,
    pred_box,
    pred_cells,
    succ_cells,
    succ_count,
    workspace,
)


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
        repair); otherwise the last finalized successor's value.  Without
        ``final_list``, on a region of at most ``N / 8`` cells, the max over
        the successors that are final on entry is taken once, while the
        counters are set, and a pair that finishes has ``max(that, v)``:
        its other successors were finalized in order of value, the last one
        at ``v`` (the same double as a walk over them all).
    fixed : (N,) int32 or (0,)
        When given, only the pair (x, fixed[x]) of each cell is used: the
        closed-loop cost of a fixed controller (policy evaluation).
    prog : (1,) or (2,) int64
        Progress: the number of cells finalized so far, updated as it runs
        (the kernel releases the GIL, so another thread can report it); a
        non-zero ``prog[1]`` stops the kernel at its next report (the caller
        was interrupted: the values are then incomplete).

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
    # (scan without the inverse start, on a sparse region: the max over the
    # successors final on entry, per pair, taken during the walk that counts
    # the others; a dense region keeps the walks: N * nu doubles more)
    use_maxf = scan and not by_inverse and not dense
    maxf = np.full(counter.shape[0] if use_maxf else 0, -INF)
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
                mf = -INF
                # rows of the box along the last dimension (stride 1): the
                # outer dimensions' offset once per row, then a run of cells
                last = d - 1
                e_last = ext[k, u, last]
                a_last = j[last] + off_lo[k, u, last]
                n_last = counts[last]
                wrap = periodic[last] != 0
                if wrap:
                    a_last = a_last % n_last
                for _ in range(total // e_last):
                    base = 0
                    for i in range(last):
                        a0 = j[i] + off_lo[k, u, i] + sc[i]
                        if periodic[i]:
                            a0 = a0 % counts[i]
                        base += a0 * strides[i]
                    a0 = a_last
                    for _a in range(e_last):
                        yy = base + a0
                        if not final[yy]:
                            c += 1
                        elif V[yy] > mf:
                            mf = V[yy]
                        a0 += 1
                        if wrap and a0 == n_last:
                            a0 = 0
                    for i in range(last - 1, -1, -1):
                        sc[i] += 1
                        if sc[i] < ext[k, u, i]:
                            break
                        sc[i] = 0
                counter[r * nu + u] = c
                if use_maxf:
                    maxf[r * nu + u] = mf
            else:
                m = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid, succ_ptr, succ, cellco, x, u, buf, j, lo, ex, sc)
                if m < 0:
                    continue
                c = 0
                mf = -INF
                for t in range(m):
                    if not final[buf[t]]:
                        c += 1
                    elif V[buf[t]] > mf:
                        mf = V[buf[t]]
                counter[r * nu + u] = c
                if use_maxf:
                    maxf[r * nu + u] = mf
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
            if use_maxf:
                mx = maxf[r * nu + u]  # (every successor is final)
            else:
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
    # pushes per finalized cell: at most one per predecessor pair
    room = nu * max(maxsucc, maxpred, 1)
    while n > 0:
        v, y, n = heap_pop(hv, hx, n)
        if final[y] or v > V[y]:
            continue
        # (the heap grows here, between cells: an array rebound inside the
        # loops below would cost reference counting on every pass of them)
        hv, hx = heap_room(hv, hx, n, room)
        final[y] = 1
        done += 1
        if (done & 1023) == 0:
            prog[0] = done
            if prog.shape[0] > 1 and prog[1] != 0:
                break  # the caller was interrupted (symctl.background)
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
                    if use_maxf:
                        mx = maxf[r * nu + u]
                        if v > mx:
                            mx = v
                    elif scan and kind == BOX:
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
                        n = heap_add(hv, hx, n, cand, x)
    return done
