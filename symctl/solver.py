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
Dijkstra (:mod:`symctl.kernels`): each cell is finalized once, in order of
value, and a pair is evaluated when its last successor is finalized.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels as K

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


# ------------------------------------------------------------------ boxes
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
    _inverse: tuple = None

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
                   ccls_of=ccls_of, cost=np.ascontiguousarray(ab.cost, dtype=np.float64))

    @property
    def inverse(self):
        """Factored predecessors ``(inv_ptr, inv_k)``, built on first use."""
        if self._inverse is None:
            dep = np.flatnonzero(self.dep_mask).astype(np.int64)
            self._inverse = K.build_inverse(self.counts, self.periodic, dep, self.cls_coords,
                                            self.off_lo, self.ext, self.valid)
        return self._inverse


def _solve_box_region(arr, final, solve, V, inp, scan):
    inv_ptr, inv_k = arr.inverse
    by_inverse = int(final.sum()) <= int(solve.sum())
    counter = K.box_pair_counters(arr.counts, arr.periodic, arr.strides, arr.cls_of,
                                  arr.cls_coords, arr.dep_mask, arr.off_lo, arr.ext, arr.valid,
                                  inv_ptr, inv_k, final, solve, by_inverse)
    return K.dijkstra_box(arr.counts, arr.periodic, arr.strides, arr.cls_of, arr.cls_coords,
                          arr.dep_mask, arr.off_lo, arr.ext, inv_ptr, inv_k, arr.ccls_of,
                          arr.cost, counter, V, inp, final, scan)


def solve_boxes(arr, target, obstacle):
    """Optimal reach-avoid controller on a box abstraction.

    Parameters
    ----------
    arr : BoxArrays
    target, obstacle : ndarray (N,), bool
        Target cells (inner approximation) and obstacle cells (outer
        approximation); an obstacle cell is never a target.

    Returns
    -------
    Controller
    """
    tgt = target & ~obstacle
    V = np.full(tgt.shape[0], np.inf)
    V[tgt] = 0.0
    inp = np.full(tgt.shape[0], NO_INPUT, dtype=np.int32)
    final = tgt.astype(np.uint8)
    solve = (~tgt & ~obstacle).astype(np.uint8)
    _solve_box_region(arr, final, solve, V, inp, scan=False)
    inp[tgt] = TARGET
    inp[~np.isfinite(V)] = NO_INPUT
    return Controller(V, inp)


# ------------------------------------------------------------------ explicit
@dataclass
class CsrArrays:
    """An explicit transition system: successors per pair (CSR) and the
    derived predecessor lists."""

    n_states: int
    n_inputs: int
    succ_ptr: np.ndarray
    succ: np.ndarray
    cost: np.ndarray
    pred_ptr: np.ndarray = None
    pred_pair: np.ndarray = None

    def __post_init__(self):
        self.succ_ptr = np.asarray(self.succ_ptr, dtype=np.int64)
        self.succ = np.asarray(self.succ, dtype=np.int64)
        self.cost = np.asarray(self.cost, dtype=np.float64)
        if self.pred_ptr is None:
            npairs = self.n_states * self.n_inputs
            pair_of = np.repeat(np.arange(npairs, dtype=np.int64), np.diff(self.succ_ptr))
            order = np.argsort(self.succ, kind="stable")
            self.pred_pair = pair_of[order]
            self.pred_ptr = np.zeros(self.n_states + 1, dtype=np.int64)
            np.cumsum(np.bincount(self.succ, minlength=self.n_states), out=self.pred_ptr[1:])

    @classmethod
    def from_spec(cls, spec):
        return cls(spec.n_states, spec.n_inputs, spec.succ_ptr, spec.succ, spec.cost)


def csr_pair_counters(arr, final, solve):
    """Per pair, the number of non-final successors; -1 for unsolved or
    unavailable (empty) pairs.  (N * nu,) int32."""
    nu = arr.n_inputs
    npairs = arr.n_states * nu
    pair_of = np.repeat(np.arange(npairs), np.diff(arr.succ_ptr))
    nonfinal = ~final.astype(bool)[arr.succ]
    counter = np.bincount(pair_of[nonfinal], minlength=npairs).astype(np.int32)
    active = np.repeat(solve.astype(bool), nu) & (np.diff(arr.succ_ptr) > 0)
    counter[~active] = -1
    return counter


def solve_finite(arr, target, obstacle):
    """Optimal reach-avoid controller of an explicit system (see
    :func:`solve_boxes`)."""
    tgt = target & ~obstacle
    n = arr.n_states
    V = np.full(n, np.inf)
    V[tgt] = 0.0
    inp = np.full(n, NO_INPUT, dtype=np.int32)
    final = tgt.astype(np.uint8)
    solve = (~tgt & ~obstacle).astype(np.uint8)
    counter = csr_pair_counters(arr, final, solve)
    K.dijkstra_csr(arr.n_inputs, arr.succ_ptr, arr.succ, arr.pred_ptr, arr.pred_pair,
                   arr.cost, counter, V, inp, final, False)
    inp[tgt] = TARGET
    inp[~np.isfinite(V)] = NO_INPUT
    return Controller(V, inp)
