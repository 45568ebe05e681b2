"""The safety (invariance) game: the greatest fixpoint of the controllable
predecessor inside a safe set, with every input that keeps the loop in it.

Three ways to enumerate predecessors: through the system tuple (the factored
index of a box system, or a finite system's lists; :func:`invariance`);
explicit lists built for the allowed pairs of a box system
(:func:`box_available`, :func:`box_predecessors`, :func:`invariance_csr`),
which cost less where the vector field reads every state (each cell its own
class: the factored index would be as long as the transitions, with extra
tables per entry); or the allowed pairs bucketed by the lower corner of
their box (:func:`box_corners`, :func:`invariance_corners`): one entry per
pair instead of one per transition, the predecessors of a cell ``y`` being
the pairs whose corner lies in the ``emax`` window below ``y`` and whose
extent reaches ``y`` (cheaper still where the boxes are small)."""

from __future__ import annotations

import numpy as np
from ._jit import njit

from .boxes import advance, box_fails, pred_cells, workspace


@njit(cache=True, nogil=True)
def box_available(counts, periodic, cellco, cls_of, off_lo, ext, valid, safe, allowed):
    """``allowed[x * nu + u] = 1`` for every safe cell ``x`` and every input
    ``u`` whose successor box stays in the domain (non-periodic dimensions)
    and whose nominal successor is finite, else 0; the box system's own
    arrays (:class:`symctl.solver.BoxArrays`), no predecessor index.

    Parameters
    ----------
    counts : (d,) int64
    periodic : (d,) uint8
    cellco : (N, d) int32
    cls_of : (N,) int32
    off_lo, ext : (n_class, nu, d) int32
    valid : (n_class, nu) uint8
    safe : (N,) uint8
    allowed : (N * nu,) uint8, out
    """
    N = cellco.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    j = np.empty(d, dtype=np.int64)
    for x in range(N):
        k = cls_of[x]
        for i in range(d):
            j[i] = cellco[x, i]
        for u in range(nu):
            a = 0
            if safe[x] and valid[k, u] and not box_fails(j, off_lo[k, u], ext[k, u], counts,
                                                         periodic):
                a = 1
            allowed[x * nu + u] = a


@njit(cache=True, nogil=True)
def box_predecessors(counts, periodic, strides, cellco, cls_of, off_lo, ext, allowed):
    """Explicit predecessor lists of the allowed pairs of a box system.

    Parameters
    ----------
    counts, periodic, strides : (d,) int64, uint8, int64
    cellco : (N, d) int32
    cls_of : (N,) int32
    off_lo, ext : (n_class, nu, d) int32
    allowed : (N * nu,) uint8
        Only these pairs are listed (their boxes stay in the domain).

    Returns
    -------
    pred_ptr : (N * nu + 1,) int64
        The cells ``x`` with ``y`` in the box of an allowed pair ``(x, u)``
        are ``pred_x[pred_ptr[y * nu + u]:pred_ptr[y * nu + u + 1]]``, in
        increasing order.
    pred_x : (T,) int32
    """
    N = cellco.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    ptr = np.zeros(N * nu + 1, dtype=np.int64)
    idx = np.zeros(d, dtype=np.int64)
    lo = np.zeros(d, dtype=np.int64)
    ex = np.zeros(d, dtype=np.int64)
    pred_x = np.empty(0, dtype=np.int32)
    fill = np.empty(0, dtype=np.int64)
    last = d - 1
    for sweep in range(2):
        if sweep == 1:
            for t in range(1, ptr.shape[0]):
                ptr[t] += ptr[t - 1]
            pred_x = np.empty(ptr[-1], dtype=np.int32)
            fill = ptr[:-1].copy()
        for x in range(N):
            k = cls_of[x]
            for u in range(nu):
                if allowed[x * nu + u] == 0:
                    continue
                # the box, wrapped into [0, count) in periodic dimensions (an
                # allowed pair's box lies inside the others)
                for i in range(d):
                    c = cellco[x, i] + off_lo[k, u, i]
                    if periodic[i]:
                        c = c % counts[i]
                    lo[i] = c
                    ex[i] = ext[k, u, i]
                    idx[i] = 0
                while True:
                    q = 0
                    for i in range(last):
                        c = lo[i] + idx[i]
                        if c >= counts[i]:
                            c -= counts[i]
                        q += c * strides[i]
                    for a in range(ex[last]):
                        c = lo[last] + a
                        if c >= counts[last]:
                            c -= counts[last]
                        y = (q + c * strides[last]) * nu + u
                        if sweep == 0:
                            ptr[y + 1] += 1
                        else:
                            pred_x[fill[y]] = x
                            fill[y] += 1
                    if not advance(idx, ex, last - 1):
                        break
    return ptr, pred_x


@njit(cache=True, nogil=True, inline='always')
def _corner(x, k, u, counts, periodic, strides, cellco, off_lo):
    """Flat index of the lower corner of the box of pair ``(x, u)`` (class
    ``k``), wrapped into ``[0, count)`` in periodic dimensions."""
    q = 0
    for i in range(counts.shape[0]):
        c = cellco[x, i] + off_lo[k, u, i]
        if periodic[i]:
            c = c % counts[i]
        q += c * strides[i]
    return q


@njit(cache=True, nogil=True, inline='always')
def _bucket(x, k, u, counts, periodic, strides, cellco, off_lo, ext, emax, corner_ptr):
    """Count the pair ``(x, u)`` (class ``k``) into its corner's bucket
    (``corner_ptr`` shifted by one) and its extents into ``emax``; returns
    its box volume."""
    v = 1
    for i in range(counts.shape[0]):
        e = ext[k, u, i]
        v *= e
        if e > emax[i]:
            emax[i] = e
    corner_ptr[_corner(x, k, u, counts, periodic, strides, cellco, off_lo) + 1] += 1
    return v


@njit(cache=True, nogil=True)
def box_corners(counts, periodic, strides, cellco, cls_of, off_lo, ext, allowed, corner_ptr,
                corner_p):
    """The allowed pairs of a box system bucketed by the lower corner of
    their box (wrapped into ``[0, count)`` in periodic dimensions).

    Parameters
    ----------
    counts, periodic, strides : (d,) int64, uint8, int64
    cellco : (N, d) int32
    cls_of : (N,) int32
    off_lo, ext : (n_class, nu, d) int32
    allowed : (N * nu,) uint8
        Only these pairs are bucketed (their boxes stay in the domain).
    corner_ptr : (N + 1,) int64, zeros on entry, out
    corner_p : (M,) int64, out
        ``M`` is the number of allowed pairs.  The allowed pairs
        ``p = x * nu + u`` whose box has its lower corner at cell ``c`` are
        ``corner_p[corner_ptr[c]:corner_ptr[c + 1]]``, in increasing order.
        (The caller allocates both: numpy's large arrays come in huge pages,
        a tenth of the page faults on first touch.)

    Returns
    -------
    emax : (d,) int64
        The largest extent of an allowed pair's box per dimension (0 when no
        pair is allowed).
    volume : int
        The number of transitions of the allowed pairs (sum of their box
        volumes).
    """
    N = cellco.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    emax = np.zeros(d, dtype=np.int64)
    volume = 0
    for x in range(N):
        k = cls_of[x]
        for u in range(nu):
            if allowed[x * nu + u]:
                volume += _bucket(x, k, u, counts, periodic, strides, cellco, off_lo, ext, emax,
                                  corner_ptr)
    _fill_corners(counts, periodic, strides, cellco, cls_of, off_lo, allowed, corner_ptr,
                  corner_p)
    return emax, volume


@njit(cache=True, nogil=True, inline='always')
def _fill_corners(counts, periodic, strides, cellco, cls_of, off_lo, allowed, corner_ptr,
                  corner_p):
    """The second half of :func:`box_corners`: ``corner_ptr`` holds the
    bucket sizes shifted by one; prefix sums, then the fill with
    ``corner_ptr[c]`` as the cursor of bucket ``c`` (it ends at the start of
    bucket ``c + 1``), then the starts shifted back into place."""
    N = cellco.shape[0]
    nu = off_lo.shape[1]
    for t in range(1, corner_ptr.shape[0]):
        corner_ptr[t] += corner_ptr[t - 1]
    for x in range(N):
        k = cls_of[x]
        for u in range(nu):
            p = x * nu + u
            if allowed[p]:
                q = _corner(x, k, u, counts, periodic, strides, cellco, off_lo)
                corner_p[corner_ptr[q]] = p
                corner_ptr[q] += 1
    for t in range(corner_ptr.shape[0] - 1, 0, -1):
        corner_ptr[t] = corner_ptr[t - 1]
    corner_ptr[0] = 0


@njit(cache=True, nogil=True)
def box_available_corners(counts, periodic, strides, cellco, cls_of, off_lo, ext, valid, safe,
                          allowed, corner_ptr, corner_p):
    """:func:`box_available` and :func:`box_corners` in one pass over the
    pairs (a synthesis: the available pairs are the ones bucketed).

    Parameters
    ----------
    counts, periodic, strides, cellco, cls_of, off_lo, ext : as :func:`box_corners`
    valid : (n_class, nu) uint8
    safe : (N,) uint8
    allowed : (N * nu,) uint8, out
        As :func:`box_available` computes it.
    corner_ptr : (N + 1,) int64, zeros on entry, out
    corner_p : (N * nu,) int64, out
        Its first ``M`` entries as :func:`box_corners` fills them.

    Returns
    -------
    emax, volume : as :func:`box_corners`
    M : int
        The number of allowed pairs.
    transitions : int
        The number of transitions of every pair that does not fail (safe
        cell or not): where every cell is its own class, what
        :func:`symctl.kernels.boxes.count_transitions` counts.
    """
    N = cellco.shape[0]
    nu = off_lo.shape[1]
    d = counts.shape[0]
    emax = np.zeros(d, dtype=np.int64)
    j = np.empty(d, dtype=np.int64)
    volume = 0
    transitions = 0
    M = 0
    for x in range(N):
        k = cls_of[x]
        for i in range(d):
            j[i] = cellco[x, i]
        for u in range(nu):
            p = x * nu + u
            if not valid[k, u] or box_fails(j, off_lo[k, u], ext[k, u], counts, periodic):
                allowed[p] = 0
                continue
            if not safe[x]:
                allowed[p] = 0
                v = 1
                for i in range(d):
                    v *= ext[k, u, i]
                transitions += v
                continue
            allowed[p] = 1
            M += 1
            v = _bucket(x, k, u, counts, periodic, strides, cellco, off_lo, ext, emax, corner_ptr)
            volume += v
            transitions += v
    _fill_corners(counts, periodic, strides, cellco, cls_of, off_lo, allowed, corner_ptr,
                  corner_p)
    return emax, volume, M, transitions


@njit(cache=True, nogil=True, inline='always')
def _queue(nu, allowed, seeds, win):
    """The worklist's start: per cell the number of allowed inputs, the
    queue holding the seeds (once each), and the mark of cells queued or
    already losing (final: never queued again)."""
    N = win.shape[0]
    cnt = np.zeros(N, dtype=np.int32)
    for x in range(N):
        c = 0
        for u in range(nu):
            c += allowed[x * nu + u]
        cnt[x] = c
    queue = np.empty(N, dtype=np.int64)
    added = np.zeros(N, dtype=np.uint8)
    tail = 0
    for i in range(seeds.shape[0]):
        y = seeds[i]
        if not added[y]:
            added[y] = 1
            queue[tail] = y
            tail += 1
    for x in range(N):
        if not win[x]:
            added[x] = 1
    return cnt, queue, added, tail


@njit(cache=True, nogil=True, inline='always')
def _remove(queue, head, win, allowed, nu, prog):
    """Take the next queued cell out of the winning set with all its pairs;
    returns it and the new head."""
    y = queue[head]
    head += 1
    win[y] = 0
    for u in range(nu):
        allowed[y * nu + u] = 0
    if (head & 1023) == 0:
        prog[0] = head
    return y, head


@njit(cache=True, nogil=True, inline='always')
def _drop(p, x, allowed, cnt, added, queue, tail):
    """Disallow the allowed pair ``p`` of cell ``x`` (a successor left the
    winning set); queue ``x`` when it was its last pair.  Returns the new
    tail."""
    allowed[p] = 0
    cnt[x] -= 1
    if cnt[x] == 0 and not added[x]:
        added[x] = 1
        queue[tail] = x
        tail += 1
    return tail


@njit(cache=True, nogil=True)
def invariance_corners(corner_ptr, corner_p, emax, counts, periodic, strides, cellco, cls_of,
                       ext, allowed, seeds, win, prog):
    """:func:`invariance` over the corner buckets of :func:`box_corners`
    (built for a superset of ``allowed``): the same fixpoint, the same
    contract for ``allowed``, ``seeds``, ``win`` and ``prog``.  The pairs
    ``(x, u)`` whose box holds ``y`` are those in the buckets of the corners
    ``y - a`` (wrapped in periodic dimensions, inside the grid in the
    others) for ``0 <= a < emax`` with ``a < ext(x, u)`` in every dimension.

    Parameters
    ----------
    corner_ptr, corner_p, emax : as filled and returned by :func:`box_corners`
    counts, periodic, strides : (d,) int64, uint8, int64
    cellco : (N, d) int32
    cls_of : (N,) int32
    ext : (n_class, nu, d) int32

    Returns
    -------
    int : number of cells removed from ``win`` (seeds included).
    """
    nu = ext.shape[1]
    d = counts.shape[0]
    span = np.empty(d, dtype=np.int64)  # the window's extent per dimension
    empty = False
    for i in range(d):
        span[i] = min(emax[i], counts[i])
        if span[i] == 0:
            empty = True
    a = np.zeros(d, dtype=np.int64)
    cnt, queue, added, tail = _queue(nu, allowed, seeds, win)
    head = 0
    while head < tail:
        y, head = _remove(queue, head, win, allowed, nu, prog)
        if (head & 1023) == 0 and prog.shape[0] > 1 and prog[1] != 0:
            break  # the caller was interrupted (symctl.background)
        if empty:
            continue
        for i in range(d):
            a[i] = 0
        while True:
            q = 0
            inside = True
            for i in range(d):
                c = cellco[y, i] - a[i]
                if c < 0:
                    if periodic[i]:
                        c += counts[i]
                    else:
                        inside = False
                        break
                q += c * strides[i]
            if inside:
                for t in range(corner_ptr[q], corner_ptr[q + 1]):
                    p = corner_p[t]
                    if allowed[p] == 0:
                        continue
                    x = p // nu
                    u = p - x * nu
                    k = cls_of[x]
                    holds = True
                    for i in range(d):
                        if a[i] >= ext[k, u, i]:
                            holds = False
                            break
                    if holds:
                        tail = _drop(p, x, allowed, cnt, added, queue, tail)
            if not advance(a, span, d - 1):
                break
    prog[0] = head
    return tail


@njit(cache=True, nogil=True)
def invariance_csr(pred_ptr, pred_x, nu, allowed, seeds, win, prog):
    """:func:`invariance` over explicit predecessor lists (those of
    :func:`box_predecessors`, or a finite system's): the same fixpoint, the
    same contract for ``allowed``, ``seeds``, ``win`` and ``prog``.

    Returns
    -------
    int : number of cells removed from ``win`` (seeds included).
    """
    cnt, queue, added, tail = _queue(nu, allowed, seeds, win)
    head = 0
    while head < tail:
        y, head = _remove(queue, head, win, allowed, nu, prog)
        if (head & 1023) == 0 and prog.shape[0] > 1 and prog[1] != 0:
            break  # the caller was interrupted (symctl.background)
        for u in range(nu):
            q = y * nu + u
            for t in range(pred_ptr[q], pred_ptr[q + 1]):
                x = pred_x[t]
                p = x * nu + u
                if allowed[p]:
                    tail = _drop(p, x, allowed, cnt, added, queue, tail)
    prog[0] = head
    return tail


@njit(cache=True, nogil=True)
def invariance(S, allowed, seeds, win, prog):
    """Shrink a permissive controller to the greatest fixpoint

        W = nu Z. { x : exists u, allowed(x, u) and F(x, u) ⊆ Z }
        allowed(x, u) := allowed(x, u) and F(x, u) ⊆ W

    (SCOTS's ``solve_invariance_game``, with implicit predecessors).  On
    entry ``allowed`` must already be closed except around ``seeds``: every
    pair with a successor outside ``{x : win[x]}`` has a successor among the
    seeds, or is already 0.  A cell whose allowed inputs run out leaves
    ``win`` and its predecessors' pairs are disallowed in turn, breadth
    first.

    Parameters
    ----------
    S : system tuple
    allowed : (N * nu,) uint8, in/out
    seeds : (M,) int64
        Cells that are not winning (any order; duplicates allowed): for a full
        synthesis every unsafe cell and every cell without an available input;
        for an insertion the newly forbidden cells.
    win : (N,) uint8, in/out
        1 for the cells still winning; the seeds are set to 0.
    prog : (1,) or (2,) int64
        Cells removed so far (the kernel releases the GIL); a non-zero
        ``prog[1]`` stops the kernel (the caller was interrupted: the sets
        are then incomplete).

    Returns
    -------
    int : number of cells removed from ``win`` (seeds included).
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    cnt, queue, added, tail = _queue(nu, allowed, seeds, win)
    head = 0
    while head < tail:
        y, head = _remove(queue, head, win, allowed, nu, prog)
        if (head & 1023) == 0 and prog.shape[0] > 1 and prog[1] != 0:
            break  # the caller was interrupted (symctl.background)
        for u in range(nu):
            m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask,
                           off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x,
                           cellco, y, u, buf, j, lo, ex, sc)
            for t in range(m):
                x = buf[t]
                p = x * nu + u
                if allowed[p]:
                    tail = _drop(p, x, allowed, cnt, added, queue, tail)
    prog[0] = head
    return tail
