"""Safety (invariance) synthesis: stay in the safe set forever.

The winning set of the safety game with safe set ``S`` is the greatest
fixpoint

    W = nu Z. S ∩ { x : exists u available, F(x, u) ⊆ Z }

(the maximal controlled-invariant subset of ``S``; SCOTS's
``solve_invariance_game``), and the controller is *permissive*: it allows at
``x`` every input ``u`` with ``F(x, u) ⊆ W``.  Any choice among the allowed
inputs keeps the closed loop in ``W`` forever, because every successor of an
allowed pair is winning and every winning cell has an allowed input.

Obstacle insertion into a safety controller is Alg. 1 in its native setting:
with the new obstacle ``H`` the greatest fixpoint inside ``W \\ H`` is
computed from the old permissive set, and the allowed inputs shrink exactly to
those whose successors all stay in the new winning set
(:func:`shrink`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .background import progress_array, run_kernel


#: Up to this many inputs the row reductions below go column by column.
_COLUMNS = 16


def row_any(A):
    """(N,) bool: whether a row of ``A`` (N, nu) bool has a True entry.

    Column by column for up to :data:`_COLUMNS` inputs: numpy's reduction
    along a short last axis costs about 20 times more (13 ms against 0.7 ms
    for the DC-DC converter's 639,200 x 2)."""
    A = np.asarray(A, dtype=bool)
    if A.ndim != 2 or not 1 <= A.shape[1] <= _COLUMNS:
        return A.any(axis=-1)
    out = A[:, 0].copy()
    for u in range(1, A.shape[1]):
        out |= A[:, u]
    return out


def row_count(A):
    """(N,) int64: the number of True entries per row of ``A`` (N, nu) bool
    (column by column for few inputs, as :func:`row_any`)."""
    A = np.asarray(A, dtype=bool)
    if A.ndim != 2 or not 1 <= A.shape[1] <= _COLUMNS:
        return A.sum(axis=-1)
    out = A[:, 0].astype(np.int64)
    for u in range(1, A.shape[1]):
        out += A[:, u]
    return out


def row_bits(A):
    """(N,) uint8 with bit ``u`` set where ``A[x, u]`` (N, nu) bool holds,
    for up to 8 inputs (None beyond): the rows in one byte, as the file
    stores them (``artifact.pack_allowed``), read without numpy's slow
    reductions along a short axis."""
    if not 1 <= A.shape[1] <= 8:
        return None
    A = np.ascontiguousarray(A, dtype=bool)
    bits = np.zeros(A.shape[0], dtype=np.uint8)
    for u in range(A.shape[1]):
        bits |= A[:, u].view(np.uint8) << np.uint8(u)
    return bits


#: The lowest set bit of each byte value, -1 for 0: (256,) int32.
_FIRST_BIT = np.array([-1] + [(b & -b).bit_length() - 1 for b in range(1, 256)], dtype=np.int32)


@dataclass(eq=False)
class SafetyPolicy:
    """A permissive controller with its winning set: the safety game's
    result (internal; the public object is :class:`symctl.Controller`).

    The derived views (``winning``, ``value``, ``input``) are computed once:
    treat ``allowed`` as read-only (:func:`shrink` returns a new controller).

    Attributes
    ----------
    allowed : ndarray (N, nu), bool
        ``allowed[x, u]``: input ``u`` keeps cell ``x`` in the winning set.
        A row is all-false exactly outside the winning set.
    """

    allowed: np.ndarray

    @cached_property
    def row_bits(self):
        """(N,) uint8: :func:`row_bits` of ``allowed`` (None beyond 8
        inputs), from which the winning set, the first inputs and the
        file's packed rows are read."""
        return row_bits(self.allowed)

    @cached_property
    def winning(self):
        """(N,) bool: the maximal controlled-invariant set."""
        bits = self.row_bits
        return row_any(self.allowed) if bits is None else bits != 0

    @cached_property
    def value(self):
        """(N,) float64: 0 on the winning set, ``inf`` elsewhere (the value of
        the safety game with the cost "infinity once the safe set is left")."""
        return np.where(self.winning, 0.0, np.inf)

    @cached_property
    def input(self):
        """(N,) int32: the first allowed input per cell, -1 outside the
        winning set (the input ``symctl simulate`` starts with)."""
        bits = self.row_bits
        if bits is not None:
            return _FIRST_BIT[bits]
        first = np.argmax(self.allowed, axis=1).astype(np.int32)
        first[~self.winning] = -1
        return first

    def copy(self):
        return SafetyPolicy(self.allowed.copy())


#: Force the predecessor enumeration of box systems: ``"corners"`` (the
#: allowed pairs bucketed by their box's lower corner), ``"explicit"`` (lists
#: built for the allowed pairs) or ``"factored"`` (the factored index); None
#: chooses (:func:`_own_classes`, :data:`CORNER_WINDOW`).  For tests: every
#: engine gives the same controller.
ENGINE = None

#: The corner buckets are kept while their window (the product of the
#: largest box extents) holds at most this many times the mean box volume
#: of the allowed pairs; past it the explicit lists are built (a cell's
#: predecessors are then cheaper to read from a list than to search for).
CORNER_WINDOW = 4.0


def _own_classes(arr):
    """Whether every cell of a box system is its own class (the vector field
    reads every state): the factored index would hold one entry per
    transition anyway, with more tables, so the predecessors are enumerated
    from the corner buckets or explicit lists instead."""
    return hasattr(arr, "cls_of") and arr.off_lo.shape[0] == arr.n_cells


def _available(arr, safe_u8):
    """(N * nu,) uint8: the available pairs of the safe cells."""
    N = arr.n_cells
    if hasattr(arr, "cls_of"):
        from .kernels.compiled import get

        nu = arr.off_lo.shape[1]
        allowed = np.empty(N * nu, dtype=np.uint8)
        get("safety").box_available(arr.counts, arr.periodic, arr.cellco, arr.cls_of,
                                    arr.off_lo, arr.ext, arr.valid, safe_u8, allowed)
        return allowed
    lens = np.diff(arr.succ_ptr).reshape(N, arr.n_inputs)
    return ((lens > 0) & safe_u8.astype(bool)[:, None]).reshape(-1).astype(np.uint8)


def _pick_index(K, arr, allowed, ptr, cx, emax, volume):
    """The corner buckets ``(ptr, cx, emax)`` of the pairs ``allowed`` holds,
    kept while they pay (:data:`CORNER_WINDOW`; always with ``ENGINE =
    "corners"``), else the explicit lists: ``(how, index)``."""
    window = float(np.prod(emax))
    if ENGINE == "corners" or window <= CORNER_WINDOW * max(1.0, volume / max(cx.size, 1)):
        return "corners", (ptr, cx, emax)
    return "explicit", K.box_predecessors(arr.counts, arr.periodic, arr.strides, arr.cellco,
                                          arr.cls_of, arr.off_lo, arr.ext, allowed)


def _available_indexed(arr, safe_u8, progress):
    """:func:`_available` for a box system whose cells are their own
    classes, with its predecessor index built in the same pass (the corner
    buckets of the available pairs, or the explicit lists where those do
    not pay) and cached on ``arr`` as :func:`_kernel` caches it; the
    number of transitions of the system comes with it (``arr.transitions``)."""
    from .kernels.compiled import get

    N, nu = arr.n_cells, arr.off_lo.shape[1]
    K = get("safety", N * nu, progress)
    allowed = np.empty(N * nu, dtype=np.uint8)
    ptr = np.zeros(N + 1, dtype=np.int64)
    cx = np.empty(N * nu, dtype=np.int64)  # (only the first M pages are touched)
    emax, volume, M, transitions = K.box_available_corners(
        arr.counts, arr.periodic, arr.strides, arr.cellco, arr.cls_of, arr.off_lo, arr.ext,
        arr.valid, safe_u8, allowed, ptr, cx)
    arr.transitions = int(transitions)  # (what synthesis.count_transitions would count)
    arr._safety_preds = _pick_index(K, arr, allowed, ptr, cx[:M], emax, volume) + (
        allowed.copy(),)
    return allowed


def _build_index(K, arr, allowed):
    """The predecessor enumeration of a box system whose cells are their own
    classes, for the pairs ``allowed`` holds: ``("corners", (ptr, x, emax))``
    or ``("explicit", (ptr, x))``."""
    if ENGINE == "explicit":
        return "explicit", K.box_predecessors(arr.counts, arr.periodic, arr.strides,
                                              arr.cellco, arr.cls_of, arr.off_lo, arr.ext,
                                              allowed)
    ptr = np.zeros(arr.n_cells + 1, dtype=np.int64)
    cx = np.empty(np.count_nonzero(allowed), dtype=np.int64)
    emax, volume = K.box_corners(arr.counts, arr.periodic, arr.strides, arr.cellco,
                                 arr.cls_of, arr.off_lo, arr.ext, allowed, ptr, cx)
    return _pick_index(K, arr, allowed, ptr, cx, emax, volume)


def _kernel(arr, allowed, progress=False):
    """The fixpoint kernel for ``arr``: ``run(allowed, seeds, win, prog)``.
    For finite systems their own predecessor lists; for box systems whose
    cells are their own classes the corner buckets or explicit lists (built
    for the pairs ``allowed`` holds now, a superset of every later
    permissive set; cached on ``arr``); the factored index otherwise.
    ``progress``: whether the caller shows progress
    (:func:`symctl.kernels.compiled.allowed`)."""
    from .kernels.compiled import get

    K = get("safety", allowed.shape[0], progress)

    box = hasattr(arr, "cls_of")
    if box and (ENGINE == "factored" or (ENGINE is None and not _own_classes(arr))):
        S = arr.system()
        return lambda a, seeds, win, prog: K.invariance(S, a, seeds, win, prog)
    cached = getattr(arr, "_safety_preds", None)
    if cached is not None and cached[2] is not None and (allowed > cached[2]).any():
        cached = None  # pairs the cached index does not hold
    if cached is not None and ENGINE is not None and cached[0] != ENGINE:
        cached = None  # built for another engine (tests)
    if cached is None:
        if box:
            how, index = _build_index(K, arr, allowed)
            cached = (how, index, allowed.copy())
        else:
            S = arr.system()
            cached = ("explicit", (S[22], S[23].astype(np.int32)), None)
        arr._safety_preds = cached
    how, index = cached[0], cached[1]
    if how == "corners":
        ptr, cx, emax = index
        return lambda a, seeds, win, prog: K.invariance_corners(
            ptr, cx, emax, arr.counts, arr.periodic, arr.strides, arr.cellco, arr.cls_of, arr.ext,
            a, seeds, win, prog)
    nu = arr.off_lo.shape[1] if box else arr.n_inputs
    ptr, px = index
    return lambda a, seeds, win, prog: K.invariance_csr(ptr, px, nu, a, seeds, win, prog)


def prepare(arr, ctrl):
    """Build what an insertion into the safety controller ``ctrl`` needs
    (the predecessor lists or the factored index of ``arr``), so that the
    insertion itself pays only for what changes (``symctl simulate
    --inject``, :func:`symctl.warmup.prepare`)."""
    allowed = np.ascontiguousarray(ctrl.allowed, dtype=np.uint8).reshape(-1)
    _kernel(arr, allowed)


def _run(run, allowed, seeds, win, progress, total):
    prog = progress_array()
    return run_kernel(lambda: run(allowed, seeds, win, prog), prog, total, progress,
                      pairs=allowed.size)


def solve_safety(arr, safe, progress=None):
    """Maximal controlled-invariant subset of ``safe`` and its permissive
    controller.

    Parameters
    ----------
    arr : BoxArrays or CsrArrays
    safe : ndarray (N,), bool
        Safe cells (inner approximation of the safe set, obstacles removed).
    progress : callable, optional
        ``progress(done, total)``: cells removed so far (at most ``N``).

    Returns
    -------
    SafetyPolicy
    """
    N = arr.n_cells
    safe_u8 = np.ascontiguousarray(safe, dtype=np.uint8)
    if (ENGINE in (None, "corners") and _own_classes(arr)
            and getattr(arr, "_safety_preds", None) is None):
        allowed = _available_indexed(arr, safe_u8, progress is not None)
    else:
        allowed = _available(arr, safe_u8)
    nu = allowed.shape[0] // max(N, 1)
    win = row_any(allowed.reshape(N, nu).view(bool))
    seeds = np.flatnonzero(~win).astype(np.int64)
    win_u8 = win.astype(np.uint8)
    _run(_kernel(arr, allowed, progress is not None), allowed, seeds, win_u8, progress, N)
    return SafetyPolicy(allowed.reshape(N, nu).view(bool))


def shrink(arr, ctrl, forbidden):
    """Alg. 1 on a safety controller: the permissive controller of the
    greatest fixpoint inside ``winning \\ forbidden``, computed from
    ``ctrl``'s allowed inputs (work in proportion to what changes).

    Parameters
    ----------
    arr : BoxArrays or CsrArrays
    ctrl : SafetyPolicy
    forbidden : ndarray (N,), bool
        The newly forbidden cells (the outer approximation of the obstacle).

    Returns
    -------
    SafetyPolicy, ndarray (K,) int64
        The new controller and the cells that left the winning set.
    """
    N, nu = ctrl.allowed.shape
    allowed = np.ascontiguousarray(ctrl.allowed, dtype=np.uint8).reshape(-1).copy()
    win = ctrl.winning
    seeds = np.flatnonzero(np.asarray(forbidden, bool) & win).astype(np.int64)
    win_u8 = win.astype(np.uint8)
    if seeds.size:
        _run(_kernel(arr, allowed), allowed, seeds, win_u8, None, N)
    lost = np.flatnonzero(win & (win_u8 == 0)).astype(np.int64)
    return SafetyPolicy(allowed.reshape(N, nu).view(bool)), lost
