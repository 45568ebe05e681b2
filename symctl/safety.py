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

import numpy as np


@dataclass
class SafetyController:
    """A permissive controller with its winning set.

    Attributes
    ----------
    allowed : ndarray (N, nu), bool
        ``allowed[x, u]``: input ``u`` keeps cell ``x`` in the winning set.
        A row is all-false exactly outside the winning set.
    """

    allowed: np.ndarray

    @property
    def winning(self):
        """(N,) bool: the maximal controlled-invariant set."""
        return self.allowed.any(axis=1)

    @property
    def value(self):
        """(N,) float64: 0 on the winning set, ``inf`` elsewhere (the value of
        the safety game with the cost "infinity once the safe set is left")."""
        return np.where(self.winning, 0.0, np.inf)

    @property
    def input(self):
        """(N,) int32: the first allowed input per cell, -1 outside the
        winning set (the input ``symctl simulate`` starts with)."""
        first = np.argmax(self.allowed, axis=1).astype(np.int32)
        first[~self.winning] = -1
        return first

    def copy(self):
        return SafetyController(self.allowed.copy())


def _run(S, allowed, seeds, win, progress, total):
    from .kernels.safety import invariance

    prog = np.zeros(1, dtype=np.int64)
    if progress is None:
        return invariance(S, allowed, seeds, win, prog)
    import threading

    out, err = [], []

    def work():
        try:
            out.append(invariance(S, allowed, seeds, win, prog))
        except BaseException as e:  # pragma: no cover - re-raised below
            err.append(e)

    th = threading.Thread(target=work, daemon=True)
    th.start()
    while th.is_alive():
        progress(int(prog[0]), total)
        th.join(0.2)
    if err:
        raise err[0]
    progress(total, total)
    return out[0]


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
    SafetyController
    """
    from .kernels.safety import available_pairs

    S = arr.system()
    N, nu = int(S[2]), int(S[1])
    safe_u8 = np.ascontiguousarray(safe, dtype=np.uint8)
    allowed = np.empty(N * nu, dtype=np.uint8)
    available_pairs(S, safe_u8, allowed)
    win = allowed.reshape(N, nu).any(axis=1)
    seeds = np.flatnonzero(~win).astype(np.int64)
    win_u8 = win.astype(np.uint8)
    _run(S, allowed, seeds, win_u8, progress, N)
    return SafetyController(allowed.reshape(N, nu).astype(bool))


def shrink(arr, ctrl, forbidden):
    """Alg. 1 on a safety controller: the permissive controller of the
    greatest fixpoint inside ``winning \\ forbidden``, computed from
    ``ctrl``'s allowed inputs (work in proportion to what changes).

    Parameters
    ----------
    arr : BoxArrays or CsrArrays
    ctrl : SafetyController
    forbidden : ndarray (N,), bool
        The newly forbidden cells (the outer approximation of the obstacle).

    Returns
    -------
    SafetyController, ndarray (K,) int64
        The new controller and the cells that left the winning set.
    """
    S = arr.system()
    N, nu = ctrl.allowed.shape
    allowed = np.ascontiguousarray(ctrl.allowed.reshape(-1), dtype=np.uint8).copy()
    win = ctrl.winning
    seeds = np.flatnonzero(np.asarray(forbidden, bool) & win).astype(np.int64)
    win_u8 = win.astype(np.uint8)
    _run(S, allowed, seeds, win_u8, None, N)
    lost = np.flatnonzero(win & (win_u8 == 0)).astype(np.int64)
    return SafetyController(allowed.reshape(N, nu).astype(bool)), lost
