"""Block kernels: the local solve of one block of a decomposed grid, resumed
round after round (:mod:`symctl.blocks`, ``docs/distributed.md``).

A block is solved on its *window*: its own cells plus the halo, the cells
that its pairs' successor boxes reach outside it.  The window is laid out as
the box solver lays out a grid (:mod:`symctl.kernels.boxsolve`): cells
row-major over the dimensions the dynamics read (classes, outer), then the
others (translation, inner), with the box solver's one-byte counters, active
bitmap and prune heap.  Halo cells take part like any cell: a halo value
that arrives (a message from the block that owns the cell) is pushed on the
block's heap and *reached* when it is popped, as a cell of the block is when
it is finalized.

Everything is kept between rounds (values, counters, bitmaps, the heaps, the
watermark ``M``: the largest value popped so far).  A round pops cells in
value order up to a threshold ``theta`` or a work budget.  A popped cell is
final for the block *given what it knows*: a halo value may still arrive
lower than values the block has already popped (the owner was behind, or
corrects itself).  Two paths keep the result exact:

* **in order** (a pop at ``v >= M``): the box solver's step
  (:func:`symctl.kernels.boxsolve._expand`): the active predecessor pairs'
  counters drop; a pair whose last successor this is has the value
  ``g + v`` (every other successor was reached at a value ``<= M <= v``).
  A cell that cannot improve any more by an in-order event
  (``V[x] <= M + min_u g(x, u)``) leaves the active bitmap and its counters
  are no longer kept;
* **late** (a pop at ``v < M``: a halo value that arrived late, or a cell
  that decreased because of one): every predecessor pair of the cell is
  looked at, active or not; a pair that can still improve its cell
  (``g + v < V[x]``) and whose successors are all reached is evaluated by a
  scan of its box (``g + max``), and the cell decreases if it improves.

Every value is an upper bound of the least fixpoint ``V*`` and is computed
as ``g + max`` of the same numbers as in the in-process solve; when no block
has anything left to pop and no message is in flight the values are a
fixpoint, hence ``V*`` to the last bit.  ``docs/distributed.md`` gives the
argument.

Cell codes ``st`` (uint8): :data:`OBSTACLE`, :data:`TARGET`, :data:`INNER`
(a cell of the block), :data:`EDGE` (a cell of the block that lies in another
block's window: its pops are sent), and ``HALO + s`` for a halo cell owned by
the block's ``s``-th sender.

Finite systems (explicit successor lists) use :func:`csr_round`: the same
rounds and paths without the bitmaps (every counter is kept).
"""

from __future__ import annotations

import numpy as np
from ._jit import njit

from .boxes import heap_room
from .boxsolve import MAXSEG, _expand, _heap_add, _pop, init_counters

from .codes import (EDGE, HALO, INNER, N_STATS, OBSTACLE, ST_HALO,  # noqa: F401
                    ST_HALO_LATE, ST_IMPROVE_LATE, ST_LATE, ST_POPS, ST_SCAN, ST_WORK, TARGET)

INF = np.inf
_ONE = np.uint64(1)


@njit(cache=True, nogil=True, inline='always')
def _bit(a, x):
    return (a[x >> 6] >> np.uint64(x & 63)) & _ONE


@njit(cache=True, nogil=True, inline='always')
def _set(a, x):
    a[x >> 6] |= _ONE << np.uint64(x & 63)


@njit(cache=True, nogil=True, inline='always')
def _clear(a, x):
    a[x >> 6] &= ~(_ONE << np.uint64(x & 63))


# ------------------------------------------------------------------ box blocks
@njit(cache=True, nogil=True)
def _scan(x, k, u, g, vx, T, nt, trans, tcount, dep, cls_coords, off_n, ext_n, vol, perm, pc, pp,
          pst, V, R, lo, ex, sc, j):
    """``max V`` over the successor box of the window cell ``x`` (class ``k``)
    under ``u``.  Returns ``(max, status, cells looked at)``: status 0 when
    the pair is live (every successor reached), 1 when it fails (its box
    leaves the window at a border of the domain), 2 when a successor is not
    reached yet, 3 when it stopped early because ``g + max >= vx`` (the pair
    cannot improve its cell)."""
    if vol[k, u] == 0:
        return INF, 1, 0
    nd = dep.shape[0]
    d = nd + nt
    for a in range(nd):
        j[a] = cls_coords[k, dep[a]]
    s = x - k * T
    for b in range(nt - 1, -1, -1):
        j[nd + b] = s % tcount[b]
        s //= tcount[b]
    for a in range(d):
        i = perm[a]
        o = j[a] + off_n[k, u, i]
        e = np.int64(ext_n[k, u, i])
        if pp[a]:
            if o >= pc[a]:
                o -= pc[a]
        elif o < 0 or o + e > pc[a]:
            return INF, 1, 0
        lo[a] = o
        ex[a] = e
        sc[a] = 0
    m = -INF
    looked = 0
    while True:
        base = 0
        for a in range(d - 1):
            c = lo[a] + sc[a]
            if c >= pc[a]:
                c -= pc[a]
            base += c * pst[a]
        cl = pc[d - 1]
        for t in range(ex[d - 1]):
            c = lo[d - 1] + t
            if c >= cl:
                c -= cl
            y = base + c
            looked += 1
            if _bit(R, y) == 0:
                return m, 2, looked
            w = V[y]
            if w > m:
                m = w
                if g + m >= vx:
                    return m, 3, looked
        a = d - 2
        while a >= 0:
            sc[a] += 1
            if sc[a] < ex[a]:
                break
            sc[a] = 0
            a -= 1
        if a < 0:
            break
    return m, 0, looked


@njit(cache=True, nogil=True)
def _late(y, v, first, M, nu, T, nt, trans, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls,
          cost, gminc, dep, cls_coords, off_n, ext_n, vol, perm, pc, pp, pst, st, act, R, cnt, V,
          hv, hx, n, tv, tx, tn, sj, plo, pex, idx, lo, ex, sc, j, stats):
    """The late path for the cell ``y`` popped at ``v < M`` (``first``: it is
    reached for the first time): every predecessor pair of ``y`` in the
    block (module docstring).  Returns the heaps and their sizes and the
    number of cells that improved."""
    last = nt - 1
    q = y // T
    s = y - q * T
    for b in range(nt - 1, -1, -1):
        sj[b] = s % tcount[b]
        s //= tcount[b]
    nl = tcount[last] if nt > 0 else 1
    improved = 0
    for u in range(nu):
        for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
            k = inv_k[e]
            ku = (k * nu + u) * nt
            empty = False
            for b in range(nt):
                exb = np.int64(tex[ku + b])
                hi = sj[b] - tof[ku + b]
                lob = hi - exb + 1
                nb = tcount[b]
                if tper[b]:
                    while lob < 0:
                        lob += nb
                else:
                    if lob < 0:
                        lob = 0
                    if hi > nb - 1:
                        hi = nb - 1
                    exb = hi - lob + 1
                    if exb <= 0:
                        empty = True
                        break
                plo[b] = lob
                pex[b] = exb
                idx[b] = 0
            if empty:
                continue
            blk = k * T
            l0 = plo[last] if nt > 0 else 0
            e0 = pex[last] if nt > 0 else 1
            while True:
                base = blk
                for b in range(last):
                    c = plo[b] + idx[b]
                    if c >= tcount[b]:
                        c -= tcount[b]
                    base += c * ts[b]
                for t in range(e0):
                    c = l0 + t
                    if c >= nl:
                        c -= nl
                    x = base + c
                    sx = st[x]
                    if sx != INNER and sx != EDGE:
                        continue
                    stats[ST_WORK] += 1
                    p = x * nu + u
                    active = _bit(act, x) != 0
                    if active:
                        cv = cnt[p]
                        if cv != 0:
                            if first:
                                cv -= 1
                                cnt[p] = cv
                            if cv != 0:
                                continue
                    cc = ccls[x - blk] + ccls[T + k]
                    g = cost[cc, u]
                    vx = V[x]
                    if not (g + v < vx):
                        continue
                    mx, status, looked = _scan(x, k, u, g, vx, T, nt, trans, tcount, dep,
                                               cls_coords, off_n, ext_n, vol, perm, pc, pp, pst,
                                               V, R, lo, ex, sc, j)
                    stats[ST_SCAN] += looked
                    stats[ST_WORK] += looked
                    if status != 0:
                        continue
                    cand = g + mx
                    if cand < vx:
                        V[x] = cand
                        hv, hx = heap_room(hv, hx, n, 1)
                        n = _heap_add(hv, hx, n, cand, x)
                        improved += 1
                        if active:
                            gm = gminc[cc]
                            thr = cand - gm
                            if thr + gm < cand:
                                thr = cand
                            if thr <= M:
                                _clear(act, x)
                            else:
                                tv, tx = heap_room(tv, tx, tn, 1)
                                tn = _heap_add(tv, tx, tn, thr, x)
                b = last - 1
                while b >= 0:
                    idx[b] += 1
                    if idx[b] < pex[b]:
                        break
                    idx[b] = 0
                    b -= 1
                if b < 0:
                    break
    return hv, hx, n, tv, tx, tn, improved


@njit(cache=True, nogil=True)
def box_start(S, st, V, cnt, act, R, stats):
    """Set a box block up: counters, the active bitmap (the block's cells),
    values (targets 0, the others inf), and every target of the window
    (the block's and the halo's) finalized at value 0, in order.

    ``S`` is the static tuple of :func:`symctl.blocks._box_block`.
    Returns the heaps ``(hv, hx, n, tv, tx, tn)``.
    """
    (nu, T, nt, trans, tcount, tper, ts, tof, tex, tlo, thi, inv_ptr, inv_k, ccls, cost, gminc,
     dep, cls_coords, off_n, ext_n, vol, perm, pc, pp, pst, predw, room) = S
    N = st.shape[0]
    init_counters(vol, tcount, tlo, thi, nt, T, cnt)
    for x in range(N):
        sx = st[x]
        if sx == INNER or sx == EDGE:
            _set(act, x)
            V[x] = INF
        elif sx == TARGET:
            V[x] = 0.0
            _set(R, x)
        else:
            V[x] = INF
    ntd = max(nt, 1)
    sj = np.zeros(ntd, dtype=np.int64)
    plo = np.zeros(ntd, dtype=np.int64)
    pex = np.zeros(ntd, dtype=np.int64)
    idx = np.zeros(ntd, dtype=np.int64)
    hv = np.empty(max(1024, 2 * room), dtype=np.float64)
    hx = np.empty(hv.shape[0], dtype=np.int64)
    tv = np.empty(hv.shape[0], dtype=np.float64)
    tx = np.empty(hv.shape[0], dtype=np.int64)
    n = 0
    tn = 0
    nl = tcount[nt - 1] if nt > 0 else 1
    segs = nt > 0 and not tper[nt - 1]
    y = 0
    while y < N:
        if st[y] != TARGET:
            y += 1
            continue
        m = 1
        if segs:
            while m < MAXSEG and y + m < N and st[y + m] == TARGET and (y + m) % nl != 0:
                m += 1
        hv, hx = heap_room(hv, hx, n, m * room)
        tv, tx = heap_room(tv, tx, tn, m * room)
        n, tn = _expand(y, m, 0.0, nu, T, nt, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls,
                        cost, gminc, act, cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx)
        stats[ST_WORK] += m * predw[y // T]
        y += m
    return hv, hx, n, tv, tx, tn


@njit(cache=True, nogil=True)
def box_round(S, st, V, cnt, act, R, hv, hx, n, tv, tx, tn, M, theta, budget, hidx, hval, stats,
              dep_imp, chg):
    """One round of a box block.

    Applies the halo values ``hval`` at the window cells ``hidx`` (those
    lower than the block's), then pops cells in value order while the least
    value is ``<= theta`` and the round's work is below ``budget`` (< 0: no
    limit): in order (``v >= M``) or late (module docstring).

    Parameters
    ----------
    S : static tuple (:func:`symctl.blocks._box_block`)
    st : (Nw,) uint8
        Cell codes.
    V : (Nw,) float64, in/out
    cnt : (Nw * nu,) uint8, uint16 or int32, in/out
    act, R : (Nw // 64 + 2,) uint64, in/out
        Active and reached bitmaps.
    hv, hx, n, tv, tx, tn
        The heap of tentative values and the prune heap, with their sizes.
    M : float
        The watermark: the largest value popped so far.
    theta : float
    budget : int
    hidx : (H,) int64
    hval : (H,) float64
    stats : (N_STATS,) int64, in/out
    dep_imp : (n_senders,) int64, in/out
        Cells improved by the pops of each sender's halo cells.
    chg : (C,) int64
        Scratch for the popped cells with code EDGE (grown as needed).

    Returns
    -------
    (hv, hx, n, tv, tx, tn, M, chg, nch)
        The heaps, the new watermark, and the EDGE cells popped in this round
        (``chg[:nch]``, each at most once).
    """
    (nu, T, nt, trans, tcount, tper, ts, tof, tex, tlo, thi, inv_ptr, inv_k, ccls, cost, gminc,
     dep, cls_coords, off_n, ext_n, vol, perm, pc, pp, pst, predw, room) = S
    d = perm.shape[0]
    ntd = max(nt, 1)
    sj = np.zeros(ntd, dtype=np.int64)
    plo = np.zeros(ntd, dtype=np.int64)
    pex = np.zeros(ntd, dtype=np.int64)
    idx = np.zeros(ntd, dtype=np.int64)
    lo = np.zeros(d, dtype=np.int64)
    ex = np.zeros(d, dtype=np.int64)
    sc = np.zeros(d, dtype=np.int64)
    j = np.zeros(d, dtype=np.int64)
    for i in range(hidx.shape[0]):
        h = hidx[i]
        w = hval[i]
        if w < V[h]:
            V[h] = w
            hv, hx = heap_room(hv, hx, n, 1)
            n = _heap_add(hv, hx, n, w, h)
    nl = tcount[nt - 1] if nt > 0 else 1
    segs = nt > 0 and not tper[nt - 1]
    nch = 0
    w0 = stats[ST_WORK]
    while n > 0:
        if hv[0] > theta:
            break
        if budget >= 0 and stats[ST_WORK] - w0 >= budget:
            break
        v, y, n = _pop(hv, hx, n)
        if v != V[y]:
            continue  # stale entry
        if v >= M:
            M = v
            while tn > 0 and tv[0] <= v:
                _, z, tn = _pop(tv, tx, tn)
                _clear(act, z)
            _clear(act, y)
            m = 1
            if segs:
                while (m < MAXSEG and n > 0 and hv[0] == v and hx[0] == y + m
                       and V[y + m] == v and (y + m) % nl != 0):
                    _, z, n = _pop(hv, hx, n)
                    _clear(act, z)
                    m += 1
            src = -1
            for i in range(m):
                z = y + i
                _set(R, z)
                sz = st[z]
                if sz == EDGE:
                    if nch == chg.shape[0]:
                        c2 = np.empty(2 * nch + 16, dtype=np.int64)
                        c2[:nch] = chg[:nch]
                        chg = c2
                    chg[nch] = z
                    nch += 1
                elif sz >= HALO:
                    src = sz - HALO
                    stats[ST_HALO] += 1
            stats[ST_POPS] += m
            hv, hx = heap_room(hv, hx, n, m * room)
            tv, tx = heap_room(tv, tx, tn, m * room)
            n0 = n
            n, tn = _expand(y, m, v, nu, T, nt, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls,
                            cost, gminc, act, cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx)
            stats[ST_WORK] += m * predw[y // T]
            if src >= 0:
                dep_imp[src] += n - n0
        else:
            first = _bit(R, y) == 0
            _set(R, y)
            sy = st[y]
            if sy == EDGE:
                if nch == chg.shape[0]:
                    c2 = np.empty(2 * nch + 16, dtype=np.int64)
                    c2[:nch] = chg[:nch]
                    chg = c2
                chg[nch] = y
                nch += 1
            stats[ST_LATE] += 1
            hv, hx, n, tv, tx, tn, imp = _late(
                y, v, first, M, nu, T, nt, trans, tcount, tper, ts, tof, tex, inv_ptr, inv_k, ccls,
                cost, gminc, dep, cls_coords, off_n, ext_n, vol, perm, pc, pp, pst, st, act, R,
                cnt, V, hv, hx, n, tv, tx, tn, sj, plo, pex, idx, lo, ex, sc, j, stats)
            stats[ST_IMPROVE_LATE] += imp
            if sy >= HALO:
                stats[ST_HALO_LATE] += 1
                dep_imp[sy - HALO] += imp
    return hv, hx, n, tv, tx, tn, M, chg, nch


# ------------------------------------------------------------------ finite blocks
@njit(cache=True, nogil=True)
def csr_start(nu, succ_ptr, succ, cost1d, pred_ptr, pred_x, st, V, cnt, R, stats):
    """Set a finite block up (window cells ``0 .. Mb-1`` are its states, in
    order; ``succ_ptr``/``succ`` over its pairs ``p = x * nu + u`` list window
    cells, ``pred_ptr``/``pred_x`` over ``(window cell) * nu + u`` list block
    states): counters (the successors of each pair that are not reached: 0
    for an input that is not available), values, the targets reached at
    value 0, and the pairs whose successors are all targets evaluated.
    Returns the heap ``(hv, hx, n)``."""
    Nw = st.shape[0]
    Mb = (succ_ptr.shape[0] - 1) // max(nu, 1)
    for p in range(Mb * nu):
        cnt[p] = succ_ptr[p + 1] - succ_ptr[p]
    for x in range(Nw):
        if st[x] == TARGET:
            V[x] = 0.0
            _set(R, x)
        else:
            V[x] = INF
    for y in range(Nw):
        if st[y] != TARGET:
            continue
        for u in range(nu):
            for t in range(pred_ptr[y * nu + u], pred_ptr[y * nu + u + 1]):
                cnt[pred_x[t] * nu + u] -= 1
                stats[ST_WORK] += 1
    hv = np.empty(1024, dtype=np.float64)
    hx = np.empty(1024, dtype=np.int64)
    n = 0
    for x in range(Mb):
        if st[x] != INNER and st[x] != EDGE:
            continue
        for u in range(nu):
            p = x * nu + u
            if cnt[p] != 0 or succ_ptr[p + 1] == succ_ptr[p]:
                continue
            cand = cost1d[p] + 0.0  # every successor is a target
            if cand < V[x]:
                V[x] = cand
                hv, hx = heap_room(hv, hx, n, 1)
                n = _heap_add(hv, hx, n, cand, x)
    return hv, hx, n


@njit(cache=True, nogil=True)
def succ_cost(p, succ_ptr, succ, V):
    """``max V`` over the successors of the pair ``p`` (-inf when it has none)."""
    m = -INF
    for t in range(succ_ptr[p], succ_ptr[p + 1]):
        w = V[succ[t]]
        if w > m:
            m = w
    return m


@njit(cache=True, nogil=True)
def csr_round(nu, succ_ptr, succ, cost1d, pred_ptr, pred_x, st, V, cnt, R, hv, hx, n, M, theta,
              budget, hidx, hval, stats, dep_imp, chg):
    """:func:`box_round` for a finite block (arrays of :func:`csr_start`).

    Every pair keeps its counter (the number of its successors not reached
    yet), so a pair is evaluated when it becomes live, and again (by a scan
    of its successors) when one of them decreases; in order its value is
    ``g + v`` without a scan.

    Returns ``(hv, hx, n, M, chg, nch)``.
    """
    for i in range(hidx.shape[0]):
        h = hidx[i]
        w = hval[i]
        if w < V[h]:
            V[h] = w
            hv, hx = heap_room(hv, hx, n, 1)
            n = _heap_add(hv, hx, n, w, h)
    nch = 0
    w0 = stats[ST_WORK]
    while n > 0:
        if hv[0] > theta:
            break
        if budget >= 0 and stats[ST_WORK] - w0 >= budget:
            break
        v, y, n = _pop(hv, hx, n)
        if v != V[y]:
            continue
        inorder = v >= M
        if inorder:
            M = v
            stats[ST_POPS] += 1
        else:
            stats[ST_LATE] += 1
        first = _bit(R, y) == 0
        _set(R, y)
        sy = st[y]
        if sy == EDGE:
            if nch == chg.shape[0]:
                c2 = np.empty(2 * nch + 16, dtype=np.int64)
                c2[:nch] = chg[:nch]
                chg = c2
            chg[nch] = y
            nch += 1
        imp = 0
        for u in range(nu):
            for t in range(pred_ptr[y * nu + u], pred_ptr[y * nu + u + 1]):
                x = pred_x[t]
                stats[ST_WORK] += 1
                p = x * nu + u
                cv = cnt[p]
                if first:
                    cv -= 1
                    cnt[p] = cv
                if cv != 0 or (st[x] != INNER and st[x] != EDGE):
                    continue
                g = cost1d[p]
                if not (g + v < V[x]):
                    continue
                if inorder:
                    cand = g + v  # (an in-order pop is a first reach)
                else:
                    cand = g + succ_cost(p, succ_ptr, succ, V)
                    stats[ST_SCAN] += succ_ptr[p + 1] - succ_ptr[p]
                    stats[ST_WORK] += succ_ptr[p + 1] - succ_ptr[p]
                if cand < V[x]:
                    V[x] = cand
                    hv, hx = heap_room(hv, hx, n, 1)
                    n = _heap_add(hv, hx, n, cand, x)
                    imp += 1
        if not inorder:
            stats[ST_IMPROVE_LATE] += imp
        if sy >= HALO:
            if inorder:
                stats[ST_HALO] += 1
            else:
                stats[ST_HALO_LATE] += 1
            dep_imp[sy - HALO] += imp
    return hv, hx, n, M, chg, nch
