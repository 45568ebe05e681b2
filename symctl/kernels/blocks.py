"""Block kernels: the exact local solve of one block of a decomposed grid,
run once per round with the neighbours' values held fixed
(:mod:`symctl.blocks`, ``docs/distributed.md``).

A block is solved on its *window*: its own cells plus the halo, the cells
that its pairs' successor sets reach outside it.  The window is a grid of its
own (local indices, row-major); halo values are inputs.  The local system
tuple (built by :class:`symctl.blocks.BlockState`) is

    (kind, nu, Nw, Mb,
     wn, wper, wstr, blo, bhi, dep_mask, cstr, ccstr, cls_coords, off_lo, ext, valid, cost2d,
     inv_ptr, inv_k, dptr, delta, ylo, yhi, cellco,            # BOX
     succ_ptr, succ, pred_ptr, pred_x, cost1d,                  # CSR
     maxsucc, maxpred)

* ``wn``/``wper``/``wstr``: counts, periodicity and strides of the window (a
  dimension is periodic in the window only when the window covers it whole);
  ``blo``/``bhi``: the block's index range in window coordinates;
* the class of a window cell with indices ``j`` is ``sum(j * cstr)``, its
  cost class ``sum(j * ccstr)``; ``off_lo``/``ext``/``valid`` as in
  :mod:`symctl.abstraction` (classes outside the block are marked invalid);
* ``inv_*``/``dptr``/``delta``/``ylo``/``yhi``: the factored predecessor
  index of the window (:mod:`symctl.kernels.inverse`);
* CSR (finite systems): window cells ``0 .. Mb-1`` are the block's states;
  ``succ_ptr``/``succ``/``cost1d`` over the block's pairs ``p * nu + u``,
  ``pred_ptr``/``pred_x`` over ``(window cell) * nu + u`` list block states.

Per window cell, ``bpos`` is the cell's position in the block (>= 0, a cell
to solve) or ``HALO``, ``OBSTACLE`` or ``TARGET``.  Per block pair a
``counter``: the number of the pair's successors in the block that have not
been reached yet (>= 1), ``0`` once they all were (the pair is *live*), or
``NEVER`` (the pair fails, or a successor is an obstacle).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .boxes import box_cells_s, heap_pop, heap_push, pred_box

BOX = 0
CSR = 1

HALO = -1
OBSTACLE = -2
TARGET = -3
NEVER = -1

INF = np.inf

#: ``stats`` entries written by :func:`block_round` (``ST_ABORT``: 1 when the
#: round stopped at its work budget).
ST_PRED, ST_SCAN, ST_POP, ST_EVAL, ST_ABORT = 0, 1, 2, 3, 4


@njit(cache=True, nogil=True, inline='always')
def _overlap(a, b, c, d):
    lo = a if a > c else c
    hi = b if b < d else d
    return hi - lo if hi > lo else 0


@njit(cache=True, nogil=True)
def _box_max(j, k, u, off_lo, ext, wn, wper, wstr, V, g, vx, sc):
    """Max of ``V`` over the successor box of the cell with window indices
    ``j`` (class ``k``) under ``u``; stops early once ``g + max > vx``.
    Returns (max, cells looked at)."""
    d = wn.shape[0]
    total = 1
    for i in range(d):
        total *= ext[k, u, i]
        sc[i] = 0
    mx = -INF
    n = 0
    for _ in range(total):
        yy = 0
        for i in range(d):
            a0 = j[i] + off_lo[k, u, i] + sc[i]
            if wper[i]:
                a0 = a0 % wn[i]
            yy += a0 * wstr[i]
        n += 1
        w = V[yy]
        if w > mx:
            mx = w
            if mx == INF or g + mx > vx:
                return mx, n
        for i in range(d - 1, -1, -1):
            sc[i] += 1
            if sc[i] < ext[k, u, i]:
                break
            sc[i] = 0
    return mx, n


@njit(cache=True, nogil=True)
def _csr_max(a, b, succ, V, g, vx):
    mx = -INF
    for t in range(a, b):
        w = V[succ[t]]
        if w > mx:
            mx = w
            if mx == INF or g + mx > vx:
                return mx, t - a + 1
    return mx, b - a


@njit(cache=True, nogil=True)
def _preds(kind, nu, y, u, j, q, wn, wper, wstr, dep_mask, cls_coords, off_lo, ext, inv_ptr,
           inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, buf, lo, ex, sc):
    """Window cells ``x`` with ``y`` in the successor set of ``(x, u)``
    (failing pairs included: callers check the pair) into ``buf``."""
    m = 0
    if kind == BOX:
        d = wn.shape[0]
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
            elif pred_box(j, u, inv_k[e], wn, wper, dep_mask, cls_coords, off_lo, ext, lo, ex):
                m += box_cells_s(lo, ex, wn, wper, wstr, buf[m:], sc)
        return m
    p = y * nu + u
    for t in range(pred_ptr[p], pred_ptr[p + 1]):
        buf[m] = pred_x[t]
        m += 1
    return m


@njit(cache=True, nogil=True)
def block_round(L, first, bpos, V, inp, reached, counter, gmin, seeds, stats, budget):
    """One exact local solve of a block, given the values of its halo.

    Computes, on the block's cells ``x`` (``bpos[x] >= 0``),

        V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]

    with the halo (``bpos == HALO``), target (``V = 0``) and obstacle
    (``V = inf``) cells held fixed: the least fixpoint given the halo, since
    every value only decreases from the previous round's.  ``inp[x]`` is the
    smallest input attaining the minimum (with the final values).

    Round 1 (``first``) is Gallo's hypergraph Dijkstra: each pair's counter
    starts at the number of its successors in the block (less targets), a
    cell is *reached* when it is finalized, and a pair is evaluated when its
    last successor in the block is reached.  Later rounds start from the
    cells of ``seeds`` (halo cells whose values decreased, already written
    into ``V``) and propagate the decreases in order of value: a cell popped
    at value ``v`` is final for the round (costs are > 0), a first reach
    counts down its predecessors' counters as in round 1, a decrease
    re-examines its live predecessor pairs (the successor box is rescanned
    for the new max) unless ``V(x) < v + g(x, u)`` (they cannot attain it).
    Counters are kept from round to round.

    Parameters
    ----------
    L : local system tuple (module docstring)
    first : bool
        Round 1: set up the counters and evaluate the pairs that start live.
    bpos : (Nw,) int32
    V : (Nw,) float64, in/out
    inp : (Nw,) int32, in/out
    reached : (Nw,) uint8, in/out
    counter : (Mb * nu,) int16 or int32, in/out
    gmin : (Mb,) float64, in/out (set in round 1)
    seeds : (S,) int64
        Window cells whose value decreased since the last round (halo).
    stats : (5,) int64, in/out
        Work: predecessor entries, box cells scanned, cells popped, pairs
        evaluated; abort flag.
    budget : int
        A later round stops (``stats[ST_ABORT] = 1``, the block's values
        partly updated) once its predecessor entries plus scanned cells
        exceed ``budget`` (< 0: no limit); the caller then solves the block
        afresh (a round 1 with the current halo), which is exact too.

    Returns
    -------
    (C,) int64 : the block cells whose value decreased (popped), in order.
    """
    (kind, nu, Nw, Mb, wn, wper, wstr, blo, bhi, dep_mask, cstr, ccstr, cls_coords, off_lo,
     ext, valid, cost2d, inv_ptr, inv_k, dptr, delta, ylo, yhi, cellco, succ_ptr, succ,
     pred_ptr, pred_x, cost1d, maxsucc, maxpred) = L
    d = wn.shape[0]
    nb = max(maxsucc, maxpred, 1)
    buf = np.empty(nb, dtype=np.int64)
    j = np.zeros(max(d, 1), dtype=np.int64)
    jx = np.zeros(max(d, 1), dtype=np.int64)
    lo = np.zeros(max(d, 1), dtype=np.int64)
    ex = np.zeros(max(d, 1), dtype=np.int64)
    sc = np.zeros(max(d, 1), dtype=np.int64)
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    if first:
        # counters: successors in the block (geometry), obstacles make a pair
        # fail, targets count as reached
        for x in range(Nw):
            r = bpos[x]
            if r < 0:
                continue
            gm = INF
            k = 0
            kc = 0
            if kind == BOX:
                k = 0
                kc = 0
                for i in range(d):
                    j[i] = cellco[x, i]
                    k += j[i] * cstr[i]
                    kc += j[i] * ccstr[i]
            for u in range(nu):
                c = NEVER
                if kind == BOX:
                    if valid[k, u]:
                        c = 1
                        for i in range(d):
                            a = j[i] + off_lo[k, u, i]
                            e = ext[k, u, i]
                            if wper[i]:
                                s = (a - blo[i]) % wn[i]
                                ln = bhi[i] - blo[i]
                                c *= _overlap(s, s + e, 0, ln) + _overlap(s, s + e, wn[i],
                                                                          wn[i] + ln)
                            elif a < 0 or a + e > wn[i]:
                                c = NEVER
                                break
                            else:
                                c *= _overlap(a, a + e, blo[i], bhi[i])
                        if c != NEVER:
                            g = cost2d[kc, u]
                            if g < gm:
                                gm = g
                else:
                    p = r * nu + u
                    a0, b0 = succ_ptr[p], succ_ptr[p + 1]
                    if b0 > a0:
                        c = 0
                        for t in range(a0, b0):
                            if succ[t] < Mb:
                                c += 1
                        g = cost1d[p]
                        if g < gm:
                            gm = g
                counter[r * nu + u] = c
            gmin[r] = gm
        for sweep in range(2):
            want = OBSTACLE if sweep == 0 else TARGET
            for y in range(Nw):
                if bpos[y] != want:
                    continue
                q = 0
                if kind == BOX:
                    inblock = True
                    for i in range(d):
                        j[i] = cellco[y, i]
                        q += j[i] * cstr[i]
                        if j[i] < blo[i] or j[i] >= bhi[i]:
                            inblock = False
                else:
                    inblock = y < Mb
                if want == TARGET and not inblock:
                    continue
                for u in range(nu):
                    m = _preds(kind, nu, y, u, j, q, wn, wper, wstr, dep_mask, cls_coords,
                               off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr,
                               pred_x, buf, lo, ex, sc)
                    stats[ST_PRED] += m
                    for t in range(m):
                        r = bpos[buf[t]]
                        if r < 0:
                            continue
                        c = counter[r * nu + u]
                        if c < 0:
                            continue
                        if want == OBSTACLE:
                            counter[r * nu + u] = NEVER
                        elif c > 0:
                            counter[r * nu + u] = c - 1
        # pairs live from the start: every successor fixed (targets, halo)
        for x in range(Nw):
            r = bpos[x]
            if r < 0:
                continue
            k = 0
            kc = 0
            if kind == BOX:
                for i in range(d):
                    jx[i] = cellco[x, i]
                    k += jx[i] * cstr[i]
                    kc += jx[i] * ccstr[i]
            for u in range(nu):
                if counter[r * nu + u] != 0:
                    continue
                if kind == BOX:
                    g = cost2d[kc, u]
                    mx, ns = _box_max(jx, k, u, off_lo, ext, wn, wper, wstr, V, g, V[x], sc)
                else:
                    p = r * nu + u
                    g = cost1d[p]
                    mx, ns = _csr_max(succ_ptr[p], succ_ptr[p + 1], succ, V, g, V[x])
                stats[ST_SCAN] += ns
                stats[ST_EVAL] += 1
                cand = g + mx
                if cand < V[x]:
                    hv, hx, n = heap_push(hv, hx, n, cand, x)
                    V[x] = cand
                    inp[x] = u
                elif cand == V[x] and cand < INF and u < inp[x]:
                    inp[x] = u
    for s in range(seeds.shape[0]):
        y = seeds[s]
        hv, hx, n = heap_push(hv, hx, n, V[y], y)
    done = np.zeros(Nw, dtype=np.uint8)
    changed = np.empty(16, dtype=np.int64)
    nch = 0
    w0 = stats[ST_PRED] + stats[ST_SCAN]
    while n > 0:
        if budget >= 0 and stats[ST_PRED] + stats[ST_SCAN] - w0 > budget:
            stats[ST_ABORT] = 1
            break
        v, y, n = heap_pop(hv, hx, n)
        if done[y] or v > V[y]:
            continue
        done[y] = 1
        stats[ST_POP] += 1
        b = bpos[y]
        first_reach = False
        if b >= 0:
            if nch == changed.shape[0]:
                c2 = np.empty(2 * nch, dtype=np.int64)
                c2[:nch] = changed[:nch]
                changed = c2
            changed[nch] = y
            nch += 1
            first_reach = reached[y] == 0
            reached[y] = 1
        q = 0
        yin = False
        if kind == BOX:
            for i in range(d):
                j[i] = cellco[y, i]
                q += j[i] * cstr[i]
            # within the block and in round 1, a pair that goes live takes
            # the value just finalized (every other successor is smaller)
            yin = True
            for i in range(d):
                if j[i] < blo[i] or j[i] >= bhi[i]:
                    yin = False
        for u in range(nu):
            m = _preds(kind, nu, y, u, j, q, wn, wper, wstr, dep_mask, cls_coords, off_lo, ext,
                       inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x, buf, lo, ex, sc)
            stats[ST_PRED] += m
            for t in range(m):
                x = buf[t]
                r = bpos[x]
                if r < 0:
                    continue
                c = counter[r * nu + u]
                if c < 0:
                    continue
                if first_reach:
                    c -= 1
                    counter[r * nu + u] = c
                    if c > 0:
                        continue
                elif c > 0:
                    continue
                elif V[x] < v + gmin[r]:
                    continue
                # evaluate the pair (x, u)
                if kind == BOX:
                    k = 0
                    kc = 0
                    for i in range(d):
                        jx[i] = cellco[x, i]
                        k += jx[i] * cstr[i]
                        kc += jx[i] * ccstr[i]
                    g = cost2d[kc, u]
                    if V[x] < v + g:
                        continue
                    inside = first and first_reach and yin
                    if inside:
                        for i in range(d):
                            a = jx[i] + off_lo[k, u, i]
                            e = ext[k, u, i]
                            if wper[i]:
                                ln = bhi[i] - blo[i]
                                if ln < wn[i] and (a - blo[i]) % wn[i] + e > ln:
                                    inside = False
                                    break
                            elif a < blo[i] or a + e > bhi[i]:
                                inside = False
                                break
                    if inside:
                        mx = v
                    else:
                        mx, ns = _box_max(jx, k, u, off_lo, ext, wn, wper, wstr, V, g, V[x], sc)
                        stats[ST_SCAN] += ns
                else:
                    p = r * nu + u
                    g = cost1d[p]
                    if V[x] < v + g:
                        continue
                    mx, ns = _csr_max(succ_ptr[p], succ_ptr[p + 1], succ, V, g, V[x])
                    stats[ST_SCAN] += ns
                stats[ST_EVAL] += 1
                cand = g + mx
                if cand < V[x]:
                    V[x] = cand
                    inp[x] = u
                    hv, hx, n = heap_push(hv, hx, n, cand, x)
                elif cand == V[x] and cand < INF and u < inp[x]:
                    inp[x] = u
    return changed[:nch]
