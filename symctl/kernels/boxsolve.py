"""The synthesis solver specialised to factored boxes, and the canonical inputs.

Gallo's hypergraph Dijkstra (as :mod:`symctl.kernels.dijkstra`) for a whole
synthesis on a :class:`~symctl.abstraction.BoxAbstraction`, laid out for the
memory system (docs/design.md, "The box solver"):

* **internal layout**: cells are numbered row-major over the dimensions that
  the dynamics read (the class, outer) followed by the other dimensions (the
  translation dimensions, inner): cell ``x = k * T + t`` with ``k`` its class
  and ``t`` its index in the translation sub-grid of ``T`` cells.  The
  predecessors of a cell under one input and one predecessor class are then
  a box in the translation sub-grid: runs of consecutive cells;
* **counters** per pair ``(x, u)``, ``cnt[x * nu + u]``, of the smallest
  unsigned type that holds the largest box volume (one byte on the shipped
  specs): the predecessors of a cell under neighbouring inputs are mostly
  the same cells, so one cache line serves many inputs;
* an **active bitmap** (one bit per cell): a cell leaves it when it is
  final, or when its tentative value can no longer improve
  (``V[x] <= v + min_u g(x, u)``, ``v`` the value being finalized).  Whole
  runs of inactive predecessors are skipped with one word test.  The moment
  a cell becomes prunable is known when its tentative value is set, so it is
  queued in a second heap by that threshold instead of being tested at every
  visit;
* the heap pops equal values in cell order (ties by index), so with integer
  costs each level is processed in memory order.

The kernel computes values only.  The inputs are a function of the final
values alone (:func:`canonical_box`, :func:`canonical_csr`): ``mu(x)`` is the
smallest input index ``u`` whose pair attains ``V(x) = g(x, u) + max_{y in
F(x, u)} V(y)`` exactly (in floating point), over the available pairs.
"""

from __future__ import annotations

import numpy as np
from ._jit import njit
from .boxes import heap_room

INF = np.inf
_ONE = np.uint64(1)
#: Longest segment of equal-valued cells finalized at once.
MAXSEG = 64
_W = np.uint64(63)
_SIX = np.uint64(6)


# ---------------------------------------------------------------- tables
@njit(cache=True, nogil=True)
def box_tables(counts, periodic, dep_mask, cls_coords, off_lo, ext, valid):
    """Per (class, input) box tables for the kernels of this module.

    Returns ``off_n`` and ``ext_n`` (n_class, nu, d) int32: the offsets,
    reduced modulo the count in periodic dimensions, and the extents, capped
    at the count there; ``vol`` (n_class, nu) int64: the box volume, 0 where
    the pair fails for every cell of the class (not ``valid``, or its box
    leaves a non-periodic dimension the dynamics read).
    """
    C, nu, d = ext.shape
    off_n = np.empty((C, nu, d), dtype=np.int32)
    ext_n = np.empty((C, nu, d), dtype=np.int32)
    vol = np.zeros((C, nu), dtype=np.int64)
    for k in range(C):
        for u in range(nu):
            ok = valid[k, u] != 0
            v = 1
            for i in range(d):
                o = np.int64(off_lo[k, u, i])
                e = np.int64(ext[k, u, i])
                n = counts[i]
                if periodic[i]:
                    if e > n:
                        e = n
                    o = o % n
                elif dep_mask[i]:
                    c = cls_coords[k, i] + o
                    if c < 0 or c + e > n:
                        ok = False
                off_n[k, u, i] = o
                ext_n[k, u, i] = e
                v *= e
            if ok:
                vol[k, u] = v
    return off_n, ext_n, vol


# ---------------------------------------------------------------- heap
@njit(cache=True, nogil=True, inline='always')
def _less(v1, x1, v2, x2):
    return v1 < v2 or (v1 == v2 and x1 < x2)


@njit(cache=True, nogil=True)
def _pop(hv, hx, n):
    """Remove the least ``(v, x)``; returns it and the new size."""
    v0, x0 = hv[0], hx[0]
    n -= 1
    v, x = hv[n], hx[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _less(hv[c + 1], hx[c + 1], hv[c], hx[c]):
            c += 1
        if not _less(hv[c], hx[c], v, x):
            break
        hv[i] = hv[c]
        hx[i] = hx[c]
        i = c
    if n > 0:
        hv[i] = v
        hx[i] = x
    return v0, x0, n


# ---------------------------------------------------------------- solver
@njit(cache=True, nogil=True)
def _expand(y, m, v, nu, T, nt, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls, cost, gminc,
            act, cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx):
    """Finalize the cells ``y .. y + m - 1`` (one segment of a row along the
    innermost translation dimension, not periodic when ``m > 1``), all of
    value ``v``: every active predecessor pair's counter drops by the number
    of these cells in its box; a pair whose counter reaches 0 has the value
    ``g + v`` and may improve its cell (pushed on ``hv``/``hx``; the moment
    the cell can no longer improve on ``tv``/``tx``).  The heaps must have
    room for every predecessor of the segment.  Returns the new heap sizes.

    ``tof``/``tex`` hold the offsets and extents of the translation
    dimensions, ``[(k * nu + u) * nt + b]``.  (A function of its own, called
    once per cell: arrays that are never rebound inside its loops cost no
    reference counting there.)
    """
    last = nt - 1
    q = y // T
    s = y - q * T
    for b in range(nt - 1, -1, -1):
        sj[b] = s % tcount[b]
        s //= tcount[b]
    nl = tcount[last] if nt > 0 else 1
    sf = sj[last] if nt > 0 else 0       # the segment's innermost indices sf .. sl
    sl = sf + m - 1
    for u in range(nu):
        for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
            k = inv_k[e]
            ku = (k * nu + u) * nt
            # the predecessors of class k: a box in the translation sub-grid,
            # clipped (non-periodic) or wrapped (periodic) at the domain
            empty = False
            for b in range(nt):
                ex = np.int64(tex[ku + b])
                hi = sj[b] - tof[ku + b]
                lo = hi - ex + 1
                if b == last:
                    hi += m - 1
                    ex += m - 1
                nb = tcount[b]
                if tper[b]:
                    while lo < 0:
                        lo += nb
                else:
                    if lo < 0:
                        lo = 0
                    if hi > nb - 1:
                        hi = nb - 1
                    ex = hi - lo + 1
                    if ex <= 0:
                        empty = True
                        break
                plo[b] = lo
                pex[b] = ex
                idx[b] = 0
            if empty:
                continue
            blk = k * T
            l0 = plo[last] if nt > 0 else 0
            e0 = pex[last] if nt > 0 else 1
            while True:
                # one run along the innermost translation dimension (two when it wraps)
                base = blk
                for b in range(last):
                    c = plo[b] + idx[b]
                    if c >= tcount[b]:
                        c -= tcount[b]
                    base += c * ts[b]
                x0 = base + l0
                L = e0
                rest = 0
                if l0 + e0 > nl:
                    L = nl - l0
                    rest = l0 + e0 - nl
                while L > 0:
                    ln = L if L < 57 else 57
                    w0 = x0 >> 6
                    b0 = np.uint64(x0 & 63)
                    bits = act[w0] >> b0
                    if b0 + np.uint64(ln) > np.uint64(64):
                        bits |= act[w0 + 1] << (np.uint64(64) - b0)
                    bits &= (_ONE << np.uint64(ln)) - _ONE
                    x = x0
                    while bits != 0:
                        if bits & _ONE:
                            p = x * nu + u
                            cv = cnt[p]
                            if cv != 0:
                                if m == 1:
                                    cv -= 1
                                else:
                                    # the segment's cells in the pair's box
                                    a0 = x - base + tof[ku + last]
                                    a1 = a0 + tex[ku + last] - 1
                                    cv -= min(a1, sl) - max(a0, sf) + 1
                                cnt[p] = cv
                                if cv == 0:
                                    # the pair's last successor: its value is g + v
                                    cc = ccls[x - blk] + ccls[T + k]
                                    cand = cost[cc, u] + v
                                    if cand < V[x]:
                                        V[x] = cand
                                        n = _heap_add(hv, hx, n, cand, x)
                                        gm = gminc[cc]
                                        thr = cand - gm
                                        if thr + gm < cand:
                                            thr = cand
                                        if thr <= v:
                                            act[x >> 6] &= ~(_ONE << np.uint64(x & 63))
                                        else:
                                            tn = _heap_add(tv, tx, tn, thr, x)
                        bits >>= _ONE
                        x += 1
                    x0 += ln
                    L -= ln
                    if L == 0 and rest > 0:
                        x0 = base
                        L = rest
                        rest = 0
                b = last - 1
                while b >= 0:
                    idx[b] += 1
                    if idx[b] < pex[b]:
                        break
                    idx[b] = 0
                    b -= 1
                if b < 0:
                    break
    return n, tn


@njit(cache=True, nogil=True, inline='always')
def _heap_add(hv, hx, n, v, x):
    """Push ``(v, x)`` on a heap with room for it; returns the new size."""
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if not _less(v, x, hv[p], hx[p]):
            break
        hv[i] = hv[p]
        hx[i] = hx[p]
        i = p
    hv[i] = v
    hx[i] = x
    return n + 1




@njit(cache=True, nogil=True)
def trans_tables(counts, periodic, trans, off_n, ext_n):
    """The translation sub-grid of the internal layout and its box tables.

    Returns ``tcount``, ``tper``, ``ts`` (ntd,) (counts, periodicity and
    strides of the translation dimensions, ``ntd = max(nt, 1)``), ``T`` (the
    number of cells of the sub-grid), ``tof``/``tex`` (C * nu * ntd,) int32 (the
    offsets and extents of the translation dimensions per (class, input),
    ``[(k * nu + u) * nt + b]``) and ``tlo``/``thi`` (the same shape: the
    translation indices whose box stays inside the domain).
    """
    C, nu, d = ext_n.shape
    nt = trans.shape[0]
    ntd = max(nt, 1)
    T = 1
    for b in range(nt):
        T *= counts[trans[b]]
    tcount = np.ones(ntd, dtype=np.int64)
    tper = np.zeros(ntd, dtype=np.uint8)
    ts = np.ones(ntd, dtype=np.int64)
    for b in range(nt):
        tcount[b] = counts[trans[b]]
        tper[b] = periodic[trans[b]]
    for b in range(nt - 2, -1, -1):
        ts[b] = ts[b + 1] * tcount[b + 1]
    tof = np.empty(C * nu * ntd, dtype=np.int32)
    tex = np.empty(C * nu * ntd, dtype=np.int32)
    for k in range(C):
        for u in range(nu):
            for b in range(nt):
                tof[(k * nu + u) * nt + b] = off_n[k, u, trans[b]]
                tex[(k * nu + u) * nt + b] = ext_n[k, u, trans[b]]
    tlo = np.zeros(C * nu * ntd, dtype=np.int32)
    thi = np.zeros(C * nu * ntd, dtype=np.int32)
    for k in range(C):
        for u in range(nu):
            for b in range(nt):
                ku = (k * nu + u) * nt + b
                nb = tcount[b]
                if tper[b]:
                    tlo[ku] = 0
                    thi[ku] = nb - 1
                else:
                    tlo[ku] = max(0, -tof[ku])
                    thi[ku] = min(nb - 1, nb - tof[ku] - tex[ku])
    return tcount, tper, ts, T, tof, tex, tlo, thi


@njit(cache=True, nogil=True)
def gmin_per_class(cost):
    """The least cost of each cost class over all inputs (a lower bound of
    the available ones): (n_cost_class,) float64."""
    nc, nu = cost.shape
    gminc = np.empty(nc, dtype=np.float64)
    for c in range(nc):
        g = INF
        for u in range(nu):
            if cost[c, u] < g:
                g = cost[c, u]
        gminc[c] = g
    return gminc


@njit(cache=True, nogil=True)
def pred_room(inv_ptr, inv_k, ext_n, trans, nu, C):
    """Predecessor cells per cell of each class, over all inputs (an upper
    bound: the boxes before clipping at the domain): ``(per class (C,) int64,
    their maximum)``; the heaps' headroom per finalized cell."""
    nt = trans.shape[0]
    per = np.zeros(C, dtype=np.int64)
    room = 0
    for q in range(C):
        m = 0
        for u in range(nu):
            for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                w = 1
                for b in range(nt):
                    w *= ext_n[inv_k[e], u, trans[b]]
                m += w
        per[q] = m
        if m > room:
            room = m
    return per, room


@njit(cache=True, nogil=True)
def init_counters(vol, tcount, tlo, thi, nt, T, cnt):
    """Counters ``cnt[x * nu + u]`` in the internal layout: the box volume
    where the pair does not fail, else 0 (per pair, the translation indices
    whose box stays inside the domain; ``nt`` translation dimensions, ``T``
    cells in their sub-grid, tables of :func:`trans_tables`).

    Per class and index of the outer translation dimensions, the inputs'
    volumes (0 where an outer index fails) are written along the innermost
    dimension with its range per input: a contiguous, branch-free store of
    ``nu`` counters per cell."""
    C, nu = vol.shape
    if nt == 0:
        x = 0
        for k in range(C):
            for u in range(nu):
                cnt[x] = vol[k, u]
                x += 1
        return
    last = nt - 1
    L = tcount[last]
    outer = T // L
    tj = np.zeros(nt, dtype=np.int64)
    row = np.zeros(nu, dtype=np.int64)
    lo = np.zeros(nu, dtype=np.int64)
    hi = np.zeros(nu, dtype=np.int64)
    x = 0
    for k in range(C):
        for u in range(nu):
            ku = (k * nu + u) * nt
            lo[u] = tlo[ku + last]
            hi[u] = thi[ku + last]
        for b in range(nt):
            tj[b] = 0
        for o in range(outer):
            for u in range(nu):
                ku = (k * nu + u) * nt
                cv = np.int64(vol[k, u])
                for b in range(last):
                    if tj[b] < tlo[ku + b] or tj[b] > thi[ku + b]:
                        cv = 0
                        break
                row[u] = cv
            for jj in range(L):
                for u in range(nu):
                    cnt[x + u] = row[u] if (jj >= lo[u] and jj <= hi[u]) else 0
                x += nu
            b = last - 1
            while b >= 0:
                tj[b] += 1
                if tj[b] < tcount[b]:
                    break
                tj[b] = 0
                b -= 1


@njit(cache=True, nogil=True)
def dijkstra_box(counts, periodic, dep, trans, off_n, ext_n, vol, inv_ptr, inv_k, ccls, cost,
                 state, V, cnt, prog):
    """Worst-case shortest paths to the target on a whole grid, values only:

        V(x) = 0                                           state[x] == 2 (target)
        V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]  state[x] == 1
        V(x) = inf                                         state[x] == 0 (obstacle)

    Every array over cells is in the internal layout (module docstring).

    Parameters
    ----------
    counts : (d,) int64
    periodic : (d,) uint8
    dep, trans : (nd,), (nt,) int64
        The dimensions the dynamics read (classes) and the others, sorted.
    off_n, ext_n, vol : from :func:`box_tables`
    inv_ptr : (n_class * nu + 1,) int64
    inv_k : (n_entries,) int32
        The factored inverse (:func:`symctl.kernels.inverse.build_inverse`).
    ccls : (T + C,) int32
        Cost classes in two parts: cell ``x = k * T + t`` has the cost class
        ``ccls[t] + ccls[T + k]`` (:func:`symctl.solver.packed_cost_classes`).
    cost : (n_cost_class, nu) float64, > 0
    state : (N,) uint8
        0 obstacle, 1 to solve, 2 target.
    V : (N,) float64, out
    cnt : (N * nu,) uint8, uint16 or int32
        Scratch for the counters (``cnt[x * nu + u]``); its type must hold
        the largest ``vol``.
    prog : (1,) or (2,) int64
        Cells finalized so far, updated while it runs (the GIL is released);
        a non-zero ``prog[1]`` stops the kernel at its next report (the
        caller was interrupted: the values are then incomplete).

    Returns
    -------
    int : number of cells finalized (targets not counted).
    """
    C, nu, d = ext_n.shape
    nt = trans.shape[0]
    tcount, tper, ts, T, tof, tex, tlo, thi = trans_tables(counts, periodic, trans, off_n, ext_n)
    N = C * T
    ntd = max(nt, 1)
    gminc = gmin_per_class(cost)
    room = max(1, pred_room(inv_ptr, inv_k, ext_n, trans, nu, C)[1])
    sj = np.zeros(ntd, dtype=np.int64)
    plo = np.zeros(ntd, dtype=np.int64)
    pex = np.zeros(ntd, dtype=np.int64)
    idx = np.zeros(ntd, dtype=np.int64)
    # ---- counters: the box volume where the pair does not fail, else 0
    init_counters(vol, tcount, tlo, thi, nt, T, cnt)

    # ---- the active bitmap, values, targets
    nw = (N >> 6) + 2
    act = np.zeros(nw, dtype=np.uint64)
    ntg = 0
    for x in range(N):
        sx = state[x]
        if sx == 1:
            act[x >> 6] |= _ONE << np.uint64(x & 63)
            V[x] = INF
        elif sx == 2:
            V[x] = 0.0
            ntg += 1
        else:
            V[x] = INF

    hv = np.empty(max(1024, 2 * room), dtype=np.float64)
    hx = np.empty(hv.shape[0], dtype=np.int64)
    n = 0
    tv = np.empty(hv.shape[0], dtype=np.float64)
    tx = np.empty(hv.shape[0], dtype=np.int64)
    tn = 0
    # segments: runs of equal-valued cells along a non-periodic innermost
    # translation dimension are finalized together
    nl = tcount[nt - 1] if nt > 0 else 1
    segs = nt > 0 and not tper[nt - 1]
    # the targets first (value 0, in cell order), then the heap
    y = 0
    while y < N:
        if state[y] != 2:
            y += 1
            continue
        m = 1
        if segs:
            while m < MAXSEG and y + m < N and state[y + m] == 2 and (y + m) % nl != 0:
                m += 1
        hv, hx = heap_room(hv, hx, n, m * room)
        tv, tx = heap_room(tv, tx, tn, m * room)
        n, tn = _expand(y, m, 0.0, nu, T, nt, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls,
                        cost, gminc, act, cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx)
        y += m
    done = 0
    while n > 0:
        v, y, n = _pop(hv, hx, n)
        if v != V[y]:
            continue  # stale entry
        # cells whose tentative value can no longer improve leave the bitmap
        while tn > 0 and tv[0] <= v:
            _, z, tn = _pop(tv, tx, tn)
            act[z >> 6] &= ~(_ONE << np.uint64(z & 63))
        act[y >> 6] &= ~(_ONE << np.uint64(y & 63))
        m = 1
        if segs:
            # the next cells of the row with the same value are at the top of the heap
            while (m < MAXSEG and n > 0 and hv[0] == v and hx[0] == y + m
                   and V[y + m] == v and (y + m) % nl != 0):
                _, z, n = _pop(hv, hx, n)
                act[z >> 6] &= ~(_ONE << np.uint64(z & 63))
                m += 1
        done += m
        if (done & 1023) < m:
            prog[0] = done
            if prog.shape[0] > 1 and prog[1] != 0:
                break  # the caller was interrupted (symctl.background)
        hv, hx = heap_room(hv, hx, n, m * room)
        tv, tx = heap_room(tv, tx, tn, m * room)
        n, tn = _expand(y, m, v, nu, T, nt, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls, cost,
                        gminc, act, cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx)
    prog[0] = done
    return done


# ---------------------------------------------------------------- canonical inputs
@njit(cache=True, nogil=True)
def canonical_box(counts, periodic, dep, trans, off_n, ext_n, vol, cls_coords, ccls, cost, V,
                  state, inp):
    """The controller's inputs as a function of the values alone:

        mu(x) = min { u : g(x, u) + max_{y in F(x, u)} V(y) == V(x) }

    over the available pairs, for every cell with a finite value that is not
    a target (``state`` 2: ``inp = -2``; infinite value: ``inp = -1``).
    Arrays over cells in the internal layout, ``ccls`` the cost classes in
    two parts (see :func:`dijkstra_box`).

    Returns
    -------
    int : number of cells with a finite value that no input attains (0 when
    ``V`` is the fixpoint; a larger number is a bug).
    """
    C, nu, d = ext_n.shape
    nd = dep.shape[0]
    nt = trans.shape[0]
    T = 1
    for b in range(nt):
        T *= counts[trans[b]]
    N = C * T
    # the dimensions in internal order, their counts and strides
    perm = np.empty(d, dtype=np.int64)
    for a in range(nd):
        perm[a] = dep[a]
    for b in range(nt):
        perm[nd + b] = trans[b]
    pc = np.empty(d, dtype=np.int64)
    pp = np.empty(d, dtype=np.uint8)
    st = np.ones(d, dtype=np.int64)
    for a in range(d):
        pc[a] = counts[perm[a]]
        pp[a] = periodic[perm[a]]
    for a in range(d - 2, -1, -1):
        st[a] = st[a + 1] * pc[a + 1]
    j = np.zeros(d, dtype=np.int64)     # coordinates of x, internal order
    lo = np.zeros(d, dtype=np.int64)
    ex = np.zeros(d, dtype=np.int64)
    sc = np.zeros(d, dtype=np.int64)
    bad = 0
    for x in range(N):
        if x > 0:
            for a in range(d - 1, -1, -1):
                j[a] += 1
                if j[a] < pc[a]:
                    break
                j[a] = 0
        s = state[x]
        if s == 2:
            inp[x] = -2
            continue
        vx = V[x]
        if s == 0 or not vx < INF:
            inp[x] = -1
            continue
        k = x // T
        cc = ccls[x - k * T] + ccls[T + k]
        found = -1
        for u in range(nu):
            if vol[k, u] == 0:
                continue
            fail = False
            for a in range(d):
                i = perm[a]
                o = j[a] + off_n[k, u, i]
                e = np.int64(ext_n[k, u, i])
                if pp[a]:
                    if o >= pc[a]:
                        o -= pc[a]
                elif o < 0 or o + e > pc[a]:
                    fail = True
                    break
                lo[a] = o
                ex[a] = e
                sc[a] = 0
            if fail:
                continue
            g = cost[cc, u]
            # walk the box; stop as soon as a successor makes the pair worse than V(x)
            m = -INF
            over = False
            while True:
                base = 0
                for a in range(d - 1):
                    c = lo[a] + sc[a]
                    if c >= pc[a]:
                        c -= pc[a]
                    base += c * st[a]
                cl = pc[d - 1]
                for t in range(ex[d - 1]):
                    c = lo[d - 1] + t
                    if c >= cl:
                        c -= cl
                    w = V[base + c]
                    if w > m:
                        m = w
                        if g + m > vx:
                            over = True
                            break
                if over:
                    break
                a = d - 2
                while a >= 0:
                    sc[a] += 1
                    if sc[a] < ex[a]:
                        break
                    sc[a] = 0
                    a -= 1
                if a < 0:
                    break
            if over:
                continue
            if g + m == vx:
                found = u
            break  # (g + m < V(x) would mean that V is not the fixpoint: found stays -1)
        inp[x] = found
        if found < 0:
            bad += 1
    return bad


@njit(cache=True, nogil=True)
def canonical_csr(nu, succ_ptr, succ, cost, V, state, inp):
    """:func:`canonical_box` for an explicit system: the successors of pair
    ``p = x * nu + u`` are ``succ[succ_ptr[p]:succ_ptr[p + 1]]`` (empty: the
    input is not available), its cost ``cost[p]``.  Returns the number of
    cells with a finite value that no input attains."""
    N = V.shape[0]
    bad = 0
    for x in range(N):
        s = state[x]
        if s == 2:
            inp[x] = -2
            continue
        vx = V[x]
        if s == 0 or not vx < INF:
            inp[x] = -1
            continue
        found = -1
        for u in range(nu):
            p = x * nu + u
            a, b = succ_ptr[p], succ_ptr[p + 1]
            if b == a:
                continue
            g = cost[p]
            m = -INF
            over = False
            for t in range(a, b):
                w = V[succ[t]]
                if w > m:
                    m = w
                    if g + m > vx:
                        over = True
                        break
            if over:
                continue
            if g + m == vx:
                found = u
            break
        inp[x] = found
        if found < 0:
            bad += 1
    return bad
