"""Obstacle insertion into an operating controller (Section III of the paper).

Two modes, both local to the neighbourhood of the new obstacle:

``stopgap``
    Algorithm 1 (restated in ``shared/notes/algorithm-1.md``;
    :func:`symctl.kernels.insertion.stopgap_wave`): every cell whose *current* input may
    reach a newly forbidden cell takes another input whose successors are all
    valid, or loses its symbol and is forbidden in turn.  Guarantee: no cell
    with a symbol can reach a forbidden cell (Theorem III.1).  The cells that
    keep a symbol are the maximal controlled-invariant subset of the old
    winning domain minus the obstacle.  The values of the cells that keep a
    symbol stay the old ones, a lower bound of the new optimum; on request
    (``evaluate``) they are re-evaluated as the worst-case cost of the patched
    closed loop on the cells whose loop changed (``inf`` where it may cycle
    without reaching the target, although it stays safe).

``optimal``
    The exact repair.  Obstacles only grow, so the new optimum is ``>=`` the
    old values; a cell keeps its old value exactly when some input attains it
    through cells that keep theirs (:func:`symctl.kernels.insertion.affected_region`
    decides this in increasing order of value, starting from the
    predecessors of the obstacle).  Re-solving the min-max problem on the
    affected cells alone, with the other values as boundary, gives exactly the
    result of a full re-synthesis.  The affected cells are a subset of those
    whose old closed loop can reach the obstacle (the region the note in
    ``algorithm-1.md`` proposes), often a much smaller one where inputs tie.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .background import progress_array, run_kernel
from .errors import ArtifactError, InputError
from .solver import NO_INPUT, TARGET, BoxArrays, Policy, solve
from .threads import kernel_threads, map_slices

# The kernel modules (symctl.kernels.*, symctl.rowsets) import numba: they are
# imported where they run, so that a small stopgap insertion, which runs on
# numpy alone (:func:`_numpy_wave`), never loads numba.

_I32 = np.zeros(0, dtype=np.int32)
_I64 = np.zeros(0, dtype=np.int64)
_NO_REACH = (_I64, _I64, np.zeros((0, 0), dtype=np.uint64))

MODES = ("stopgap", "optimal")


#: The optimal mode re-solves from scratch when more than this fraction of the
#: grid is affected and the grid has at least :data:`FULL_RESOLVE_PAIRS`
#: pairs: a local repair (the generic kernel: it pays a scan per pair to
#: start its counters, and enumerates predecessors cell by cell) costs about
#: 17 times what the box solver spends per cell of a large grid (measured on
#: the bench's point mass and on the reduced vehicle alike); on small grids
#: the whole solve's fixed costs (its tables, the input rule) make the
#: repair the faster one up to a larger share.
FULL_RESOLVE_FRACTION = 0.08
FULL_RESOLVE_PAIRS = 1 << 22

#: Force one way of running Alg. 1 on grids: ``"numpy"`` (summed-area-table
#: waves on numpy alone), ``"pred"`` (enumerate the predecessors of each wave),
#: ``"table"`` (summed-area-table queries per wave, a kernel) or ``"rows"``
#: (the bit-row fixpoint of :mod:`symctl.rowsets`); None chooses by cost.  For tests: every way reaches the same controller.
ENGINE = None

#: The bit-row fixpoint takes over when a wave would enumerate more than this
#: many (cell, input, predecessor) triples per grid cell (its fixed cost is a
#: pass over the grid to build the rows; a triple costs a few ns).
ROWS_FROM = 16.0

#: A wave of Alg. 1 on a grid runs on numpy alone (:func:`_numpy_wave`) while
#: it costs at most this many summed-area-table lookups (cells of its window,
#: candidate cells x 2^d, then cells to re-examine x inputs x 2^d): a few
#: milliseconds, against about half a second for a fresh process to import
#: numba and load the first compiled kernel.
NUMPY_UP_TO = 4_000_000

#: A table-driven wave replaces predecessor enumeration when the triples
#: exceed this many per cell of the wave's window.
TABLE_FROM = 40.0


@dataclass
class InsertionReport:
    """What an insertion changed.

    Attributes
    ----------
    mode : str
    obstacle_cells : int
        Cells of the new obstacle that were not forbidden before.
    newly_forbidden : int
        Cells that are forbidden now and were not before: the obstacle's
        cells plus those declared forbidden by the algorithm (stopgap) or
        left unsolvable by the repair (optimal).
    switched : int
        Cells that keep a symbol but changed their input.
    lost_symbol : int
        Cells (targets included) that had a symbol or were targets and have
        none now.
    affected : int
        Stopgap: cells whose input changed (with ``evaluate``: the region
        whose closed-loop values were re-evaluated); optimal: the re-solved
        region, or, after a full re-solve (``full_resolve``), the cells
        whose optimal value grew (``H`` aside).
    waves : int
        Waves of Alg. 1 run cell by cell (predecessor enumeration or
        summed-area-table queries).
    table_waves : int
        Of those, the waves run as summed-area-table queries (numpy waves
        included).
    row_rounds : int
        Rounds of the bit-row fixpoint that finished the insertion (0 when it
        did not run).
    full_resolve : bool
        The optimal mode re-solved everything: the file was not optimal any
        more after a stopgap insertion, or the affected region was more than
        :data:`FULL_RESOLVE_FRACTION` of a grid of at least
        :data:`FULL_RESOLVE_PAIRS` pairs.
    pairs_removed : int
        Safety controllers: the (cell, input) pairs no longer allowed.
    seconds : dict
    """

    mode: str
    obstacle_cells: int = 0
    newly_forbidden: int = 0
    switched: int = 0
    lost_symbol: int = 0
    affected: int = 0
    waves: int = 0
    table_waves: int = 0
    row_rounds: int = 0
    full_resolve: bool = False
    pairs_removed: int = 0
    seconds: dict = field(default_factory=dict)

    def as_dict(self):
        d = dict(self.__dict__)
        d["seconds"] = {k: round(v, 6) for k, v in self.seconds.items()}
        return d


def system_arrays(art):
    """Kernel arrays of an artifact (built on first use, cached on it)."""
    arr = getattr(art, "_arrays", None)
    if arr is None:
        arr = BoxArrays.from_abstraction(art.abstraction) if art.kind == "ode" else art.system
        art._arrays = arr
    return arr


def obstacle_cells(art, boxes=(), states=()):
    """Cells of a new obstacle: ``boxes`` (outer approximation on the grid)
    for an ODE artifact, or ``states`` (indices or names) for a finite one.

    Returns
    -------
    ndarray (N,), bool

    Raises
    ------
    InputError
        A box of the wrong dimension, an empty box, a box that misses the
        domain, an unknown state.
    """
    N = art.n_cells
    mask = np.zeros(N, dtype=bool)
    if art.kind == "ode":
        if states:
            raise InputError("--state is for finite systems; this controller is a grid: use --box")
        g = art.grid
        for i, b in enumerate(boxes):
            bounds = b.bounds if hasattr(b, "bounds") else tuple(b)
            if len(bounds) != g.ndim:
                raise InputError(f"box {i + 1} has {len(bounds)} dimensions, the grid has "
                                 f"{g.ndim} ({', '.join(art.state_names)})")
            for d, (lo, hi) in enumerate(bounds):
                if not lo <= hi:
                    raise InputError(f"box {i + 1}: {art.state_names[d]}: lower bound {lo:g} > "
                                     f"upper bound {hi:g}")
            if not g.box_inside_domain(bounds):
                dom = ", ".join(f"{n} [{a:g}, {c:g}]" for n, a, c in
                                zip(art.state_names, g.lower, g.upper))
                raise InputError(f"box {i + 1} lies outside the domain ({dom})")
            # grown by the measurement error, as the spec's obstacles
            mask |= g.box_mask(bounds, inner=False, margin=art.abstraction.measurement_error)
    else:
        if boxes:
            raise InputError("boxes (--box, --boxes) are for grid controllers; this one is a "
                             "finite system: use --state")
        names = list(art.state_names)
        for s in states:
            key = str(s)
            if key in names:
                mask[names.index(key)] = True
            elif key.lstrip("-").isdigit() and 0 <= int(key) < N and not any(
                    n.lstrip("-").isdigit() for n in names):
                mask[int(key)] = True
            else:
                raise InputError(f"unknown state {s!r}; states: {', '.join(names[:20])}"
                                 + (" ..." if N > 20 else ""))
    return mask


def summed_area_table(mask, counts):
    """Summed-area table of a cell mask: flat int32 array of the padded shape
    ``counts + 1`` and its row-major strides, for :func:`kernels.insertion.sat_count`."""
    d = len(counts)
    a = np.pad(mask.reshape(tuple(int(c) for c in counts)).astype(np.int32), [(1, 0)] * d)
    for ax in range(d):
        np.cumsum(a, axis=ax, out=a)
    shape = np.array(a.shape, dtype=np.int64)
    sst = np.ones(d, dtype=np.int64)
    for i in range(d - 2, -1, -1):
        sst[i] = sst[i + 1] * shape[i + 1]
    return a.reshape(-1), sst


def _window_any(m, axis, A, B, periodic):
    """``out[y] = any(m[y + t] for t in A..B)`` along ``axis`` (wrapped when
    periodic, zero outside otherwise)."""
    n = m.shape[axis]
    if periodic and B - A + 1 >= n:
        return np.broadcast_to(m.any(axis=axis, keepdims=True), m.shape).copy()
    p = int(max(abs(A), abs(B)))
    pad = [(0, 0)] * m.ndim
    pad[axis] = (p, p)
    mp = np.pad(m.astype(np.int32), pad, mode="wrap" if periodic else "constant")
    c = np.cumsum(mp, axis=axis)
    zshape = list(c.shape)
    zshape[axis] = 1
    c = np.concatenate([np.zeros(zshape, dtype=c.dtype), c], axis=axis)
    y = np.arange(n)
    return (np.take(c, y + p + B + 1, axis=axis) - np.take(c, y + p + A, axis=axis)) > 0


def _reach(ab):
    """Per dimension, the offsets ``[A, B]`` (in cells) that any successor box
    spans relative to its cell: (d,), (d,) int64."""
    A = ab.off_lo.min(axis=(0, 1)).astype(np.int64)
    B = (ab.off_lo.astype(np.int64) + ab.ext - 1).max(axis=(0, 1))
    return A, B


def _window(grid, coords, reach):
    """Index window around cells ``coords`` (M, d): ``reach`` cells more on
    each side in non-periodic dims, the whole range in periodic ones."""
    n = grid.counts.astype(np.int64)
    lo = np.where(grid.periodic, 0, np.maximum(coords.min(axis=0) - reach, 0))
    hi = np.where(grid.periodic, n - 1, np.minimum(coords.max(axis=0) + reach, n - 1))
    return lo, hi - lo + 1


def _warm_rows():
    """Call the bit-row kernels once on a tiny grid (loads them from the JIT
    cache)."""
    from . import rowsets as R

    i64 = np.zeros(1, dtype=np.int64)
    counts, per = np.array([4], np.int64), np.zeros(1, np.uint8)
    inp, forbidden = np.zeros(4, np.int32), np.zeros(4, np.uint8)
    V = np.zeros((1, 1), np.uint64)
    T, wit = V.copy(), np.zeros((1, ROW_WITNESSES), np.int32)
    off_lo, ext, valid = np.zeros((1, 1, 1), np.int32), np.ones((1, 1, 1), np.int32), \
        np.ones((1, 1), np.uint8)
    R.rows_from_cells(inp, forbidden, 4, 1, V, T, wit)
    changed = R.rows_of_cells(np.zeros(1, np.int64), 4, 1, 1)
    todo = np.flatnonzero(R.rows_to_revisit(changed, counts, per, i64, 0, i64, i64))
    R.fix_round(V, T, todo, changed, np.zeros((1, 1, 1), np.uint64), np.zeros(1, np.uint8),
                wit, counts, per, i64, 0, i64, off_lo, ext, valid)
    rows, chbits = np.zeros(1, np.int64), np.zeros((1, 1), np.uint64)
    R.assign_inputs(V, V, T, rows, inp, forbidden, counts, per, np.ones(1, np.int64), i64, 0,
                    i64, off_lo, ext, valid, chbits)
    R.cells_of_bits(rows, chbits, 4, 1)


def warm_up():
    """Start loading the bit-row kernel from the JIT cache in a background
    thread, so that a command overlaps it with reading its controller file
    (a fresh process pays ≈ 0.2 s for its first compiled call).  Does nothing
    when the kernel is not cached yet (it would compile for seconds, perhaps
    for nothing), or when the ahead-of-time compiled kernels will run it
    (:mod:`symctl.kernels.compiled`: nothing to load).  Returns the thread
    or None."""
    from .kernels import compiled

    if compiled.allowed():
        return None
    from . import rowsets as R

    try:
        index = R.fix_round._cache._cache_file._index_path
        if not os.path.exists(index):
            return None
    except AttributeError:  # pragma: no cover - another numba layout
        return None

    def run():
        try:
            _warm_rows()
        except Exception:  # pragma: no cover - the real call reports errors
            pass

    t = threading.Thread(target=run, name="symctl-warm-up", daemon=True)
    t.start()
    return t


def pick_bit_dim(counts, dep_dims, min_count=16):
    """The dimension the row engine (:mod:`symctl.rowsets`) stores as bits:
    the longest one that ``f`` does not read (at least ``min_count`` cells),
    or -1 when there is none."""
    best = -1
    dep = set(int(k) for k in dep_dims)
    for i, n in enumerate(counts):
        if i in dep or n < min_count:
            continue
        if best < 0 or n > counts[best]:
            best = i
    return best


def _bit_dim(art, force):
    """The bit dimension for the row engine, or -1 (finite systems, or ``f``
    reads every long dimension)."""
    if art.kind != "ode":
        return -1
    ab = art.abstraction
    return pick_bit_dim(ab.grid.counts, ab.dep_dims, min_count=1 if force else 16)


#: Inputs the row engine remembers per row as the first ones to try
#: (:func:`symctl.rowsets.fix_round`; the kernels read the count from the
#: array).
ROW_WITNESSES = 8

#: Rows of a round from which :func:`_stopgap_rows` splits the round over
#: threads (below, waking them costs more than they save).
THREAD_ROWS = 2048


def row_geometry(counts, b):
    """The bit rows' layout (:mod:`symctl.rowsets`) for bit dimension ``b``
    of a grid with ``counts`` (d,) int64: (rows, 64-bit words per row,
    row-major strides (d,) int64 of the row grid, 0 at ``b``)."""
    rstrides = np.zeros(counts.shape[0], dtype=np.int64)
    acc = 1
    for i in range(counts.shape[0] - 1, -1, -1):
        if i != b:
            rstrides[i] = acc
            acc *= int(counts[i])
    return acc, (int(counts[b]) + 63) // 64, rstrides


def _stopgap_rows(art, b, inp, forbidden, F, threads=None):
    """Finish Alg. 1 with the bit-row fixpoint (:mod:`symctl.rowsets`) from a
    consistent state: ``F`` are the cells forbidden last, whose predecessors
    have not been re-examined.  Returns (rounds, rewritten cells, the inputs
    they had before).

    The greatest fixpoint ``S = nu Z. V0 ∩ (T ∪ {x : exists u, F(x, u) ⊆ Z})``
    of the valid cells ``V0`` is computed in rounds: each round examines the
    rows whose successor boxes meet a row that changed in the round before
    (at first, the rows of ``F``) and drops the cells of those rows that are
    no target and have no input whose successors all lie in the current
    ``V``.  The current ``V`` always contains ``S`` (every removal is
    justified by a superset of it), so the rows of a round may be examined
    in any order, by ``threads`` threads at once (the kernels release the
    GIL; a row read while another thread shrinks it is a superset of ``S``
    either way).  A row is re-examined whenever a row its boxes meet lost
    cells, so the rounds end at ``S`` itself, and the rows examined (every
    row whose boxes meet a row of ``F`` or a row that lost cells) and the
    inputs assigned from ``S`` do not depend on the threads."""
    from .kernels.compiled import get

    R = get("rowsets")
    ab = art.abstraction
    g = ab.grid
    A, B = _reach(ab)
    before = inp.copy()  # (this engine is O(N) anyway)
    counts = g.counts.astype(np.int64)
    periodic = g.periodic.astype(np.uint8)
    strides = g.strides.astype(np.int64)
    cls_stride = ab.cls_stride.astype(np.int64)
    off_lo = np.ascontiguousarray(ab.off_lo, dtype=np.int32)
    ext = np.ascontiguousarray(ab.ext, dtype=np.int32)
    valid = np.ascontiguousarray(ab.valid, dtype=np.uint8)
    nb, sb = int(counts[b]), int(strides[b])
    nrows, W, rstrides = row_geometry(counts, b)
    nu = off_lo.shape[1]
    V = np.empty((nrows, W), dtype=np.uint64)
    T = np.empty((nrows, W), dtype=np.uint64)
    wit = np.empty((nrows, ROW_WITNESSES), dtype=np.int32)
    R.rows_from_cells(inp, forbidden, nb, sb, V, T, wit)
    V0 = V.copy()
    changed = R.rows_of_cells(F.astype(np.int64), nb, sb, nrows)
    touched = np.zeros(nrows, dtype=np.uint8)
    okc = np.empty((nrows, nu, W), dtype=np.uint64)  # pages touched only where used
    threads = kernel_threads() if threads is None else max(1, int(threads))

    def split(n, work):
        return map_slices(work, n, threads, THREAD_ROWS)

    rounds = 0
    while True:
        todo = np.flatnonzero(R.rows_to_revisit(changed, counts, periodic, rstrides, b, A, B))
        if todo.shape[0] == 0:
            break
        rounds += 1
        changed[:] = 0
        split(todo.shape[0], lambda i, j: R.fix_round(
            V, T, todo[i:j], changed, okc, touched, wit, counts, periodic, rstrides, b,
            cls_stride, off_lo, ext, valid))
        touched[todo] = 1
    rows = np.flatnonzero(touched).astype(np.int64)
    chbits = np.zeros((rows.shape[0], W), dtype=np.uint64)
    bad = sum(split(rows.shape[0], lambda i, j: R.assign_inputs(
        V0, V, T, rows[i:j], inp, forbidden, counts, periodic, strides, rstrides, b,
        cls_stride, off_lo, ext, valid, chbits[i:j])))
    if bad:  # pragma: no cover - V is a fixpoint by construction
        raise AssertionError(f"{bad} kept cells without a valid input")
    cells = R.cells_of_bits(rows, chbits, nb, sb)
    return rounds, cells, before[cells]


def _box_counts(T, sst, L, wlo, n, per, lo, ex):
    """Numbers of marked cells in the cell boxes ``lo .. lo + ex - 1``
    (``lo``, ``ex`` (..., d) int64; ``lo`` unwrapped) from the summed-area
    table ``T`` (flat, strides ``sst``) of a window starting at ``wlo``,
    extended periodically (shape ``L``) in periodic dimensions: (...) int64.

    The callers only ask for boxes inside the window (in non-periodic
    dimensions) and inside its periodic extension; indices are clipped so
    that any other box gives a wrong count, never an out-of-range read."""
    s = np.where(per, np.mod(lo, n), lo - wlo)
    s = np.clip(s, 0, L - 1)
    e = np.clip(s + ex, 0, L)  # one past the end: the upper corner of the table
    d = n.shape[0]
    total = np.zeros(lo.shape[:-1], dtype=np.int64)
    for corner in range(1 << d):
        idx = 0
        neg = 0
        for i in range(d):
            if (corner >> i) & 1:
                idx = idx + e[..., i] * sst[i]
            else:
                idx = idx + s[..., i] * sst[i]
                neg ^= 1
        if neg:
            total -= T[idx]
        else:
            total += T[idx]
    return total


def _check_available(art, cells, coords=None):
    """Raise ArtifactError when the current input of one of ``cells`` (cells
    with a symbol of a grid controller) is not available there: its pair
    fails (``valid`` is 0 or the box leaves the domain).  A controller
    written by symctl never has one; the table-driven waves would read
    outside their table for it."""
    ab = art.abstraction
    g = ab.grid
    if coords is None:
        coords = g.unravel(cells).T
    u = art.controller.input[cells].astype(np.int64) if cells.size else cells
    k = coords @ ab.cls_stride
    lo = coords + ab.off_lo[k, u]
    n = g.counts.astype(np.int64)
    bad = ~ab.valid[k, u] | np.any(~g.periodic & ((lo < 0) | (lo + ab.ext[k, u] > n)), axis=1)
    if bad.any():
        c = int(cells[np.argmax(bad)])
        raise ArtifactError(f"damaged controller: the input of cell {c} is not available "
                            "there (its successors fail or leave the domain); `symctl verify` "
                            "lists such cells")


def _numpy_wave(art, F, inp, forbidden, reach, limit):
    """One wave of Algorithm 1 on numpy alone, the contract of
    :func:`symctl.kernels.insertion.stopgap_wave_sat`: every cell with a symbol
    within ``reach`` of ``F`` whose current box meets an invalid cell (one
    forbidden or without a symbol at the start of the wave) takes the first
    input whose box is available at it and meets no invalid cell, or is
    forbidden.  The boxes are tested by a summed-area table of the invalid
    cells over a window of ``2 * reach`` around ``F``.

    Returns what :func:`symctl.kernels.insertion.stopgap_wave` returns, or
    None (nothing changed) when the wave would cost more than ``limit``
    table lookups.
    """
    ab = art.abstraction
    g = ab.grid
    d = g.ndim
    nu = art.n_inputs
    n = g.counts.astype(np.int64)
    per = g.periodic.astype(bool)
    shape = tuple(int(c) for c in n)
    co = np.stack(np.unravel_index(F, shape), axis=1).astype(np.int64)
    clo, cn = _window(g, co, reach)
    wlo, wn = _window(g, co, 2 * reach)
    L = np.where(per, 2 * wn - 1, wn)
    if float(np.prod(L.astype(np.float64))) + float(np.prod(cn.astype(np.float64))) * (1 << d) \
            > limit:
        return None
    # the cells with a symbol near F
    sub = tuple(slice(int(a), int(a + m)) for a, m in zip(clo, cn))
    near = (inp.reshape(shape)[sub] >= 0) & (forbidden.reshape(shape)[sub] == 0)
    cj = np.argwhere(near) + clo
    # summed-area table of the invalid cells, periodic dimensions unrolled
    wsl = tuple(slice(int(a), int(a + m)) for a, m in zip(wlo, wn))
    invalid = (forbidden.reshape(shape)[wsl] != 0) | (inp.reshape(shape)[wsl] == NO_INPUT)
    if per.any():
        invalid = np.pad(invalid, [(0, int(m) - 1) if p else (0, 0) for m, p in zip(wn, per)],
                         mode="wrap")
    T = np.pad(invalid.astype(np.int32), [(1, 0)] * d)
    for ax in range(d):
        np.cumsum(T, axis=ax, out=T)
    tshape = np.array(T.shape, dtype=np.int64)
    sst = np.ones(d, dtype=np.int64)
    for i in range(d - 2, -1, -1):
        sst[i] = sst[i + 1] * tshape[i + 1]
    T = T.reshape(-1)
    off_lo, ext, valid = ab.off_lo, ab.ext, ab.valid
    cstride = ab.cls_stride
    y = cj @ g.strides
    k = cj @ cstride
    u = inp[y].astype(np.int64)
    _check_available(art, y, cj)
    lo = cj + off_lo[k, u]
    ex = ext[k, u].astype(np.int64)
    hit = _box_counts(T, sst, L, wlo, n, per, lo, ex) > 0
    yh, jh, kh, uh = y[hit], cj[hit], k[hit], u[hit]
    if float(yh.size) * nu * (1 << d) > limit:
        return None
    choice = np.empty(yh.size, dtype=np.int32)
    step = max(1, (1 << 20) // (nu * d))
    us = np.arange(nu)[None, :]
    for a in range(0, yh.size, step):
        J = jh[a:a + step, None, :]
        K = kh[a:a + step, None]
        lo = J + off_lo[K, us]
        ex = ext[K, us].astype(np.int64)
        good = valid[K, us] & ~np.any(~per & ((lo < 0) | (lo + ex > n)), axis=2)
        good &= _box_counts(T, sst, L, wlo, n, per, lo, ex) == 0
        first = np.argmax(good, axis=1)
        choice[a:a + step] = np.where(good[np.arange(first.size), first], first, NO_INPUT)
    inp[yh] = choice
    lost = yh[choice == NO_INPUT]
    forbidden[lost] = 1
    return lost, yh, uh.astype(np.int32)


def _first_values(cells, vals, N):
    """:func:`symctl.kernels.insertion.first_values` (the distinct cells in
    order of first appearance, with their value there); numpy for small
    inputs, the kernel for large ones."""
    if cells.size > 1 << 16:
        from .kernels.compiled import get

        return get("insertion").first_values(cells, vals, N)
    _, idx = np.unique(cells, return_index=True)
    idx.sort()
    return cells[idx], vals[idx]


#: Candidates of a table-driven wave from which :func:`_wave_sat` splits it
#: over threads.
THREAD_CELLS = 50_000


def _wave_sat(K, S, cand, *args):
    """A table-driven wave (:func:`symctl.kernels.insertion.stopgap_wave_sat`)
    with its candidates split in slices over :func:`kernel_threads` threads
    when there are :data:`THREAD_CELLS` or more: each candidate's decision
    reads only the table and writes only the candidate's own entries (its
    input, its forbidden flag, its own words of ``dead``), so the slices'
    results, concatenated in order, are the whole wave's."""
    parts = map_slices(lambda i, j: K.stopgap_wave_sat(S, cand[i:j], *args), cand.shape[0],
                       kernel_threads(), THREAD_CELLS)
    if len(parts) == 1:
        return parts[0]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _stopgap(art, system, H, inp, forbidden):
    """Algorithm 1, wave by wave (see :func:`symctl.kernels.insertion.stopgap_wave`).

    On grids, a small wave runs on numpy alone (:func:`_numpy_wave`: a
    fresh process then never loads numba).  Larger waves enumerate the
    predecessors of their cells; once a wave is large, the bit-row fixpoint
    finishes the job on grids that have a dimension ``f`` does not read
    (:func:`_stopgap_rows`), and waves of box-meets-set queries
    (:func:`symctl.kernels.insertion.stopgap_wave_sat`) on a summed-area table
    of the invalid cells in a window around the wave do so on other grids.
    ``system`` builds the kernels' system tuple on demand.  Returns (waves,
    rewritten cells, the input each rewrite replaced, table-driven waves,
    row rounds); a cell may be listed more than once, its first entry holds
    its input before the insertion.
    """
    nu = art.n_inputs
    N = inp.shape[0]
    rewritten, was = [H], [inp[H].astype(np.int32)]
    forbidden[H] = 1
    inp[H] = NO_INPUT
    F = H
    waves, sat_waves = 0, 0
    box = art.kind == "ode"
    b = None  # the bit dimension, looked up when the rows engine may run
    dead = None
    if box:
        g = art.grid
        ab = art.abstraction
        A, B = _reach(ab)
        Rch = np.maximum(np.abs(A), np.abs(B))
        vol = float(np.prod(ab.ext.astype(np.float64), axis=2).mean())
        shape = tuple(int(c) for c in g.counts)
    while F.size:
        if box and ENGINE in (None, "rows"):
            work = F.size * nu * vol
            if ENGINE == "rows" or work > ROWS_FROM * N:
                if b is None:
                    b = _bit_dim(art, ENGINE == "rows")
                if b >= 0:
                    rounds, ch, w = _stopgap_rows(art, b, inp, forbidden, F)
                    rewritten.append(ch)
                    was.append(w.astype(np.int32))
                    return (waves, np.concatenate(rewritten), np.concatenate(was), sat_waves,
                            rounds)
        if box and ENGINE in (None, "numpy"):
            res = _numpy_wave(art, F, inp, forbidden, Rch,
                              np.inf if ENGINE == "numpy" else NUMPY_UP_TO)
            if res is not None:
                waves += 1
                sat_waves += 1
                F, ch, w = res
                rewritten.append(ch)
                was.append(w)
                continue
        from .kernels.compiled import get

        K = get("insertion")
        S = system()
        if dead is None:
            dead = np.zeros(N * ((nu + 63) // 64), dtype=np.uint64)
        waves += 1
        use_sat = False
        if box:
            cellco = S[27]
            maxpred = S[26]
            co = cellco[F].astype(np.int64)
            wlo, wn = _window(g, co, 2 * Rch)
            # predecessor enumeration costs about |F| * nu * (predecessors per
            # input); a table wave costs a few passes over the window
            use_sat = F.size * nu * max(1, maxpred // 2) > TABLE_FROM * int(np.prod(wn))
            if ENGINE is not None:
                use_sat = ENGINE == "table"
        if use_sat:
            sat_waves += 1
            sl = tuple(slice(int(a), int(a + m)) for a, m in zip(wlo, wn))
            invalid = (forbidden.reshape(shape)[sl] != 0) | (inp.reshape(shape)[sl] == NO_INPUT)
            sat, sst = summed_area_table(invalid.reshape(-1), wn)
            # candidates: the cells with a symbol within reach of F (a box
            # of cells around it), found in the window by plain slicing
            clo, cn = _window(g, co, Rch)
            sub = tuple(slice(int(a), int(a + m)) for a, m in zip(clo, cn))
            ok = (inp.reshape(shape)[sub] >= 0) & (forbidden.reshape(shape)[sub] == 0)
            near = np.argwhere(ok) + clo
            cand = (near * g.strides).sum(axis=1).astype(np.int64)
            _check_available(art, cand)
            F, ch, w = _wave_sat(K, S, cand, inp, forbidden, dead, sat, sst,
                                 wlo.astype(np.int64), wn.astype(np.int64))
        else:
            F, ch, w = K.stopgap_wave(S, F, inp, forbidden, dead)
        rewritten.append(ch)
        was.append(w)
    return waves, np.concatenate(rewritten), np.concatenate(was), sat_waves, 0


def insert(art, new_mask, mode="stopgap", evaluate=False):
    """Insert the obstacle ``new_mask`` into the artifact's controller in memory.

    Updates ``art.controller``, ``art.obstacle``, ``art.target``,
    ``art.optimal`` and ``art.value_semantics`` (the caller appends the
    history entry).  The stopgap patches the controller's arrays in place
    (copying them would cost more than a small insertion: copy the artifact
    first to keep the old controller); the optimal mode replaces them.

    Parameters
    ----------
    art : Artifact
    new_mask : ndarray (N,), bool
    mode : {"stopgap", "optimal"}
    evaluate : bool
        Stopgap only: re-evaluate the values as the worst-case closed-loop
        cost of the patched controller (``"closed-loop"``) on the cells whose
        loop changed.  Otherwise the values of the cells that keep a symbol
        stay the old optimal ones, a lower bound of the new optimum
        (``"lower-bound"``; obstacles only grow), and cells that lost their
        symbol get ``inf`` (exact: they cannot reach the target safely).

    Returns
    -------
    InsertionReport
    """
    if mode not in MODES:
        raise InputError(f"unknown mode {mode!r}; expected one of: {', '.join(MODES)}")
    if getattr(art, "safety", False):
        return _insert_safety(art, new_mask, mode, evaluate)
    if evaluate and mode != "stopgap":
        raise InputError("--evaluate applies to --mode stopgap (the optimal mode's values are "
                         "exact)")
    t0 = time.perf_counter()
    prep = [0.0]

    def system():
        # the kernels' arrays (built on first use: the bit-row engine of a
        # large stopgap insertion does without them)
        t = time.perf_counter()
        S = system_arrays(art).system()
        prep[0] += time.perf_counter() - t
        return S

    S = system() if mode != "stopgap" or evaluate else None
    old = art.controller
    H = np.flatnonzero(new_mask & ~art.obstacle).astype(np.int64)
    rep = InsertionReport(mode=mode, obstacle_cells=int(H.size))
    if mode == "stopgap":
        # patched in place: copying the controller would cost more than a
        # small insertion (the cells it rewrites keep their old inputs)
        inp, V = old.input, old.value
    else:
        inp, V = old.input.copy(), old.value.copy()
    target = art.target & ~new_mask
    obstacle = art.obstacle | new_mask
    if mode == "stopgap":
        forbidden = obstacle.view(np.uint8).copy()  # a memcpy, not a conversion
        forbidden[H] = 0  # the kernel marks the new cells itself
        N = V.shape[0]
        t1 = time.perf_counter()
        p0 = prep[0]
        rep.waves, rewritten, was, rep.table_waves, rep.row_rounds = _stopgap(
            art, system, H, inp, forbidden)
        t2 = time.perf_counter()
        rep.seconds["algorithm1"] = t2 - t1 - (prep[0] - p0)
        changed, orig = _first_values(rewritten, was, N)
        keep = inp[changed] != orig
        changed, orig = changed[keep], orig[keep]
        V[changed[inp[changed] == NO_INPUT]] = np.inf
        if evaluate:
            from .kernels.compiled import get

            KD, K = get("dijkstra"), get("insertion")

            # the worst-case cost of the patched closed loop where it changed
            seeds = changed[inp[changed] >= 0]
            mark = np.zeros(N, dtype=np.uint8)
            region = K.backward_closure(S, seeds, inp, mark)
            region = region[inp[region] >= 0]
            V[region] = np.inf
            final = np.ones(N, dtype=np.uint8)
            final[region] = 0
            fixed = np.where(inp >= 0, inp, 0).astype(np.int32)
            KD.dijkstra(S, region, final, _I64, V, inp, True, fixed, np.zeros(1, np.int64))
            rep.affected = int(region.size)
            rep.seconds["evaluate"] = time.perf_counter() - t2
        else:
            rep.affected = int(changed.size)
        new_ctrl = Policy(V, inp)
        optimal = False
        prev = art.value_semantics
        if evaluate:
            # only the region whose loop changed was re-evaluated
            semantics = "closed-loop" if prev in ("optimal", "closed-loop") else "stale"
        else:
            semantics = "lower-bound" if prev in ("optimal", "lower-bound") else "stale"
    else:
        from .kernels.codes import BOX
        from .kernels.compiled import get

        KD, K = get("dijkstra"), get("insertion")

        t1 = time.perf_counter()
        touched = None  # (the cells whose input may differ, where known)
        pairs = V.shape[0] * int(S[1])
        if not art.optimal:
            new_ctrl = solve(system_arrays(art), target, obstacle)
            rep.full_resolve = True
            rep.affected = int(V.shape[0])
        else:
            forbidden = obstacle.astype(np.uint8)
            reach = system_arrays(art).reach() if S[0] == BOX else _NO_REACH
            # (kernels of seconds on large grids: in a thread, so that Ctrl-C is
            # answered at once)
            # (stops once the region is large enough for a full solve: the
            # region of a large obstacle near the target costs seconds)
            limit = (math.floor(FULL_RESOLVE_FRACTION * V.shape[0])
                     if pairs >= FULL_RESOLVE_PAIRS else V.shape[0])
            region = run_kernel(
                lambda: K.affected_region(S, H, V, inp, forbidden, *reach, limit), pairs=pairs)
        if art.optimal and region.size > limit:
            # most of the grid is affected: a full solve is faster, same result
            new_ctrl = solve(system_arrays(art), target, obstacle)
            rep.full_resolve = True
            # (the cells whose optimal value increased, the new obstacle's aside)
            grew = new_ctrl.value > old.value
            grew[H] = False
            rep.affected = int(np.count_nonzero(grew))
        elif art.optimal:
            # the cells outside the region that took another attaining input
            kept = np.flatnonzero(inp != old.input)
            V[H] = np.inf
            inp[H] = NO_INPUT
            V[region] = np.inf
            prog = progress_array()
            if S[0] == BOX:
                # (the counters' summed-area table: at most 8 entries per pair)
                run_kernel(lambda: get("repair").repair_box(
                    S, region, V, *reach, 8 * region.size * int(S[1]), prog), prog, pairs=pairs)
            else:
                inp[region] = NO_INPUT
                final = np.ones(V.shape[0], dtype=np.uint8)
                final[region] = 0
                run_kernel(lambda: KD.dijkstra(S, region, final, _I64, V, inp, True, _I32, prog),
                           prog, pairs=pairs)
            # the inputs by the synthesis's rule (the smallest input that
            # attains the value): a re-synthesis's controller, cell by cell
            # (elsewhere the old input still attains and no smaller one does:
            # values only grow)
            recanon = np.concatenate([region, kept])
            if get("repair").canonical_cells(S, recanon, V, inp):
                raise RuntimeError("the repaired values are not the fixpoint")  # a bug
            rep.affected = int(region.size)
            new_ctrl = Policy(V, inp)
            touched = np.concatenate([H, recanon])
        rep.seconds["repair"] = time.perf_counter() - t1
        optimal = True
        semantics = "optimal"
    t3 = time.perf_counter()
    # the cells whose input may differ (O(N) only after a whole re-solve)
    if mode == "stopgap":
        touched, o_in = changed, orig
    else:
        if touched is None:
            touched = np.flatnonzero(new_ctrl.input != old.input)
        o_in = old.input[touched]
    n_in = new_ctrl.input[touched]
    had = o_in != NO_INPUT
    has = n_in != NO_INPUT
    lost = had & ~has
    rep.lost_symbol = int(lost.sum())
    rep.switched = int(((o_in >= 0) & (n_in >= 0) & (o_in != n_in)).sum())
    rep.newly_forbidden = int(H.size + (lost & ~new_mask[touched]).sum())
    rep.seconds["summary"] = time.perf_counter() - t3
    rep.seconds["prepare"] = prep[0]
    rep.seconds["total"] = time.perf_counter() - t0
    art.controller = new_ctrl
    if mode != "stopgap":  # (the stopgap leaves the targets' inputs alone)
        art.controller.input[target & ~obstacle] = TARGET
    art.obstacle = obstacle
    art.target = target
    art.optimal = optimal
    art.value_semantics = semantics
    return rep


def _insert_safety(art, new_mask, mode, evaluate):
    """Insertion into a safety controller: Alg. 1 in its native setting
    (:func:`symctl.safety.shrink`).  The cells that keep an allowed input
    are the greatest fixpoint inside the old winning set minus the obstacle
    -- the maximal invariant subset, what a re-synthesis gives -- and every
    cell keeps exactly the inputs whose successors all stay in it.  So the
    stopgap and the optimal mode are the same computation here.

    Report: ``lost_symbol`` the cells that left the winning set,
    ``newly_forbidden`` those plus the obstacle's new cells, ``switched``
    the winning cells whose first allowed input (``input``) changed,
    ``affected`` the cells whose allowed inputs changed, ``pairs_removed``
    the (cell, input) pairs no longer allowed."""
    from .safety import row_any, shrink

    if evaluate:
        raise InputError("--evaluate applies to reach-avoid controllers; a safety controller has "
                         "no costs to re-evaluate")
    t0 = time.perf_counter()
    old = art.controller
    H = np.flatnonzero(new_mask & ~art.obstacle).astype(np.int64)
    rep = InsertionReport(mode=mode, obstacle_cells=int(H.size))
    t = time.perf_counter()
    arr = system_arrays(art)
    rep.seconds["prepare"] = time.perf_counter() - t
    t1 = time.perf_counter()
    forbidden = np.zeros(old.allowed.shape[0], dtype=bool)
    forbidden[H] = True
    new, lost = shrink(arr, old, forbidden)
    rep.seconds["algorithm1"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    changed = np.flatnonzero(row_any(old.allowed != new.allowed))
    rep.affected = int(changed.size)
    rep.pairs_removed = int(old.allowed[changed].sum() - new.allowed[changed].sum())
    rep.lost_symbol = int(lost.size)
    keep = changed[new.winning[changed]]
    rep.switched = int((old.input[keep] != new.input[keep]).sum())
    rep.newly_forbidden = int(H.size + (~new_mask[lost]).sum())
    rep.seconds["summary"] = time.perf_counter() - t2
    rep.seconds["total"] = time.perf_counter() - t0
    art.controller = new
    art.obstacle = art.obstacle | new_mask
    art.optimal = True
    art.value_semantics = "safety"
    return rep


def history_entry(rep, boxes=(), states=(), state_names=()):
    """The record of one insertion that the artifact keeps (JSON-ready)."""
    def fmt(v):
        return None if not np.isfinite(v) else float(v)

    entry = {
        "time": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        "mode": rep.mode,
        "boxes": [{n: [fmt(lo), fmt(hi)] for n, (lo, hi) in zip(state_names, b.bounds)
                   if np.isfinite(lo) or np.isfinite(hi)} for b in boxes],
        "states": [str(s) for s in states],
    }
    entry.update({k: v for k, v in rep.as_dict().items() if k not in ("mode",)})
    return entry
