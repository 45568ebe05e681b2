"""The safety (invariance) game: the greatest fixpoint of the controllable
predecessor inside a safe set, with every input that keeps the loop in it."""

from __future__ import annotations

import numpy as np
from numba import njit

from .boxes import BOX, box_fails, decode, pred_cells, workspace


@njit(cache=True, nogil=True)
def available_pairs(S, safe, allowed):
    """``allowed[x * nu + u] = 1`` for every safe cell ``x`` and every input
    ``u`` whose pair is available (its successor box stays in the domain, or
    its successor list is not empty), else 0.

    Parameters
    ----------
    S : system tuple (see :mod:`symctl.kernels.boxes`)
    safe : (N,) uint8
    allowed : (N * nu,) uint8, out
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    j = np.empty(max(counts.shape[0], 1), dtype=np.int64)
    for x in range(N):
        if kind == BOX:
            decode(x, cellco, j)
            k = cls_of[x]
        for u in range(nu):
            p = x * nu + u
            a = 0
            if safe[x]:
                if kind == BOX:
                    if valid[k, u] and not box_fails(j, off_lo[k, u], ext[k, u], counts,
                                                     periodic):
                        a = 1
                elif succ_ptr[p + 1] > succ_ptr[p]:
                    a = 1
            allowed[p] = a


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
    prog : (1,) int64
        Cells removed so far (the kernel releases the GIL).

    Returns
    -------
    int : number of cells removed from ``win`` (seeds included).
    """
    (kind, nu, N, counts, periodic, strides, cls_of, cls_coords, dep_mask, off_lo, ext,
     valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, ccls_of, cost2d, succ_ptr, succ, pred_ptr,
     pred_x, cost1d, maxsucc, maxpred, cellco) = S
    buf, j, lo, ex, sc = workspace(S)
    cnt = np.zeros(N, dtype=np.int32)
    for x in range(N):
        c = 0
        for u in range(nu):
            c += allowed[x * nu + u]
        cnt[x] = c
    queue = np.empty(N, dtype=np.int64)
    added = np.zeros(N, dtype=np.uint8)
    head = 0
    tail = 0
    for i in range(seeds.shape[0]):
        y = seeds[i]
        if not added[y]:
            added[y] = 1
            queue[tail] = y
            tail += 1
    # cells already losing are final: never queued again
    for x in range(N):
        if not win[x]:
            added[x] = 1
    while head < tail:
        y = queue[head]
        head += 1
        win[y] = 0
        for u in range(nu):
            allowed[y * nu + u] = 0
        if (head & 1023) == 0:
            prog[0] = head
        for u in range(nu):
            m = pred_cells(kind, nu, counts, periodic, strides, cls_of, cls_coords, dep_mask,
                           off_lo, ext, inv_ptr, inv_k, dptr, delta, ylo, yhi, pred_ptr, pred_x,
                           cellco, y, u, buf, j, lo, ex, sc)
            for t in range(m):
                x = buf[t]
                p = x * nu + u
                if allowed[p]:
                    allowed[p] = 0
                    cnt[x] -= 1
                    if cnt[x] == 0 and not added[x]:
                        added[x] = 1
                        queue[tail] = x
                        tail += 1
    prog[0] = head
    return tail
