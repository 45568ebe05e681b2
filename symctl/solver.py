"""Worst-case optimal reach-avoid synthesis.

The value function of the reach-avoid problem with running cost ``g > 0`` is
the least fixpoint of the min-max Bellman operator

    V(x) = 0                                            x in T \\ H
    V(x) = min_u [ g(x, u) + max_{y in F(x, u)} V(y) ]  x not in T u H
    V(x) = inf                                          x in H

where ``T`` is the target, ``H`` the obstacle, and a pair whose successor set
leaves the domain has value ``inf``.  ``V(x) < inf`` exactly on the cells from
which some controller reaches ``T`` for every disturbance without touching
``H``.  Computed by Gallo's hypergraph Dijkstra: each cell is finalized once,
in order of value, and a pair is evaluated when its last successor is
finalized (box abstractions: :mod:`symctl.kernels.boxsolve`; explicit systems
and ``engine="legacy"``: :mod:`symctl.kernels.dijkstra`).

The controller is a function of the values alone (the same for every engine):

    mu(x) = the smallest input index u with g(x, u) + max_{y in F(x, u)} V(y) == V(x)

over the available pairs, computed exactly in floating point after the values
(:func:`canonical_inputs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .background import progress_array, run_kernel

# The kernel modules import numba: they are imported where they run, so that
# reading a controller file (``symctl info``) never loads numba.

#: ``Policy.input`` value of a cell without a control symbol.
NO_INPUT = -1
#: ``Policy.input`` value of a target cell (the loop stops there).
TARGET = -2


@dataclass
class Policy:
    """A reach-avoid policy with its value function: the solver's result
    (internal; the public object is :class:`symctl.Controller`).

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
        return Policy(self.value.copy(), self.input.copy())


# ------------------------------------------------------------------ systems
def grid_index(counts, stride):
    """``sum_i j_i * stride_i`` for every cell ``j`` of the row-major grid
    with ``counts`` (a class or cost-class index): (N,) int32.

    Built by broadcasting one dimension at a time (no (d, N) index
    temporaries: on SCOTS's 8.1-million-cell aircraft 0.05 s instead of
    1.7 s and 260 MB)."""
    shape = tuple(int(c) for c in counts)
    out = np.zeros(shape, dtype=np.int32)
    for i, st in enumerate(stride):
        if st:
            sh = [1] * len(shape)
            sh[i] = shape[i]
            out += (np.arange(shape[i], dtype=np.int64) * int(st)).astype(np.int32).reshape(sh)
    return out.reshape(-1)


def packed_cost_classes(counts, cost_stride, dep, trans):
    """The cost class of every cell of the box solver's internal layout, as
    the sum of two small tables.

    A cell of the internal layout is ``x = k * T + t``: ``k`` its class (its
    indices along ``dep``, row-major) and ``t`` its indices along ``trans``
    (row-major, ``T`` of them).  Its cost class ``sum_i j_i * cost_stride[i]``
    splits into a part of ``t`` and a part of ``k``:

        ccls(x) = packed[t] + packed[T + k]

    so the kernels need ``T + C`` integers instead of one per cell (on SCOTS's
    aircraft 24,589 instead of 8.1 million).

    Parameters
    ----------
    counts : (d,) int64
        Cells per dimension.
    cost_stride : (d,) int64
    dep, trans : (nd,), (nt,) int64
        The dimensions the dynamics read and the others, sorted.

    Returns
    -------
    ndarray (T + C,), int32
    """
    counts = np.asarray(counts, dtype=np.int64)
    stride = np.asarray(cost_stride, dtype=np.int64)
    part_t = grid_index(counts[trans], stride[trans])
    part_k = grid_index(counts[dep], stride[dep])
    return np.concatenate([part_t, part_k]).astype(np.int32)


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
    _cls_of: np.ndarray
    cls_coords: np.ndarray
    dep_mask: np.ndarray
    off_lo: np.ndarray
    ext: np.ndarray
    valid: np.ndarray
    #: (d,) int64: a cell's cost class is ``sum_i j_i * cost_stride[i]``.
    cost_stride: np.ndarray
    cost: np.ndarray
    _ccls_of: np.ndarray = None
    _cellco: np.ndarray = None
    _system: tuple = None
    _layout: tuple = None
    _reach: tuple = None
    #: The number of transitions, where a kernel counted them on its way
    #: (:func:`symctl.safety.solve_safety`); None otherwise.
    transitions: int = None

    @classmethod
    def from_abstraction(cls, ab):
        g = ab.grid
        dep_mask = np.zeros(g.ndim, dtype=np.uint8)
        dep_mask[ab.dep_dims] = 1
        return cls(counts=g.counts.astype(np.int64), periodic=g.periodic.astype(np.uint8),
                   strides=g.strides, _cls_of=None, cls_coords=ab.cls_coords,
                   dep_mask=dep_mask, off_lo=np.ascontiguousarray(ab.off_lo, dtype=np.int32),
                   ext=np.ascontiguousarray(ab.ext, dtype=np.int32),
                   valid=np.ascontiguousarray(ab.valid, dtype=np.uint8),
                   cost_stride=np.asarray(ab.cost_stride, dtype=np.int64),
                   cost=np.ascontiguousarray(ab.cost, dtype=np.float64))

    @property
    def cls_of(self):
        """(N,) int32: every cell's class (built on first use: the synthesis
        solver works on the classes' coordinates instead)."""
        if self._cls_of is None:
            from .abstraction import subgrid_strides

            stride = subgrid_strides(self.counts, np.flatnonzero(self.dep_mask).tolist())
            self._cls_of = grid_index(self.counts, stride)
        return self._cls_of

    @property
    def ccls_of(self):
        """(N,) int32: every cell's cost class (built on first use: the
        synthesis solver reads :meth:`cost_classes_internal` instead)."""
        if self._ccls_of is None:
            self._ccls_of = grid_index(self.counts, self.cost_stride)
        return self._ccls_of

    def cost_classes_internal(self):
        """The cost classes of the cells in the box solver's internal layout,
        in two parts: (T + C,) int32 (:func:`packed_cost_classes`)."""
        dep, trans = self.layout()[:2]
        return packed_cost_classes(self.counts, self.cost_stride, dep, trans)

    @property
    def cellco(self):
        """(N, d) int32: every cell's grid indices (built on first use: the
        synthesis solver does without them)."""
        if self._cellco is None:
            from .abstraction import subgrid_coords

            self._cellco = subgrid_coords(self.counts, range(len(self.counts)), np.int32)
        return self._cellco

    @property
    def n_cells(self):
        return int(np.prod(self.counts))

    def system(self):
        """The kernels' system tuple (see :mod:`symctl.kernels.boxes`), built once:
        it includes the factored predecessors.  The window table of the local
        repair (:meth:`reach`) is built with it: both serve every insertion
        into a controller that is operating."""
        if self._system is None:
            self.reach()
            from .kernels.codes import BOX
            from .kernels.compiled import get

            KB, KI = get("boxes"), get("inverse")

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
            self._system = (BOX, nu, self.n_cells, self.counts, self.periodic, self.strides,
                            self.cls_of, self.cls_coords, self.dep_mask, self.off_lo, self.ext,
                            self.valid, inv_ptr, inv_k, dptr, delta, ylo, yhi, self.ccls_of,
                            self.cost, _I64, _I64, _I64, _I64, _F64, maxsucc, maxpred,
                            self.cellco)
        return self._system

    #: Most classes for which :meth:`reach` builds its table.
    REACH_CLASSES = 4096

    def reach(self):
        """The window of every successor box, and which inputs reach where in it.

        Returns ``(lo, hi, tab)``, built once: every available successor box
        of a cell ``j`` lies in ``j + lo .. j + hi`` ((d,) int64 each), and
        bit ``u`` of ``tab[k, w]`` ((C, W) uint64, ``W`` the window's volume,
        ``w`` row-major in it) is set when the box of class ``k`` under ``u``
        holds the offset ``lo + w``.  Empty arrays where the table does not
        pay or does not apply (more than :data:`REACH_CLASSES` classes, more
        than 64 inputs, a window larger than the boxes of all inputs
        together, or one that wraps around a periodic dimension): the local
        repair's kernels then walk the predecessors input by input
        (:func:`symctl.kernels.insertion.affected_region`,
        :func:`symctl.kernels.repair.repair_box`)."""
        if self._reach is None:
            self._reach = (_I64, _I64, np.zeros((0, 0), np.uint64))
            C, nu, d = self.off_lo.shape
            ok = self.valid.astype(bool)
            if C > self.REACH_CLASSES or nu > 64 or not ok.any():
                return self._reach
            # offsets in periodic dimensions as the representative nearest 0
            # (a box written several periods away is the same box)
            n = self.counts.astype(np.int64)
            per = self.periodic.astype(bool)
            norm = self.off_lo.astype(np.int64)
            norm = np.where(per, (norm + n // 2) % n - n // 2, norm)
            lo, hi = norm[ok].min(axis=0), (norm + self.ext - 1)[ok].max(axis=0)
            shape = hi - lo + 1
            per_input = float(np.prod(self.ext[ok].astype(np.float64), axis=1).mean()) * nu
            if (np.any(per & (shape >= n))
                    or float(np.prod(shape.astype(np.float64))) > per_input):
                return self._reach
            tab = np.zeros((C, *shape), dtype=np.uint64)
            for k, u in zip(*np.nonzero(ok)):
                a = norm[k, u] - lo
                sl = tuple(slice(int(a[i]), int(a[i] + self.ext[k, u, i])) for i in range(d))
                tab[k][sl] |= np.uint64(1) << np.uint64(u)
            self._reach = (lo, hi, tab.reshape(C, -1))
        return self._reach

    # -- the box solver's internal layout (symctl.kernels.boxsolve)
    def layout(self):
        """The box solver's tables, built once: ``(dep, trans, off_n, ext_n,
        vol, inv_ptr, inv_k)`` (see :mod:`symctl.kernels.boxsolve`)."""
        if self._layout is None:
            from .kernels.compiled import get

            KS, KI = get("boxsolve"), get("inverse")

            dep = np.flatnonzero(self.dep_mask).astype(np.int64)
            trans = np.flatnonzero(self.dep_mask == 0).astype(np.int64)
            inv_ptr, inv_k = KI.build_inverse(self.counts, self.periodic, dep, self.cls_coords,
                                             self.off_lo, self.ext, self.valid)
            off_n, ext_n, vol = KS.box_tables(self.counts, self.periodic, self.dep_mask,
                                              self.cls_coords, self.off_lo, self.ext, self.valid)
            self._layout = (dep, trans, off_n, ext_n, vol, inv_ptr, inv_k)
        return self._layout

    def _perm(self):
        dep, trans = self.layout()[:2]
        return np.concatenate([dep, trans])

    def to_internal(self, a):
        """A per-cell array in the box solver's internal cell order (a copy):
        row-major over the dimensions the dynamics read, then the others."""
        perm = self._perm()
        a = np.asarray(a).reshape(tuple(self.counts))
        return np.ascontiguousarray(a.transpose(perm)).reshape(-1)

    def from_internal(self, a):
        """Inverse of :meth:`to_internal`."""
        perm = self._perm()
        a = np.asarray(a).reshape(tuple(self.counts[perm]))
        return np.ascontiguousarray(a.transpose(np.argsort(perm))).reshape(-1)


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
            from .kernels.codes import CSR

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


#: Solver engines: ``"auto"`` (box abstractions: :mod:`symctl.kernels.boxsolve`;
#: explicit systems: :mod:`symctl.kernels.dijkstra`) and ``"legacy"`` (always
#: :mod:`symctl.kernels.dijkstra`, the generic kernel of local repairs).
ENGINES = ("auto", "legacy")


def solve(arr, target, obstacle, progress=None, engine="auto"):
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
    engine : {"auto", "legacy"}
        Which kernel computes the values (:data:`ENGINES`); every engine gives
        the same values, to the last bit, and the same inputs.

    Returns
    -------
    Policy
        Inputs by the rule of :func:`canonical_inputs`.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, not {engine!r}")
    obstacle = np.asarray(obstacle, bool)
    tgt = np.asarray(target, bool) & ~obstacle
    N = tgt.shape[0]
    free = ~tgt & ~obstacle
    n_free = int(np.count_nonzero(free))  # (the progress total)
    prog = progress_array()
    if engine == "auto" and isinstance(arr, BoxArrays):
        from .kernels.compiled import get

        dijkstra_box = get("boxsolve", N * arr.off_lo.shape[1], progress is not None).dijkstra_box

        dep, trans, off_n, ext_n, vol, inv_ptr, inv_k = arr.layout()
        state = np.zeros(N, dtype=np.uint8)
        state[~obstacle] = 1
        state[tgt] = 2
        state_i = arr.to_internal(state)
        del state, free  # (only the internal-order copy is read by the kernel)
        ccls_i = arr.cost_classes_internal()
        Vi = np.empty(N)
        cnt = np.empty(N * vol.shape[1], dtype=_counter_dtype(int(vol.max(initial=0))))
        run_kernel(lambda: dijkstra_box(arr.counts, arr.periodic, dep, trans, off_n, ext_n, vol,
                                        inv_ptr, inv_k, ccls_i, arr.cost, state_i, Vi, cnt, prog),
                   prog, n_free, progress, pairs=N * vol.shape[1])
        del cnt
        V = arr.from_internal(Vi)
    else:
        from .kernels.compiled import get

        nu = arr.off_lo.shape[1] if isinstance(arr, BoxArrays) else arr.n_inputs
        dijkstra = get("dijkstra", N * nu, progress is not None).dijkstra

        V = np.full(N, np.inf)
        V[tgt] = 0.0
        inp = np.full(N, NO_INPUT, dtype=np.int32)
        final = tgt.astype(np.uint8)
        cells = np.flatnonzero(free).astype(np.int64)
        final_list = np.flatnonzero(tgt).astype(np.int64)
        if final_list.size == 0 or final_list.size > cells.size:
            final_list = _I64
        S = arr.system()
        run_kernel(lambda: dijkstra(S, cells, final, final_list, V, inp, False, _I32, prog),
                   prog, cells.size, progress, pairs=N * nu)
    return Policy(V, canonical_inputs(arr, V, tgt, obstacle))


def _counter_dtype(vmax):
    """The smallest counter type that holds a box volume of ``vmax``."""
    for dt in (np.uint8, np.uint16, np.int32):
        if vmax <= np.iinfo(dt).max:
            return dt
    return np.int64


def canonical_inputs(arr, V, target, obstacle):
    """The controller's inputs as a function of the values alone.

    ``mu(x)`` is the smallest input index ``u`` whose pair attains the value
    exactly, ``g(x, u) + max_{y in F(x, u)} V(y) == V(x)`` (in floating
    point, as the solver computes it), over the available pairs;
    :data:`TARGET` on target cells, :data:`NO_INPUT` where ``V`` is infinite.
    Computing it needs only ``V``, so every solver (and a distributed one)
    gives the same controller.

    Parameters
    ----------
    arr : BoxArrays or CsrArrays
    V : ndarray (N,), float64
        The value function (the fixpoint of the module docstring).
    target, obstacle : ndarray (N,), bool

    Returns
    -------
    ndarray (N,), int32

    Raises
    ------
    RuntimeError
        When a cell with a finite value has no input that attains it (``V``
        is not the fixpoint: a bug).
    """
    from .kernels.compiled import get

    KS = get("boxsolve")
    obstacle = np.asarray(obstacle, bool)
    tgt = np.asarray(target, bool) & ~obstacle
    N = tgt.shape[0]
    state = np.zeros(N, dtype=np.uint8)
    state[~obstacle] = 1
    state[tgt] = 2
    V = np.asarray(V, dtype=np.float64)
    if isinstance(arr, BoxArrays):
        dep, trans, off_n, ext_n, vol = arr.layout()[:5]
        inp_i = np.empty(N, dtype=np.int32)
        bad = KS.canonical_box(arr.counts, arr.periodic, dep, trans, off_n, ext_n, vol,
                               arr.cls_coords, arr.cost_classes_internal(), arr.cost,
                               arr.to_internal(V), arr.to_internal(state), inp_i)
        inp = arr.from_internal(inp_i)
    else:
        inp = np.empty(N, dtype=np.int32)
        bad = KS.canonical_csr(arr.n_inputs, arr.succ_ptr, arr.succ, arr.cost, V, state, inp)
    if bad:
        raise RuntimeError(f"{bad} cells have a finite value that no input attains")
    return inp


# kept for readability at call sites
solve_boxes = solve
solve_finite = solve
