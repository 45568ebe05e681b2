"""Safety games (``objective: safety``) solved in blocks.

The safety operator ``S(W) = {x in Safe : exists u valid, F(x, u) ⊆ W}`` is
monotone; its greatest fixpoint ``W*`` is the in-process winning set
(:func:`symctl.safety.solve_safety`).  Each block holds its window (block
cells and halo, :func:`symctl.blocks._box_geometry` /
:func:`symctl.blocks._csr_window`) with the halo's membership held fixed:
halo cells start alive where safe (not obstacle) and are only ever removed
by messages from their owner.  A round runs the in-process kernel to the
window's local fixpoint, seeded with the halo cells removed since the last
round, and sends the block cells it removed that lie in other blocks'
windows.  On a grid the window is a box system of its own
(:class:`symctl.solver.BoxArrays` over the window's indices, only the
block's pairs available), and :mod:`symctl.safety` chooses the predecessor
enumeration as in-process (explicit lists where every cell is its own
class, the factored index otherwise); a finite system's block uses its
local predecessor lists (:func:`symctl.kernels.safety.invariance_csr`).  The rounds end when no block
sends a cell.

The sets only shrink and always contain ``W*`` (by induction: a cell of
``W*`` keeps an input whose successors are all in ``W*``, hence alive), and
after a round without messages every block is at a local fixpoint whose halo
agrees with the owners: the union is a fixpoint of ``S`` containing ``W*``,
hence ``W*``.  The permissive sets ``allowed(x, u) = valid(x, u) and F(x, u)
⊆ W*`` are what the kernel leaves on the block's pairs (a pair is dropped
as soon as one successor is removed), with the final halo membership.
``docs/distributed.md`` states the argument.

The round loop takes the executors of :mod:`symctl.blocks`
(:class:`~symctl.blocks.LocalExecutor`, a ``dask.distributed.Client``).
"""

from __future__ import annotations

import time

import numpy as np

from .blocks import (RoundReport, Window, _csr_window, _spec, block_transitions, own_count,
                     own_range, send_pairs, start_blocks)
from .sets import region_mask

_I32 = np.zeros(0, dtype=np.int32)
_I64 = np.zeros(0, dtype=np.int64)


class SafetyBlock:
    """One block of a safety game (lives on a worker, kept from round to
    round; the round tasks update it in place and return it).

    Attributes
    ----------
    window : Window
    cells : ndarray (M,) int64
        The window indices of the block's own cells.
    arr : BoxArrays or None
        A grid block's window as a box system (the block's classes; the
        predecessor enumeration is cached on it).
    preds : (ndarray (Nw * nu + 1,) int64, ndarray (T,) int32)
        A finite block's predecessor lists over the window (block states only).
    allowed : ndarray (Nw * nu,) uint8
        The block's pairs still allowed (0 on halo cells).
    win : ndarray (Nw,) uint8
        The window's membership (halo: as the owners last told).
    told : ndarray (Nw,) bool
        What the other blocks hold of the block's cells (to send removals once).
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)
        self.rounds = 0
        self.outs = {}
        self.rinfo = {}
        self.sendto = {}
        self.seconds = 0.0
        self.removed = 0
        self.received_cells = 0
        self.received_bytes = 0

    def __sizeof__(self):
        tot = sum(v.nbytes for v in self.__dict__.values() if isinstance(v, np.ndarray))
        if self.arr is not None:
            tot += sum(v.nbytes for v in vars(self.arr).values() if isinstance(v, np.ndarray))
            for t in (self.arr._system, getattr(self.arr, "_safety_preds", None)):
                tot += sum(a.nbytes for a in _arrays(t))
        else:
            tot += sum(a.nbytes for a in self.preds)
        return int(tot) + 1024


def _arrays(t):
    """The numpy arrays in a nested tuple."""
    if isinstance(t, np.ndarray):
        yield t
    elif isinstance(t, tuple):
        for v in t:
            yield from _arrays(v)


def _box_safety_block(spec, plan, b):
    from . import safety as SF
    from .blocks import _box_geometry

    g = _box_geometry(spec, plan, b)
    d, wn, wper, perm, istr = g.d, g.wn, g.wper, g.perm, g.istr
    nu = int(g.nu)
    safe_raw = g.internal(region_mask(g.grid, spec.safe, True, margin=g.z, index=g.wg))
    safe = safe_raw & ~g.obs
    # window indices per cell, in the internal order of the window (row-major
    # over the dimensions in the order perm), and the local class of each
    # cell (the window's sub-grid of the dimensions the dynamics read)
    from .abstraction import subgrid_coords
    from .solver import grid_index

    pwn = np.asarray(wn)[list(perm)]
    cellco = subgrid_coords(pwn, range(d), np.int32)[:, np.argsort(perm)]
    cls_of = grid_index(pwn, np.asarray(g.cstr)[list(perm)])
    inblock = g.inblock
    # the window as a box system of its own (its indices, its classes: the
    # block's classes filled, the others invalid), for the in-process
    # safety code: the available pairs and the predecessor enumeration it
    # chooses (explicit lists, or the factored index)
    from .solver import BoxArrays

    warr = BoxArrays(counts=wn.astype(np.int64), periodic=wper.astype(np.uint8),
                     strides=istr.astype(np.int64), _cls_of=cls_of, cls_coords=g.cls_coords,
                     dep_mask=g.dep_mask.astype(np.uint8), off_lo=g.l_off, ext=g.l_ext,
                     valid=g.l_valid, cost_stride=np.zeros(len(wn), dtype=np.int64),
                     cost=np.ones((1, nu)), _cellco=cellco)
    allowed = SF._available(warr, (safe & inblock).astype(np.uint8))
    win_ = Window("ode", tuple(int(v) for v in g.wlo), tuple(int(v) for v in wn),
                  tuple(int(v) for v in wper), tuple(int(v) for v in g.blo),
                  tuple(int(v) for v in g.bhi), tuple(int(v) for v in g.lo),
                  tuple(int(v) for v in g.hi), tuple(int(v) for v in istr))
    classes = {"gcoords": g.gcoords, "off_lo": g.off, "ext": g.ext, "valid": g.valid,
               "ccoords": g.ccoords, "cost": g.cost, "any_valid": bool(g.valid.any()),
               "dep_mask": g.dep_mask.astype(bool), "cost_mask": g.cmask, "radius": g.radius,
               "transitions": block_transitions(g.off, g.ext, g.valid, g.gcoords, g.lo, g.hi,
                                                g.counts, g.per, g.dep_mask)}
    return dict(window=win_, kind="ode", nu=nu, cells=np.flatnonzero(inblock), arr=warr,
                allowed=allowed, safe=safe, safe_raw=safe_raw, obstacle=g.obs,
                senders=tuple(g.senders), classes=classes, perm=[int(i) for i in perm],
                n_cells=int(np.prod(g.hi - g.lo)))


def _csr_safety_block(spec, plan, b):
    lo, hi, Mb, gids, lptr, lsucc, pred_ptr, pred_x, senders, _, _ = _csr_window(spec, plan, b)
    nu = spec.n_inputs
    Nw = gids.shape[0]
    safe_raw = np.asarray(spec.safe, bool)[gids]
    obs = np.asarray(spec.obstacles, bool)[gids]
    safe = safe_raw & ~obs
    allowed = np.zeros(Nw * nu, dtype=np.uint8)
    lens = np.diff(lptr).reshape(Mb, nu)
    allowed[:Mb * nu] = ((lens > 0) & safe[:Mb, None]).reshape(-1)
    return dict(window=Window("finite", lo=(lo,), hi=(hi,), gids=gids), kind="finite", nu=nu,
                cells=np.arange(Mb, dtype=np.int64),
                arr=None, preds=(pred_ptr, pred_x.astype(np.int32)), allowed=allowed, safe=safe,
                safe_raw=safe_raw, obstacle=obs, senders=tuple(senders),
                classes={"transitions": int(lptr[-1]), "any_valid": True}, perm=None,
                n_cells=Mb)


# ------------------------------------------------ task functions (picklable)
def start_block(spec_text, plan, b):
    """Build block ``b`` of a safety game: its window, the available pairs
    of its cells and their predecessor lists."""
    t0 = time.perf_counter()
    spec = _spec(spec_text)
    kw = (_box_safety_block if plan.kind == "ode" else _csr_safety_block)(spec, plan, b)
    st = SafetyBlock(b=b, plan=plan, **kw)
    inb = np.zeros(st.safe.shape[0], dtype=bool)
    inb[st.cells] = True
    # block cells: alive while they have an allowed pair; halo: while safe
    st.win = np.where(inb, st.allowed.reshape(-1, st.nu).any(axis=1), st.safe).astype(np.uint8)
    st.told = st.safe.copy()  # what the neighbours start with
    st.start_seconds = time.perf_counter() - t0
    return st


def start_info(st):
    """What the driver needs of a block after its start (small)."""
    return {"b": st.b, "window": st.window, "cells": st.n_cells,
            "window_cells": int(st.win.shape[0]), "any_valid": st.classes["any_valid"],
            "transitions": st.classes["transitions"], "radius": st.classes.get("radius"),
            "senders": st.senders, "bytes": st.__sizeof__(), "seconds": st.start_seconds}


def step_block(st, r, windows, *msgs):
    """Round ``r`` of block ``st``: remove the halo cells its owners removed
    (the messages of round ``r - 1``, :func:`outbox`), shrink the window to
    its local fixpoint, keep the removed cells to send.  ``windows``: every
    block's window, in round 1.  Returns ``st`` (updated in place)."""
    if r in st.outs:  # (a task that runs again after a lost result finds it done)
        return st
    from .kernels.compiled import get

    K = get("safety")

    t0 = time.perf_counter()
    if r == 1:
        for n, own, theirs in send_pairs(st.plan, st.window, st.b, windows, st.perm):
            if own.shape[0]:
                st.sendto[n] = (own, theirs)
        seeds = np.flatnonzero(st.win == 0).astype(np.int64)
    else:
        parts = [m for m in msgs if m.shape[0]]
        for m in msgs:
            st.received_cells += int(m.shape[0])
            st.received_bytes += int(m.nbytes) + 16
        seeds = np.concatenate(parts).astype(np.int64) if parts else _I64
    prog = np.zeros(1, dtype=np.int64)
    work = 0
    if seeds.shape[0]:
        if st.arr is not None:  # the in-process choice of predecessor enumeration
            from . import safety as SF

            run = SF._kernel(st.arr, st.allowed)
            work = int(run(st.allowed, seeds, st.win, prog))
        else:
            ptr, px = st.preds
            work = int(K.invariance_csr(ptr, px, st.nu, st.allowed, seeds, st.win, prog))
    outs = {}
    sent = 0
    for n, (own, theirs) in st.sendto.items():
        gone = st.told[own] & (st.win[own] == 0)
        outs[n] = theirs[gone].astype(np.int32)
        sent += int(gone.sum())
    for own, _ in st.sendto.values():
        st.told[own] = st.win[own].astype(bool)
    st.outs[r] = outs
    st.rounds += 1
    dt = time.perf_counter() - t0
    st.seconds += dt
    st.removed += work
    st.rinfo[r] = {"b": st.b, "round": r, "sent": sent, "work": work, "seconds": dt,
                   "received": int(seeds.shape[0]) if r > 1 else 0,
                   "rx_bytes": st.received_bytes, "rx_cells": st.received_cells,
                   "total_seconds": st.seconds}
    return st


def outbox(st, r, n):
    """The cells of ``n``'s window that block ``st`` removed in round ``r``:
    (K,) int32 window indices of ``n``."""
    return st.outs[r].get(n, _I32)


def round_info(st, r):
    """The statistics of round ``r`` of block ``st`` (small)."""
    return st.rinfo[r]


def block_piece(st, a, z):
    """The block's results on the global cells ``a <= id < z``: (positions
    relative to ``a`` (int32), allowed (K, nu) bool, safe (K,) bool,
    obstacle (K,) bool); work in proportion to the block's cells there
    (:func:`symctl.blocks.own_range`)."""
    K = own_count(st.window, st.plan, a, z)
    pos = np.empty(K, dtype=np.int32)
    allowed = np.empty((K, st.nu), dtype=bool)
    safe = np.empty(K, dtype=bool)
    obs = np.empty(K, dtype=bool)
    al = st.allowed.reshape(-1, st.nu)
    for k, p, cells in own_range(st.window, st.plan, a, z):
        s = slice(k, k + p.shape[0])
        pos[s] = p
        allowed[s] = al[cells]
        safe[s] = st.safe_raw[cells]
        obs[s] = st.obstacle[cells]
    return pos, allowed, safe, obs


# ------------------------------------------------------------------ the loop
def run_rounds(spec_text, plan, ex, progress=None, submit_kw=None):
    """Solve the safety game of ``plan``'s blocks round by round until no
    block removes a cell that another block's window holds.

    Parameters and returns as :func:`symctl.blocks.run_rounds` (no
    schedule: every round runs each block to its local fixpoint).
    """
    B = plan.n_blocks
    sub, sts, infos, t_start, windows, bcells, senders, receivers = start_blocks(
        spec_text, plan, ex, submit_kw, start_block, start_info)
    t0 = time.perf_counter() - t_start  # (when the block starts were submitted)
    outs = {}
    per_round = []
    r = 0
    while True:
        r += 1
        for n in range(B):
            msgs = [outs[(c, n)] for c in senders[n]] if r > 1 else []
            sts[n] = sub(step_block, "step", n, sts[n], r, windows if r == 1 else None, *msgs)
        outs = {(b, n): sub(outbox, "outbox", b, sts[b], r, n)
                for b in range(B) for n in receivers[b]}
        got = ex.gather([sub(round_info, "info", b, sts[b], r) for b in range(B)])
        sent = sum(g["sent"] for g in got)
        per_round.append({"round": r, "work": [g["work"] for g in got], "sent": sent,
                          "seconds": [round(g["seconds"], 4) for g in got]})
        if progress:
            progress(r, sent)
        if not sent:
            break
    rep = RoundReport(
        blocks=B, cut=plan.describe(), transitions=int(sum(i["transitions"] for i in infos)),
        rounds=r, boundary_cells=bcells,
        bytes_exchanged=int(sum(g["rx_bytes"] for g in got)),
        cells_exchanged=int(sum(g["rx_cells"] for g in got)),
        window_cells=int(sum(i["window_cells"] for i in infos)),
        cells=int(sum(i["cells"] for i in infos)),
        work={"total": int(sum(sum(p["work"]) for p in per_round)),
              "removed_cells": int(sum(sum(p["work"]) for p in per_round)),
              "block_seconds": [round(float(g["total_seconds"]), 3) for g in got],
              "start_seconds": round(t_start, 3),
              "rounds_seconds": round(time.perf_counter() - t0 - t_start, 3)},
        per_round=per_round, waits=[[] for _ in range(B)])
    return sts, infos, rep


def gather_controller(plan, sts, ex):
    """The whole permissive controller, assembled on the caller (tests):
    (allowed (N, nu) bool, safe (N,) bool, obstacle (N,) bool)."""
    N = int(np.prod(plan.counts))
    parts = ex.gather([ex.submit(block_piece, s, 0, N) for s in sts])
    nu = parts[0][1].shape[1]
    allowed = np.zeros((N, nu), dtype=bool)
    safe = np.zeros(N, dtype=bool)
    obs = np.zeros(N, dtype=bool)
    for pos, al, sf, ob in parts:
        allowed[pos], safe[pos], obs[pos] = al, sf, ob
    return allowed, safe, obs
