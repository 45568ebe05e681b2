"""Cell sets as rows of bits, and Alg. 1's safety fixpoint on them (numba).

Along a dimension ``b`` that the vector field does not read (the vehicle's
position ``x1``), every cell has the same successor box *relative to itself*
(:mod:`symctl.abstraction`).  A *row* is the line of cells that agree on every
dimension but ``b``; a set of cells is stored as ``bits`` (R, W) uint64, row
``r`` (the row-major index over the dimensions other than ``b``), bit ``x`` =
the cell with index ``x`` along ``b``; ``W = ceil(n_b / 64)``, the bits from
``n_b`` on are always 0.  Then

    ok_u(r) = { x : every successor of cell (r, x) under u is in V }

is one AND over the W-word rows of ``V`` that the box spans in the other
dimensions, followed by an AND of that row shifted by ``o_b .. o_b + e_b - 1``
along ``b`` (zero-filled where the box leaves a non-periodic ``b``, rotated in
a periodic one): a few dozen word operations answer for 64 cells at once.

:func:`symctl.insertion._stopgap_rows` computes Alg. 1's result in this
form with these kernels (see ``algorithm-1.md``): the greatest fixpoint

    S = nu Z. V0 ∩ ( T ∪ { x : exists u, F(x, u) ⊆ Z } )

from the valid cells ``V0`` (not forbidden; a target, or a cell with a symbol),
in rounds that re-examine only the rows whose boxes meet a row that changed
(:func:`rows_to_revisit`, :func:`fix_round`; a round's rows may be examined
in any order and by several threads at once), then the inputs
(:func:`assign_inputs`, also row by row): a kept cell keeps its input when that is still valid in
``S``, else takes the first input in index order whose successors all lie in
``S``.  That is exactly the output of Alg. 1 under the current-input reading,
whatever the order of its waves: validity only shrinks, so the last time Alg. 1
re-examines a cell it takes the first input valid then, which stays valid to
the end and hence is the first input valid in ``S``; a cell whose input stays
valid in ``S`` is never re-examined.

Conventions: ``counts``, ``periodic``, ``strides`` (d,) as in
:mod:`symctl.kernels.boxes`; ``rstrides`` (d,) int64 are the row-major
strides of the row grid (0 at ``b``), as ``symctl.insertion.row_geometry``
computes them with the row count and the words per row; ``cls_stride``
(d,) int64 maps the coordinates of a cell to its class (0 outside the
dimensions ``f`` reads, so 0 at ``b``).
"""

from __future__ import annotations

import numpy as np
from .kernels._jit import njit

_ONE = np.uint64(1)
_ALL = np.uint64(0xFFFFFFFFFFFFFFFF)


# ------------------------------------------------------------------ row words
@njit(cache=True, nogil=True)
def _last_mask(nb, W):
    r = nb - 64 * (W - 1)
    if r == 64:
        return _ALL
    return (_ONE << np.uint64(r)) - _ONE


@njit(cache=True, nogil=True)
def _shift_zero(src, s, nb, W, dst):
    """``dst[x] = src[x + s]`` for ``0 <= x + s < nb``, else 0 (x < nb)."""
    q = s >> 6          # floor division by 64, also for s < 0
    r = s & 63
    for w in range(W):
        a = w + q
        lo = src[a] if 0 <= a < W else np.uint64(0)
        if r == 0:
            dst[w] = lo
        else:
            hi = src[a + 1] if 0 <= a + 1 < W else np.uint64(0)
            dst[w] = (lo >> np.uint64(r)) | (hi << np.uint64(64 - r))
    dst[W - 1] &= _last_mask(nb, W)


@njit(cache=True, nogil=True)
def _erode(A, o, e, nb, W, periodic, out, t1, t2):
    """``out[x] = AND_{t < e} A[x + o + t]`` for ``x < nb`` (indices rotated
    when ``periodic``, zero where they leave ``0 .. nb - 1`` otherwise);
    ``t1``, ``t2`` (W,) are scratch."""
    last = _last_mask(nb, W)
    for w in range(W):
        out[w] = _ALL
    out[W - 1] &= last
    if periodic and e >= nb:
        full = A[W - 1] == last
        for w in range(W - 1):
            if A[w] != _ALL:
                full = False
        if not full:
            for w in range(W):
                out[w] = np.uint64(0)
        return
    for t in range(e):
        s = o + t
        if periodic:
            s = s % nb
            _shift_zero(A, s, nb, W, t1)
            _shift_zero(A, s - nb, nb, W, t2)
            for w in range(W):
                out[w] &= t1[w] | t2[w]
        else:
            _shift_zero(A, s, nb, W, t1)
            for w in range(W):
                out[w] &= t1[w]


@njit(cache=True, nogil=True)
def _row_ok(V, c, k, u, counts, periodic, rstrides, b, off_lo, ext, nb, W, A, out, t1, t2, idx):
    """``out`` = ok_u of the row with coordinates ``c`` (class ``k``): the
    cells of the row whose successor box under ``u`` lies in ``V`` and inside
    the domain.  Returns whether any bit is set."""
    d = counts.shape[0]
    for i in range(d):
        if i == b:
            continue
        if not periodic[i]:
            lo = c[i] + off_lo[k, u, i]
            if lo < 0 or lo + ext[k, u, i] > counts[i]:
                return False
        idx[i] = 0
    last = _last_mask(nb, W)
    for w in range(W):
        A[w] = _ALL
    A[W - 1] &= last
    n = 1
    for i in range(d):
        if i != b:
            n *= ext[k, u, i]
    for _ in range(n):
        row = 0
        for i in range(d):
            if i == b:
                continue
            cc = c[i] + off_lo[k, u, i] + idx[i]
            if periodic[i]:
                cc = cc % counts[i]
            row += cc * rstrides[i]
        anyb = np.uint64(0)
        for w in range(W):
            A[w] &= V[row, w]
            anyb |= A[w]
        if anyb == 0:
            return False
        for i in range(d - 1, -1, -1):
            if i == b:
                continue
            idx[i] += 1
            if idx[i] < ext[k, u, i]:
                break
            idx[i] = 0
    _erode(A, off_lo[k, u, b], ext[k, u, b], nb, W, periodic[b], out, t1, t2)
    anyb = np.uint64(0)
    for w in range(W):
        anyb |= out[w]
    return anyb != 0


@njit(cache=True, nogil=True)
def _row_coords(r, counts, rstrides, b, c):
    for i in range(counts.shape[0]):
        if i == b:
            c[i] = 0
        else:
            c[i] = (r // rstrides[i]) % counts[i]


@njit(cache=True, nogil=True)
def _cls(c, cls_stride):
    k = 0
    for i in range(c.shape[0]):
        k += c[i] * cls_stride[i]
    return k


@njit(cache=True, nogil=True)
def rows_from_cells(inp, forbidden, nb, sb, V, T, wit):
    """Bit rows of the valid cells ``V`` (not forbidden, ``inp >= 0`` or a
    target ``inp == -2``) and of the targets ``T`` among them: (R, W) uint64
    each, written in place.  Row ``r = hi * sb + lo`` holds the cells
    ``hi * nb * sb + x * sb + lo``, ``sb`` the cell stride of ``b``.
    ``wit`` (R, K) int32 receives the first distinct inputs of each row's
    cells (-1 after the last)."""
    R, W = V.shape
    K = wit.shape[1]
    nchunk = min(R, 256)
    for ch in range(nchunk):
        r0 = ch * R // nchunk
        r1 = (ch + 1) * R // nchunk
        for r in range(r0, r1):
            for w in range(W):
                V[r, w] = 0
                T[r, w] = 0
            for t in range(K):
                wit[r, t] = -1
        for x in range(nb):
            w = x >> 6
            bit = _ONE << np.uint64(x & 63)
            for r in range(r0, r1):
                hi = r // sb
                cell = hi * nb * sb + x * sb + (r - hi * sb)
                if forbidden[cell]:
                    continue
                v = inp[cell]
                if v >= 0:
                    V[r, w] |= bit
                    for t in range(K):
                        if wit[r, t] == v:
                            break
                        if wit[r, t] < 0:
                            wit[r, t] = v
                            break
                elif v == -2:
                    V[r, w] |= bit
                    T[r, w] |= bit


@njit(cache=True, nogil=True)
def rows_of_cells(cells, nb, sb, R):
    """Mask (R,) uint8 of the rows that hold ``cells`` (flat, int64)."""
    m = np.zeros(R, dtype=np.uint8)
    for a in range(cells.shape[0]):
        z = cells[a]
        hi = z // (nb * sb)
        m[hi * sb + z % sb] = 1
    return m


@njit(cache=True, nogil=True)
def _dilate_dim(src, dst, n, s, lo, hi, periodic):
    """``dst[r] = OR_{t = lo..hi} src[r + t * s]`` along one row dimension
    (count ``n``, row stride ``s``): wrapped when periodic, clipped else."""
    R = src.shape[0]
    full = periodic and hi - lo + 1 >= n
    for r in range(R):
        ci = (r // s) % n
        base = r - ci * s
        v = 0
        if full:
            for cc in range(n):
                if src[base + cc * s]:
                    v = 1
                    break
        else:
            for t in range(lo, hi + 1):
                cc = ci + t
                if periodic:
                    cc = cc % n
                elif cc < 0 or cc >= n:
                    continue
                if src[base + cc * s]:
                    v = 1
                    break
        dst[r] = v


@njit(cache=True, nogil=True)
def rows_to_revisit(changed, counts, periodic, rstrides, b, reach_lo, reach_hi):
    """Rows whose successor boxes (under any input) may meet a row of
    ``changed`` (R,) uint8: row ``r`` with coordinates ``c`` is marked when a
    changed row lies in ``c + reach_lo .. c + reach_hi``.  (R,) uint8."""
    src = changed.copy()
    dst = np.empty_like(src)
    for i in range(counts.shape[0]):
        if i == b:
            continue
        _dilate_dim(src, dst, counts[i], rstrides[i], reach_lo[i], reach_hi[i], periodic[i])
        src, dst = dst, src
    return src


@njit(cache=True, nogil=True)
def fix_round(V, T, todo, changed, okc, seen, wit, counts, periodic, rstrides, b, cls_stride,
               off_lo, ext, valid):
    """One round: every row of ``todo`` drops the cells that are not targets
    and have no input whose successors all lie in ``V``; ``changed[r] = 1``
    where a row lost cells.

    ``okc`` (R, nu, W) uint64 holds, per row and input, a superset of ok_u
    (all ones until the row is first ``seen``): ``V`` only shrinks, so ok_u
    does too, and an input whose cached bits miss every cell still to cover is
    not evaluated again.  ``wit`` (R, K) int32: inputs to try first (at
    first the cells' own inputs, then those that covered the row last time),
    so that a row whose cells are still served is decided in a few
    evaluations.  Every removal is justified by a superset of the
    fixpoint, so reading a row that this round already shrank is harmless
    (the rows may be examined in any order)."""
    R, W = V.shape
    d = counts.shape[0]
    nu = off_lo.shape[1]
    nb = counts[b]
    M = todo.shape[0]
    nchunk = min(M, 64)
    for ch in range(nchunk):
        c = np.zeros(d, dtype=np.int64)
        idx = np.zeros(d, dtype=np.int64)
        A = np.empty(W, dtype=np.uint64)
        need = np.empty(W, dtype=np.uint64)
        cover = np.empty(W, dtype=np.uint64)
        t1 = np.empty(W, dtype=np.uint64)
        t2 = np.empty(W, dtype=np.uint64)
        K = wit.shape[1]
        order = np.empty(nu + K, dtype=np.int64)
        tried = np.zeros(nu, dtype=np.uint8)
        used = np.empty(K, dtype=np.int64)
        for a in range(ch * M // nchunk, (ch + 1) * M // nchunk):
            r = todo[a]
            anyn = np.uint64(0)
            for w in range(W):
                need[w] = V[r, w] & ~T[r, w]
                cover[w] = 0
                anyn |= need[w]
            if anyn == 0:
                continue
            _row_coords(r, counts, rstrides, b, c)
            k = _cls(c, cls_stride)
            if not seen[r]:
                seen[r] = 1
                for u in range(nu):
                    for w in range(W):
                        okc[r, u, w] = _ALL
            no = 0
            for t in range(K):
                u = wit[r, t]
                if u < 0:
                    break
                if not tried[u]:
                    tried[u] = 1
                    order[no] = u
                    no += 1
            for u in range(nu):
                if not tried[u]:
                    order[no] = u
                    no += 1
            for t in range(no):
                tried[order[t]] = 0
            nused = 0
            for t in range(no):
                u = order[t]
                # only inputs that may still cover a cell not yet covered
                live = False
                for w in range(W):
                    if okc[r, u, w] & need[w] & ~cover[w]:
                        live = True
                        break
                if not live:
                    continue
                ok = okc[r, u]
                if not (valid[k, u] and _row_ok(V, c, k, u, counts, periodic, rstrides, b,
                                                off_lo, ext, nb, W, A, ok, t1, t2, idx)):
                    ok[:] = 0
                    continue
                done = True
                gain = False
                for w in range(W):
                    if ok[w] & need[w] & ~cover[w]:
                        gain = True
                    cover[w] |= ok[w] & need[w]
                    if cover[w] != need[w]:
                        done = False
                if gain and nused < K:
                    used[nused] = u
                    nused += 1
                if done:
                    break
            for t in range(K):
                wit[r, t] = used[t] if t < nused else -1
            lost = False
            for w in range(W):
                nv = V[r, w] & (cover[w] | T[r, w])
                if nv != V[r, w]:
                    V[r, w] = nv
                    lost = True
            if lost:
                changed[r] = 1


@njit(cache=True, nogil=True)
def assign_inputs(V0, V, T, rows, inp, forbidden, counts, periodic, strides, rstrides, b,
                  cls_stride, off_lo, ext, valid, chbits):
    """Alg. 1's inputs from the fixpoint ``V`` on the rows ``rows`` (int64):
    the cells of ``V0`` not in ``V`` lose their symbol (``inp = -1``) and are
    forbidden; a kept non-target cell keeps ``inp`` when its box under it lies
    in ``V``, else takes the first such input.  ``chbits`` (len(rows), W)
    uint64 marks the cells rewritten.  Returns the number of kept cells
    without any valid input (0 when ``V`` is a fixpoint)."""
    R, W = V.shape
    d = counts.shape[0]
    nu = off_lo.shape[1]
    nb = counts[b]
    sb = strides[b]
    M = rows.shape[0]
    nchunk = min(M, 64)
    bad = np.zeros(max(nchunk, 1), dtype=np.int64)
    for ch in range(nchunk):
        c = np.zeros(d, dtype=np.int64)
        idx = np.zeros(d, dtype=np.int64)
        A = np.empty(W, dtype=np.uint64)
        t1 = np.empty(W, dtype=np.uint64)
        t2 = np.empty(W, dtype=np.uint64)
        cache = np.empty((nu, W), dtype=np.uint64)
        have = np.zeros(nu, dtype=np.uint8)
        for a in range(ch * M // nchunk, (ch + 1) * M // nchunk):
            r = rows[a]
            _row_coords(r, counts, rstrides, b, c)
            k = _cls(c, cls_stride)
            base = 0
            for i in range(d):
                base += c[i] * strides[i]
            have[:] = 0
            for x in range(nb):
                w = x >> 6
                bit = _ONE << np.uint64(x & 63)
                if not (V0[r, w] & bit):
                    continue
                cell = base + x * sb
                if not (V[r, w] & bit):
                    inp[cell] = -1
                    forbidden[cell] = 1
                    chbits[a, w] |= bit
                    continue
                if T[r, w] & bit:
                    continue
                u = inp[cell]
                if not have[u]:
                    if not (valid[k, u] and _row_ok(V, c, k, u, counts, periodic, rstrides, b,
                                                    off_lo, ext, nb, W, A, cache[u], t1, t2,
                                                    idx)):
                        cache[u, :] = 0
                    have[u] = 1
                if cache[u, w] & bit:
                    continue
                found = False
                for u2 in range(nu):
                    if not have[u2]:
                        if not (valid[k, u2] and _row_ok(V, c, k, u2, counts, periodic, rstrides,
                                                         b, off_lo, ext, nb, W, A, cache[u2], t1,
                                                         t2, idx)):
                            cache[u2, :] = 0
                        have[u2] = 1
                    if cache[u2, w] & bit:
                        inp[cell] = u2
                        found = True
                        break
                chbits[a, w] |= bit
                if not found:
                    bad[ch] += 1
                    inp[cell] = -1
                    forbidden[cell] = 1
    return bad.sum()


@njit(cache=True, nogil=True)
def cells_of_bits(rows, chbits, nb, sb):
    """Flat cells (int64) of the bits set in ``chbits`` (len(rows), W)."""
    M, W = chbits.shape
    n = 0
    for a in range(M):
        for w in range(W):
            m = chbits[a, w]
            while m:
                m &= m - _ONE
                n += 1
    out = np.empty(n, dtype=np.int64)
    n = 0
    for a in range(M):
        r = rows[a]
        hi = r // sb
        base = hi * nb * sb + (r - hi * sb)
        for w in range(W):
            if chbits[a, w] == 0:
                continue
            for t in range(64):
                if (chbits[a, w] >> np.uint64(t)) & _ONE:
                    out[n] = base + (64 * w + t) * sb
                    n += 1
    return out
