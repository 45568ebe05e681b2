"""Worst-case optimal reach-avoid synthesis.

The value function of the reach-avoid problem with running cost ``g > 0`` is
the least fixpoint of the min-max Bellman operator

    V(x) = 0                                            x in T \\ H
    V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]  x not in T u H
    V(x) = inf                                          x in H

where ``T`` is the target, ``H`` the obstacle, and a pair whose successor set
leaves the domain has value ``inf``.  ``V(x) < inf`` exactly on the cells from
which some controller reaches ``T`` for every disturbance without touching
``H``; ``mu(x)`` is a minimizing input.  Computed by Gallo's hypergraph
Dijkstra (:mod:`symctl.kernels.dijkstra`): each cell is finalized once, in order of
value, and a pair is evaluated when its last successor is finalized.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The kernel modules import numba: they are imported where they run, so that
# reading a controller file (``symctl info``) never loads numba.

#: ``Controller.input`` value of a cell without a control symbol.
NO_INPUT = -1
#: ``Controller.input`` value of a target cell (the loop stops there).
TARGET = -2


@dataclass
class Controller:
    """A controller with its value function.

    Attributes
    ----------
    value : ndarray (N,), float64
        Worst-case cost to the target, ``inf`` where the problem is unsolved.
    input : ndarray (N,), int32
        Input index per cell; :data:`NO_INPUT` (-1) or :data:`TARGET` (-2).
    """

    value: np.ndarray
    input: np.ndarray

    @property
    def winning(self):
        """Cells from which the target is reached (targets included): (N,) bool."""
        return np.isfinite(self.value)

    def copy(self):
        return Controller(self.value.copy(), self.input.copy())


# ------------------------------------------------------------------ systems
_I64 = np.zeros(0, dtype=np.int64)
_I32 = np.zeros(0, dtype=np.int32)
_U8 = np.zeros(0, dtype=np.uint8)
_F64 = np.zeros(0, dtype=np.float64)


def _empty(ndim, dtype):
    return np.zeros((0,) * ndim, dtype=dtype)


@dataclass
class BoxArrays:
    """Flat arrays of a :class:`~symctl.abstraction.BoxAbstraction` ready for
    the kernels (built once per abstraction, reused by insertion)."""

    counts: np.ndarray
    periodic: np.ndarray
    strides: np.ndarray
    cls_of: np.ndarray
    cls_coords: np.ndarray
    dep_mask: np.ndarray
    off_lo: np.ndarray
    ext: np.ndarray
    valid: np.ndarray
    ccls_of: np.ndarray
    cost: np.ndarray
    cellco: np.ndarray
    _system: tuple = None

    @classmethod
    def from_abstraction(cls, ab):
        g = ab.grid
        N = g.size
        flat = np.arange(N, dtype=np.int64)
        idx = np.array(np.unravel_index(flat, tuple(g.counts)))
        cls_of = (idx * ab.cls_stride[:, None]).sum(axis=0).astype(np.int32)
        ccls_of = (idx * ab.cost_stride[:, None]).sum(axis=0).astype(np.int32)
        dep_mask = np.zeros(g.ndim, dtype=np.uint8)
        dep_mask[ab.dep_dims] = 1
        return cls(counts=g.counts.astype(np.int64), periodic=g.periodic.astype(np.uint8),
                   strides=g.strides, cls_of=cls_of, cls_coords=ab.cls_coords,
                   dep_mask=dep_mask, off_lo=np.ascontiguousarray(ab.off_lo, dtype=np.int32),
                   ext=np.ascontiguousarray(ab.ext, dtype=np.int32),
                   valid=np.ascontiguousarray(ab.valid, dtype=np.uint8),
                   ccls_of=ccls_of, cost=np.ascontiguousarray(ab.cost, dtype=np.float64),
                   cellco=np.ascontiguousarray(idx.T, dtype=np.int32))

    @property
    def n_cells(self):
        return int(self.cls_of.shape[0])

    def system(self):
        """The kernels' system tuple (see :mod:`symctl.kernels.boxes`), built once:
        it includes the factored predecessors."""
        if self._system is None:
            from .kernels import boxes as KB
            from .kernels import inverse as KI

            dep = np.flatnonzero(self.dep_mask).astype(np.int64)
            inv_ptr, inv_k = KI.build_inverse(self.counts, self.periodic, dep, self.cls_coords,
                                             self.off_lo, self.ext, self.valid)
            dptr, delta, ylo, yhi = KI.build_inverse_deltas(
                self.counts, self.periodic, self.strides, self.dep_mask, self.cls_coords,
                self.off_lo, self.ext, inv_ptr, inv_k)
            nu = self.off_lo.shape[1]
            per_qu = dptr[inv_ptr[1:]] - dptr[inv_ptr[:-1]]  # predecessors per (class, input)
            maxpred = int(per_qu.max()) if per_qu.size else 1
            maxsucc = int(KB.max_box_volume(self.ext))
            self._system = (KB.BOX, nu, self.n_cells, self.counts, self.periodic, self.strides,
                            self.cls_of, self.cls_coords, self.dep_mask, self.off_lo, self.ext,
                            self.valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, self.ccls_of,
                            self.cost, _I64, _I64, _I64, _I64, _F64, maxsucc, maxpred,
                            self.cellco)
        return self._system


@dataclass
class CsrArrays:
    """An explicit transition system: successors per pair ``p = x * nu + u``
    (CSR; an empty list means the input is not available) and costs."""

    n_states: int
    n_inputs: int
    succ_ptr: np.ndarray
    succ: np.ndarray
    cost: np.ndarray
    _system: tuple = None

    def __post_init__(self):
        self.succ_ptr = np.asarray(self.succ_ptr, dtype=np.int64)
        self.succ = np.asarray(self.succ, dtype=np.int64)
        self.cost = np.asarray(self.cost, dtype=np.float64)

    @property
    def n_cells(self):
        return self.n_states

    @classmethod
    def from_spec(cls, spec):
        return cls(spec.n_states, spec.n_inputs, spec.succ_ptr, spec.succ, spec.cost)

    def system(self):
        """The kernels' system tuple, with predecessor lists per (cell, input)."""
        if self._system is None:
            from .kernels.boxes import CSR

            nu, n = self.n_inputs, self.n_states
            npairs = n * nu
            lens = np.diff(self.succ_ptr)
            pair_of = np.repeat(np.arange(npairs, dtype=np.int64), lens)
            x_of, u_of = pair_of // nu, pair_of % nu
            key = self.succ * nu + u_of  # (successor, input)
            order = np.argsort(key, kind="stable")
            pred_x = x_of[order]
            pred_ptr = np.zeros(npairs + 1, dtype=np.int64)
            np.cumsum(np.bincount(key, minlength=npairs), out=pred_ptr[1:])
            maxsucc = int(lens.max()) if lens.size else 1
            maxpred = int(np.diff(pred_ptr).max()) if npairs else 1
            self._system = (CSR, nu, n, _I64, _U8, _I64, _I32, _empty(2, np.int64), _U8,
                            _empty(3, np.int32), _empty(3, np.int32), _empty(2, np.uint8),
                            _I64, _I32, _I64, _I64, _empty(2, np.int64), _empty(2, np.int64),
                            _I32, _empty(2, np.float64), self.succ_ptr, self.succ, pred_ptr,
                            pred_x, self.cost, maxsucc, maxpred, _empty(2, np.int32))
        return self._system


def solve(arr, target, obstacle, progress=None):
    """Optimal reach-avoid controller.

    Parameters
    ----------
    arr : BoxArrays or CsrArrays
    target, obstacle : ndarray (N,), bool
        Target cells (inner approximation) and obstacle cells (outer
        approximation); an obstacle cell is never a target.
    progress : callable, optional
        ``progress(done, total)``: cells finalized so far (the kernel runs in
        a thread while this is called about five times a second; it stops
        early when no cell is left that can reach the target).

    Returns
    -------
    Controller
    """
    tgt = np.asarray(target, bool) & ~np.asarray(obstacle, bool)
    N = tgt.shape[0]
    V = np.full(N, np.inf)
    V[tgt] = 0.0
    inp = np.full(N, NO_INPUT, dtype=np.int32)
    final = tgt.astype(np.uint8)
    cells = np.flatnonzero(~tgt & ~obstacle).astype(np.int64)
    final_list = np.flatnonzero(tgt).astype(np.int64)
    if final_list.size == 0 or final_list.size > cells.size:
        final_list = _I64
    from .kernels.dijkstra import dijkstra

    S = arr.system()
    prog = np.zeros(1, dtype=np.int64)
    if progress is None:
        dijkstra(S, cells, final, final_list, V, inp, False, _I32, prog)
    else:
        import threading

        err = []

        def work():
            try:
                dijkstra(S, cells, final, final_list, V, inp, False, _I32, prog)
            except BaseException as e:  # pragma: no cover - re-raised below
                err.append(e)

        th = threading.Thread(target=work, daemon=True)
        th.start()
        while th.is_alive():
            progress(int(prog[0]), int(cells.size))
            th.join(0.2)
        if err:
            raise err[0]
        progress(int(cells.size), int(cells.size))
    inp[tgt] = TARGET
    inp[~np.isfinite(V)] = NO_INPUT
    return Controller(V, inp)


# kept for readability at call sites
solve_boxes = solve
solve_finite = solve
