"""The exact repair's local re-solve on box systems, and canonical inputs on a set of cells.

After a new obstacle, :func:`symctl.kernels.insertion.affected_region` finds
the cells whose optimal value must increase; every other value stays.  The
repair re-solves those cells alone, the others' values held fixed:

    V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]   for x in the region

(Gallo's hypergraph Dijkstra, as :mod:`symctl.kernels.dijkstra`), laid out
for a small region of a large grid (docs/design.md, "The exact repair"):

* **bitmaps** over the grid, one bit per cell in flat order: ``opn``, the
  region's cells that are not final yet, and ``act``, those of them whose
  tentative value can still improve (``V(x) > v + min_u g(x, u)``, ``v``
  the value being finalized).  Predecessors are read as runs along the last
  dimension, one word test per run: a finalized cell visits only the active
  cells around it (most of a thin region's neighbourhood lies outside it, or
  is settled already);
* **the window of the boxes** (:meth:`symctl.solver.BoxArrays.reach`, where
  the classes are few): every successor box of a cell ``j`` lies in ``j +
  lo .. j + hi``, and a table says, per class and offset in that window,
  which inputs' boxes hold it.  A finalized cell ``y`` then walks ``y - hi
  .. y - lo`` once for all inputs, and each active cell there looks up the
  pairs whose box holds ``y``; elsewhere one predecessor box per input;
* **counters** per pair: the number of region cells in its box, from a
  summed-area table of the region over its window (``2**d`` entries per
  pair), or from one population count of ``opn`` per run of the box;
* a pair's value is taken over its box once, when its counter reaches 0,
  with an early exit at the first successor that makes it no better than
  its cell's tentative value; a pair whose box holds no region cell is
  evaluated when the counters are set, with the same exit against the best
  of its cell's pairs so far;
* the kernel computes values only; the inputs are the canonical ones
  (:func:`canonical_cells`: the smallest input that attains the value, as
  :mod:`symctl.kernels.boxsolve` gives a synthesis), so the repaired
  controller is a re-synthesis's, cell by cell.

Hot loops are inlined by hand: a call that passes many arrays costs
reference counting, more than the loop it replaces.
"""

from __future__ import annotations

import numpy as np
from ._jit import njit

from .boxes import BOX, INF, decode, heap_add, heap_pop, heap_push, heap_room, succ_cells

_ONE = np.uint64(1)

#: The index of a 64-bit word's lowest set bit ``b`` (a power of two) is
#: ``_LOWBIT[(b * _DEBRUIJN) >> 58]`` (a de Bruijn sequence: every 6-bit
#: window of it occurs once), so a loop over the set bits of an input mask
#: visits only those.
_DEBRUIJN = np.uint64(0x03F79D71B4CB0A89)
_LOWBIT = np.zeros(64, dtype=np.int64)
for _i in range(64):
    _LOWBIT[((1 << _i) * 0x03F79D71B4CB0A89 % (1 << 64)) >> 58] = _i
del _i
#: Longest run read from a bitmap at once (a run and its offset in the word
#: fit one 64-bit shift).
_RUN = 57
#: Counter of a pair that is not available, or whose value cannot matter.
_NONE = -1


@njit(cache=True, nogil=True)
def _run_bits(w0, w1, x0, ln):
    """Bits ``x0 .. x0 + ln - 1`` (``ln <= 57``) of a bitmap as the low bits
    of a word, given its words ``w0 = w[x0 >> 6]`` and ``w1 = w[(x0 >> 6) +
    1]``.  (Scalars only: a call that passes arrays costs reference counting.)"""
    b0 = np.uint64(x0 & 63)
    bits = w0 >> b0
    if b0 + np.uint64(ln) > np.uint64(64):
        bits |= w1 << (np.uint64(64) - b0)
    return bits & ((_ONE << np.uint64(ln)) - _ONE)


@njit(cache=True, nogil=True)
def _popcount(bits):
    c = 0
    while bits != 0:
        c += 1
        bits &= bits - _ONE
    return c


@njit(cache=True, nogil=True)
def _box_max(j, k, u, off_lo, ext, counts, periodic, strides, V, sc, g, b, ge):
    """``max V`` over the successor box of a cell with indices ``j`` (class
    ``k``) under ``u``, or ``inf`` as soon as a successor ``y`` has ``g +
    V(y) > b`` (``>= b`` with ``ge``): the pair's value ``g + max V`` is then
    above ``b`` (not below it) too."""
    d = counts.shape[0]
    last = d - 1
    total = 1
    for i in range(d):
        total *= ext[k, u, i]
        sc[i] = 0
    e_last = ext[k, u, last]
    n_last = counts[last]
    a_last = j[last] + off_lo[k, u, last]
    wrap = periodic[last] != 0
    if wrap:
        a_last = a_last % n_last
    mx = -INF
    for _ in range(total // e_last):
        base = 0
        for i in range(last):
            a0 = j[i] + off_lo[k, u, i] + sc[i]
            if periodic[i]:
                a0 = a0 % counts[i]
            base += a0 * strides[i]
        a0 = a_last
        for _a in range(e_last):
            w = V[base + a0]
            t = g + w
            if t > b or (ge and t == b):
                return INF
            if w > mx:
                mx = w
            a0 += 1
            if wrap and a0 == n_last:
                a0 = 0
        for i in range(last - 1, -1, -1):
            sc[i] += 1
            if sc[i] < ext[k, u, i]:
                break
            sc[i] = 0
    return mx


@njit(cache=True, nogil=True)
def _region_sat(cells, cellco, counts, periodic, reach_lo, reach_hi, limit, wlo, sst):
    """Summed-area table of the region's cells over its window (the cells'
    bounding box widened by the reach ``reach_lo .. reach_hi``, and by
    nothing where the reach is one-sided: it holds the cells and every
    successor box of theirs): int32, padded by one in every
    dimension, ``sat[p] = #{region cells with window index < p}``
    (componentwise), flat with strides ``sst`` (written), the window's
    lower corner in ``wlo`` (written).  An empty table where the window
    wraps around a periodic dimension or has more than ``limit`` entries."""
    d = counts.shape[0]
    M = cells.shape[0]
    size = 1
    for a in range(d):
        lo = cellco[cells[0], a]
        hi = lo
        for i in range(1, M):
            c = cellco[cells[i], a]
            if c < lo:
                lo = c
            if c > hi:
                hi = c
        # (the window holds the region's cells and their boxes)
        lo += min(reach_lo[a], 0)
        hi += max(reach_hi[a], 0)
        if periodic[a]:
            if hi - lo + 1 > counts[a]:
                return np.zeros(0, dtype=np.int32)
        else:
            if lo < 0:
                lo = 0
            if hi > counts[a] - 1:
                hi = counts[a] - 1
        wlo[a] = lo
        sst[a] = hi - lo + 2  # (the padded extent, turned into strides below)
        size *= hi - lo + 2
        if size > limit:
            return np.zeros(0, dtype=np.int32)
    shape = sst.copy()
    sst[d - 1] = 1
    for a in range(d - 2, -1, -1):
        sst[a] = sst[a + 1] * shape[a + 1]
    sat = np.zeros(size, dtype=np.int32)
    for i in range(M):
        f = 0
        for a in range(d):
            c = cellco[cells[i], a] - wlo[a]
            if periodic[a]:
                c = c % counts[a]
            f += (c + 1) * sst[a]
        sat[f] = 1
    for a in range(d):
        inner = sst[a]
        span = inner * shape[a]
        for o in range(0, size, span):
            for f in range(o + inner, o + span):
                sat[f] += sat[f - inner]
    return sat


@njit(cache=True, nogil=True)
def repair_box(S, cells, V, reach_lo, reach_hi, reach_tab, sat_limit, prog):
    """The least fixpoint of the module docstring on the cells ``cells`` of a
    box system (``S[0] == BOX``), the other cells' values fixed: values only.

    Each cell is finalized once, in order of value; a pair's counter holds
    the number of its successors in the region that are not final, and the
    pair is evaluated when it reaches 0.  A cell stops taking part
    (``act``) once its tentative value cannot improve any more,
    ``V[x] <= v + min_u g(x, u)`` with ``v`` the value being finalized.

    Parameters
    ----------
    S : system tuple (:mod:`symctl.kernels.boxes`), kind ``BOX``
    cells : (M,) int64
        The region; ``V = inf`` there on entry.
    V : (N,) float64, in/out
        The fixed values outside the region; the region's on return.
    reach_lo, reach_hi, reach_tab : (d,) int64, (d,) int64, (C, W) uint64, or empty
        The window of the successor boxes and which inputs reach where in it
        (:meth:`symctl.solver.BoxArrays.reach`).  When given, a finalized
        cell ``y`` visits the active cells of ``y - reach_hi .. y -
        reach_lo`` once and looks up which of their pairs hold it, instead
        of walking one predecessor box per input.
    sat_limit : int
        With the window given, the counters are set from a summed-area table
        of the region over the window (``2**d`` entries per pair) when it
        has at most this many entries; else (or at 0) one population count
        per run of each box.
    prog : (1,) int64
        Progress: the number of cells finalized so far.

    Returns
    -------
    int : number of cells finalized (those of finite value).
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    M = cells.shape[0]
    d = counts.shape[0]
    last = d - 1
    j = np.empty(d, dtype=np.int64)
    j2 = np.empty(d, dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    ex = np.empty(d, dtype=np.int64)
    sc = np.zeros(d, dtype=np.int64)
    idx = np.zeros(d, dtype=np.int64)
    nw = (N >> 6) + 2
    opn = np.zeros(nw, dtype=np.uint64)
    ridx = np.empty(N, dtype=np.int32)  # (read only where a bit of act is set)
    for i in range(M):
        x = cells[i]
        ridx[x] = i
        opn[x >> 6] |= _ONE << np.uint64(x & 63)
    act = opn.copy()
    union = reach_lo.shape[0] == d
    ws = np.ones(d, dtype=np.int64)  # the table's strides over the window
    if union:
        for i in range(d - 2, -1, -1):
            ws[i] = ws[i + 1] * (reach_hi[i + 1] - reach_lo[i + 1] + 1)
    # the pairs' counters from a summed-area table of the region over its
    # window (2**d entries per pair) where it is small, else one
    # population count per run of each box
    wlo = np.zeros(d, dtype=np.int64)
    sst = np.zeros(d, dtype=np.int64)
    fl = np.zeros(d, dtype=np.int64)  # (a box's corners in the table, per dimension)
    fh = np.zeros(d, dtype=np.int64)
    if union and M > 0:
        sat = _region_sat(cells, cellco, counts, periodic, reach_lo, reach_hi, sat_limit,
                          wlo, sst)
    else:
        sat = np.zeros(0, dtype=np.int32)
    use_sat = sat.shape[0] > 0
    cnt = np.empty(M * nu, dtype=np.int32)
    gmin = np.full(M, INF)
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    for i in range(M):
        x = cells[i]
        decode(x, cellco, j)
        k = cls_of[x]
        cx = ccls_of[x]
        best = INF
        for u in range(nu):
            p = i * nu + u
            cnt[p] = _NONE
            if not valid[k, u]:
                continue
            inside = True
            for a in range(d):
                a0 = j[a] + off_lo[k, u, a]
                if not periodic[a] and (a0 < 0 or a0 + ext[k, u, a] > counts[a]):
                    inside = False
            if not inside:
                continue
            g = cost2d[cx, u]
            if g < gmin[i]:
                gmin[i] = g
            if use_sat:
                # inclusion-exclusion over the box's 2**d corners: sat at the
                # lower (fl) or upper (fh) end of the box in each dimension, with
                # the sign (-1)**(number of lower ends); written out for 2 to 4
                # dimensions (a loop over the corners and, in each, over the
                # dimensions took three times as long), a loop otherwise
                for a in range(d):
                    b = j[a] + off_lo[k, u, a] - wlo[a]
                    if periodic[a]:
                        b = b % counts[a]
                    fl[a] = b * sst[a]
                    fh[a] = (b + ext[k, u, a]) * sst[a]
                if d == 3:
                    c = (np.int64(sat[fh[0] + fh[1] + fh[2]])
                         - np.int64(sat[fh[0] + fh[1] + fl[2]])
                         - np.int64(sat[fh[0] + fl[1] + fh[2]])
                         + np.int64(sat[fh[0] + fl[1] + fl[2]])
                         - np.int64(sat[fl[0] + fh[1] + fh[2]])
                         + np.int64(sat[fl[0] + fh[1] + fl[2]])
                         + np.int64(sat[fl[0] + fl[1] + fh[2]])
                         - np.int64(sat[fl[0] + fl[1] + fl[2]]))
                elif d == 2:
                    c = (np.int64(sat[fh[0] + fh[1]])
                         - np.int64(sat[fh[0] + fl[1]]) - np.int64(sat[fl[0] + fh[1]])
                         + np.int64(sat[fl[0] + fl[1]]))
                elif d == 4:
                    c = (np.int64(sat[fh[0] + fh[1] + fh[2] + fh[3]])
                         - np.int64(sat[fh[0] + fh[1] + fh[2] + fl[3]])
                         - np.int64(sat[fh[0] + fh[1] + fl[2] + fh[3]])
                         + np.int64(sat[fh[0] + fh[1] + fl[2] + fl[3]])
                         - np.int64(sat[fh[0] + fl[1] + fh[2] + fh[3]])
                         + np.int64(sat[fh[0] + fl[1] + fh[2] + fl[3]])
                         + np.int64(sat[fh[0] + fl[1] + fl[2] + fh[3]])
                         - np.int64(sat[fh[0] + fl[1] + fl[2] + fl[3]])
                         - np.int64(sat[fl[0] + fh[1] + fh[2] + fh[3]])
                         + np.int64(sat[fl[0] + fh[1] + fh[2] + fl[3]])
                         + np.int64(sat[fl[0] + fh[1] + fl[2] + fh[3]])
                         - np.int64(sat[fl[0] + fh[1] + fl[2] + fl[3]])
                         + np.int64(sat[fl[0] + fl[1] + fh[2] + fh[3]])
                         - np.int64(sat[fl[0] + fl[1] + fh[2] + fl[3]])
                         - np.int64(sat[fl[0] + fl[1] + fl[2] + fh[3]])
                         + np.int64(sat[fl[0] + fl[1] + fl[2] + fl[3]]))
                else:
                    c = 0
                    for corner in range(1 << d):
                        f = 0
                        sign = 1
                        for a in range(d):
                            if (corner >> a) & 1:
                                f += fh[a]
                            else:
                                f += fl[a]
                                sign = -sign
                        c += sign * sat[f]
                if c > 0:
                    cnt[p] = c
                    continue
                mx = _box_max(j, k, u, off_lo, ext, counts, periodic, strides, V, sc, g, best,
                              True)
                if g + mx < best:
                    best = g + mx
                continue
            # the open cells of the box: one population count per run along
            # the last dimension (inlined by hand: a call that passes this
            # many arrays costs more than the walk)
            total = 1
            for a in range(d):
                total *= ext[k, u, a]
                sc[a] = 0
            e_last = ext[k, u, last]
            n_last = counts[last]
            a_last = j[last] + off_lo[k, u, last]
            if periodic[last]:
                a_last = a_last % n_last
            c = 0
            for _ in range(total // e_last):
                base = 0
                for a in range(last):
                    a0 = j[a] + off_lo[k, u, a] + sc[a]
                    if periodic[a]:
                        a0 = a0 % counts[a]
                    base += a0 * strides[a]
                x0 = base + a_last
                L = e_last
                rest = 0
                if a_last + e_last > n_last:
                    L = n_last - a_last
                    rest = e_last - L
                while L > 0:
                    ln = L if L < _RUN else _RUN
                    w = x0 >> 6
                    c += _popcount(_run_bits(opn[w], opn[w + 1], x0, ln))
                    x0 += ln
                    L -= ln
                    if L == 0 and rest > 0:
                        x0 = base
                        L = rest
                        rest = 0
                for a in range(last - 1, -1, -1):
                    sc[a] += 1
                    if sc[a] < ext[k, u, a]:
                        break
                    sc[a] = 0
            if c > 0:
                cnt[p] = c
                continue
            # every successor is outside the region: the pair's value is final now
            mx = _box_max(j, k, u, off_lo, ext, counts, periodic, strides, V, sc, g, best, True)
            if g + mx < best:
                best = g + mx
        if best < V[x]:
            V[x] = best
            hv, hx, n = heap_push(hv, hx, n, best, x)
    done = 0
    room = nu * max(maxpred, 1)
    while n > 0:
        v, y, n = heap_pop(hv, hx, n)
        if v > V[y] or not (opn[y >> 6] >> np.uint64(y & 63)) & _ONE:
            continue
        hv, hx = heap_room(hv, hx, n, room)
        opn[y >> 6] &= ~(_ONE << np.uint64(y & 63))
        act[y >> 6] &= ~(_ONE << np.uint64(y & 63))
        done += 1
        if (done & 1023) == 0:
            prog[0] = done
        decode(y, cellco, j)
        q = cls_of[y]
        # the boxes of the cells that may have y in a box of theirs: the
        # window of the boxes, once for all inputs (union), or one box per
        # input and predecessor class (the factored inverse)
        for ub in range(1 if union else nu):
            e_lo, e_hi = (0, 1) if union else (inv_ptr[q * nu + ub], inv_ptr[q * nu + ub + 1])
            for e in range(e_lo, e_hi):
                empty = False
                for i in range(d):
                    if union:
                        a0 = j[i] - reach_hi[i]
                        e0 = reach_hi[i] - reach_lo[i] + 1
                        if not periodic[i]:
                            a1 = a0 + e0 - 1
                            if a0 < 0:
                                a0 = 0
                            if a1 > counts[i] - 1:
                                a1 = counts[i] - 1
                            e0 = a1 - a0 + 1
                    elif dep_mask[i]:
                        a0 = cls_coords[inv_k[e], i]
                        e0 = 1
                    else:
                        # (pred_box, inlined by hand: a call that passes this
                        # many arrays costs more than the walk)
                        e0 = ext[inv_k[e], ub, i]
                        a1 = j[i] - off_lo[inv_k[e], ub, i]
                        a0 = a1 - e0 + 1
                        if periodic[i]:
                            if e0 > counts[i]:
                                e0 = counts[i]
                        else:
                            if a0 < 0:
                                a0 = 0
                            if a1 > counts[i] - 1:
                                a1 = counts[i] - 1
                            e0 = a1 - a0 + 1
                    if e0 <= 0:
                        empty = True
                        break
                    lo[i] = a0
                    ex[i] = e0
                if empty:
                    continue
                # the box's runs along the last dimension: the active cells only
                # (with the window: x = lo + s has the offset y - x at table
                # index w0 - s . ws, unwrapped in periodic dimensions)
                total = 1
                w0 = 0
                for i in range(d):
                    total *= ex[i]
                    idx[i] = 0
                    if union:
                        w0 += (j[i] - lo[i] - reach_lo[i]) * ws[i]
                e_last = ex[last]
                n_last = counts[last]
                a_last = lo[last]
                if periodic[last]:
                    a_last = a_last % n_last
                for _ in range(total // e_last):
                    base = 0
                    wb = w0
                    for i in range(last):
                        a0 = lo[i] + idx[i]
                        if periodic[i]:
                            a0 = a0 % counts[i]
                        base += a0 * strides[i]
                        wb -= idx[i] * ws[i]
                    x0 = base + a_last
                    L = e_last
                    rest = 0
                    if a_last + e_last > n_last:
                        L = n_last - a_last
                        rest = e_last - L
                    while L > 0:
                        ln = L if L < _RUN else _RUN
                        w = x0 >> 6
                        bits = _run_bits(act[w], act[w + 1], x0, ln)
                        x = x0
                        wx = wb  # (the table index of x's offset)
                        while bits != 0:
                            if bits & _ONE:
                                r = ridx[x]
                                if V[x] <= v + gmin[r]:
                                    # settled: it cannot improve any more
                                    act[x >> 6] &= ~(_ONE << np.uint64(x & 63))
                                else:
                                    kx = cls_of[x]
                                    if union:
                                        # the inputs whose box holds the offset y - x
                                        us = reach_tab[kx, wx]
                                    else:
                                        us = _ONE  # (one input: ub)
                                    while us != 0:
                                        if union:
                                            # the lowest input left (increasing order)
                                            low = us & (~us + _ONE)
                                            us ^= low
                                            u = _LOWBIT[(low * _DEBRUIJN) >> np.uint64(58)]
                                        else:
                                            us = np.uint64(0)
                                            u = ub
                                        p = r * nu + u
                                        c = cnt[p]
                                        if c > 0:
                                            c -= 1
                                            cnt[p] = c
                                            if c == 0:
                                                g = cost2d[ccls_of[x], u]
                                                decode(x, cellco, j2)
                                                mx = _box_max(j2, kx, u, off_lo, ext, counts,
                                                              periodic, strides, V, sc, g,
                                                              V[x], True)
                                                cand = g + mx
                                                if cand < V[x]:
                                                    V[x] = cand
                                                    n = heap_add(hv, hx, n, cand, x)
                            bits >>= _ONE
                            x += 1
                            wx -= 1
                        x0 += ln
                        wb -= ln
                        L -= ln
                        if L == 0 and rest > 0:
                            x0 = base
                            L = rest
                            rest = 0
                    for i in range(last - 1, -1, -1):
                        idx[i] += 1
                        if idx[i] < ex[i]:
                            break
                        idx[i] = 0
    return done


@njit(cache=True, nogil=True)
def canonical_cells(S, cells, V, inp):
    """The canonical inputs of the cells ``cells`` (as
    :func:`symctl.kernels.boxsolve.canonical_box` for a whole grid):
    ``inp[x]`` is the smallest available ``u`` with ``g(x, u) + max_{y in
    F(x, u)} V(y) == V(x)`` exactly, ``-1`` (no input) where ``V(x)`` is
    infinite.  The cells must be neither targets nor obstacles.

    Parameters
    ----------
    S : system tuple, kind ``BOX`` or ``CSR``
    cells : (M,) int64
    V : (N,) float64
    inp : (N,) int32, out (the entries of ``cells``)

    Returns
    -------
    int : number of cells with a finite value that no input attains (0 unless
    ``V`` is not the fixpoint: a bug).
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    d = counts.shape[0]
    j = np.empty(max(d, 1), dtype=np.int64)
    lo = np.empty(max(d, 1), dtype=np.int64)
    ex = np.empty(max(d, 1), dtype=np.int64)
    sc = np.zeros(max(d, 1), dtype=np.int64)
    buf = np.empty(max(maxsucc, 1), dtype=np.int64)
    bad = 0
    for i in range(cells.shape[0]):
        x = cells[i]
        vx = V[x]
        inp[x] = -1
        if vx == INF:
            continue
        if kind == BOX:
            decode(x, cellco, j)
            k = cls_of[x]
            cx = ccls_of[x]
        for u in range(nu):
            if kind == BOX:
                if not valid[k, u]:
                    continue
                inside = True
                for a in range(d):
                    a0 = j[a] + off_lo[k, u, a]
                    if not periodic[a] and (a0 < 0 or a0 + ext[k, u, a] > counts[a]):
                        inside = False
                if not inside:
                    continue
                g = cost2d[cx, u]
                mx = _box_max(j, k, u, off_lo, ext, counts, periodic, strides, V, sc, g, vx,
                              False)
            else:
                m = succ_cells(kind, nu, counts, periodic, strides, cls_of, off_lo, ext, valid,
                               succ_ptr, succ, cellco, x, u, buf, j, lo, ex, sc)
                if m <= 0:
                    continue
                g = cost1d[x * nu + u]
                mx = -INF
                for t in range(m):
                    if V[buf[t]] > mx:
                        mx = V[buf[t]]
            if g + mx == vx:
                inp[x] = u
                break
        if inp[x] < 0:
            bad += 1
    return bad
