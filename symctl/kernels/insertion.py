"""Obstacle insertion: Alg. 1 waves, summed-area queries, backward closure, affected region."""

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
    heap_room,
    pred_box,
    pred_cells,
    succ_cells,
    workspace,
)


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
def affected_region(S, new, V, inp, forbidden, reach_lo, reach_hi, reach_tab, limit):
    """Cells whose optimal value must increase when ``new`` becomes forbidden.

    With ``V`` the optimal values before, a cell keeps its value exactly when
    some input attains ``V(x) = g(x, u) + max V(F(x, u))`` with no successor
    affected (obstacles only grow, so ``V`` is a lower bound of the new
    optimum); otherwise it is affected.  The successors of an attaining input
    have smaller values (``g > 0``), so examining, in increasing order of
    ``V``, the cells whose own input (which attains ``V``) reaches an
    affected cell decides every cell after its successors; a cell whose own
    input reaches none keeps its value and input.  Unaffected cells whose
    input lost its optimality take the first attaining one after it (written
    to ``inp``; the inputs before it did not attain the value: the inputs
    are canonical).

    ``forbidden`` (N,) uint8: obstacles, with ``new`` already marked.
    ``reach_lo``, ``reach_hi``, ``reach_tab``: box systems, the window of
    the successor boxes and which inputs reach where in it
    (:meth:`symctl.solver.BoxArrays.reach`).  When given, the cells that may
    reach an affected cell ``z`` are found in one walk of ``z - reach_hi ..
    z - reach_lo``, each cell's own input looked up in the table, instead of
    one predecessor walk per input.  Empty: the predecessor walks.
    ``limit`` (int): stop as soon as more than ``limit`` cells are known to
    be affected (the caller then re-solves everything; the region only
    grows, so stopping decides ``size > limit`` exactly); the cells
    examined so far keep what was written to ``inp``.
    Returns the affected cells other than ``new`` (int64); re-solving them
    with the other values fixed gives the new optimum.  When more than
    ``limit >= 0`` are affected: the first ``limit + 1`` found; with
    ``limit < 0``: none (nothing is examined).  Either way ``size > limit``
    exactly when the whole region is larger than ``limit``.
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    out2, j2, lo2, ex2, sc2 = workspace(S)
    d = counts.shape[0]
    union = kind == BOX and reach_lo.shape[0] == d
    ws = np.ones(d, dtype=np.int64)  # the table's strides over the window
    if union:
        for i in range(d - 2, -1, -1):
            ws[i] = ws[i + 1] * (reach_hi[i + 1] - reach_lo[i + 1] + 1)
    # pushes per expanded cell: at most one per cell of its window, or per
    # predecessor pair (the heap grows between cells: an array rebound inside
    # the loops below would cost reference counting on every pass of them)
    room = nu * max(maxpred, 1)
    if union:
        room = max(room, ws[0] * (reach_hi[0] - reach_lo[0] + 1))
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
        if nres > limit:
            break
        while h < nq:
            z = q[h]
            h += 1
            if V[z] == INF:
                # no cell's attaining input reaches a losing cell (its
                # successors all have finite values): nothing to seed
                continue
            hv, hx = heap_room(hv, hx, n, room)
            if kind == BOX:
                decode(z, cellco, j)
                qz = cls_of[z]
            if union:
                # the cells whose reach holds z, row by row along the last
                # dimension, each looked up in the table with its own input
                # (inlined by hand, as below).  x = z - reach_hi + s (wrapped
                # in periodic dimensions; clipped in the others) has the
                # offset z - x = reach_hi - s: table index w0 - s . ws
                total = 1
                w0 = 0
                for i in range(d):
                    a0 = j[i] - reach_hi[i]
                    e0 = reach_hi[i] - reach_lo[i] + 1
                    if not periodic[i]:
                        a1 = a0 + e0 - 1
                        if a0 < 0:
                            a0 = 0
                        if a1 > counts[i] - 1:
                            a1 = counts[i] - 1
                        e0 = a1 - a0 + 1
                    lo[i] = a0
                    ex[i] = e0
                    total *= e0 if e0 > 0 else 0
                    sc[i] = 0
                    w0 += (j[i] - a0 - reach_lo[i]) * ws[i]
                if total == 0:
                    continue
                last = d - 1
                e_last = ex[last]
                n_last = counts[last]
                a_last = lo[last]
                if periodic[last]:
                    a_last = a_last % n_last
                for _ in range(total // e_last):
                    base = 0
                    wb = w0
                    for i in range(last):
                        c = lo[i] + sc[i]
                        if periodic[i]:
                            c = c % counts[i]
                        base += c * strides[i]
                        wb -= sc[i] * ws[i]
                    c = a_last
                    for t in range(e_last):
                        x = base + c
                        c += 1
                        if c == n_last:
                            c = 0
                        u = inp[x]
                        if u < 0 or state[x] != 0 or forbidden[x]:
                            continue
                        if (reach_tab[cls_of[x], wb - t] >> np.uint64(u)) & np.uint64(1):
                            state[x] = 1
                            n = heap_add(hv, hx, n, V[x], x)
                    for i in range(last - 1, -1, -1):
                        sc[i] += 1
                        if sc[i] < ex[i]:
                            break
                        sc[i] = 0
                continue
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
                    n = heap_add(hv, hx, n, V[x], x)
        if n == 0:
            break
        v, x, n = heap_pop(hv, hx, n)
        keep = -1
        if kind == BOX:
            decode(x, cellco, j2)
            kx = cls_of[x]
        cx = ccls_of[x] if kind == BOX else 0
        # the inputs after its own (which reaches an affected cell): the
        # inputs are the canonical ones, the smallest that attains the value,
        # so those before it did not attain V(x) and cannot now (values only
        # grow).  (Were they not canonical, a cell might be counted affected
        # needlessly; the re-solve is exact on any superset of the region.)
        for u in range(inp[x] + 1, nu):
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


@njit(cache=True, nogil=True)
def stopgap_wave_sat(S, cand, inp, forbidden, dead, sat, sst, wlo, wcounts):
    """The same wave by box-meets-set queries (box systems): every cell of
    ``cand`` (unique; a superset of the cells whose current box meets the
    last wave's forbidden cells) whose current box meets an invalid cell, per
    the summed-area table ``sat`` of the invalid cells at the start of the
    wave over the window ``wlo .. wlo + wcounts - 1`` (full in periodic dims;
    strides ``sst``), takes the first other input whose box meets none, or is
    forbidden.  Cells forbidden during the wave are found again by the next
    one, so the waves reach the same fixpoint as :func:`stopgap_wave`.

    Each candidate's decision reads only the table, so the result does not
    depend on the order of the candidates.  Returns what :func:`stopgap_wave` returns."""
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    d = counts.shape[0]
    nw = (nu + 63) // 64
    M = cand.shape[0]
    status = np.zeros(M, dtype=np.int8)  # 1: input rewritten, 2: forbidden
    old = np.empty(M, dtype=np.int32)
    nchunk = 64
    for ch in range(nchunk):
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
