"""Block decomposition of a synthesis: plans, per-block abstraction and exact
local solves, boundary messages and the round loop.

The grid is cut into boxes of cells (*blocks*).  Each block builds its own
part of the abstraction (the factored boxes make that local: a block needs
only the classes of its own cells) and is solved exactly on its *window*
(the block plus the halo its successor boxes reach), with the halo values
held fixed (:func:`symctl.kernels.blocks.block_round`).  Rounds alternate
local solves with boundary exchanges until no value changes:

    V_0 = 0 on the target, inf elsewhere;
    V_{r+1} on block b = the least fixpoint of the Bellman operator on b
                         with the values V_r outside b held fixed.

With positive running costs the values only decrease, stay above the least
fixpoint ``V*`` and a round in which nothing changes is a fixpoint of the
whole operator, hence ``V*``: the values equal the in-process solve, bit for
bit (the same ``g + max`` of the same numbers).  Inputs follow one rule that
depends only on the final values: the smallest input index attaining
``min_u [g(x, u) + max_{y in F(x, u)} V(y)]``.  ``docs/distributed.md``
states the argument.

Nothing here imports dask: :func:`run_rounds` takes any executor with
``submit(fn, *args)`` and ``gather(futures)`` (:class:`LocalExecutor` runs the
blocks one after another in this process; :mod:`symctl.distributed` passes a
``dask.distributed.Client``).  Block states live where the executor keeps
them (on the workers); the caller holds only their futures, the windows and
the per-round statistics.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass, field

import numpy as np

from .abstraction import (class_boxes, cost_table, growth_radii, input_grid, subgrid_coords,
                          subgrid_strides)
from .errors import InputError, SynthesisError
from .grid import Grid
from .sets import region_mask

#: Values of the kernels' ``bpos`` codes (:mod:`symctl.kernels.blocks`).
HALO, OBSTACLE, TARGET = -1, -2, -3

_I64 = np.zeros(0, dtype=np.int64)
_I32 = np.zeros(0, dtype=np.int32)
_U8 = np.zeros(0, dtype=np.uint8)
_F64 = np.zeros(0, dtype=np.float64)


# --------------------------------------------------------------------- plans
@dataclass(frozen=True)
class BlockPlan:
    """How a grid (or the state list of a finite system) is cut into blocks.

    Attributes
    ----------
    kind : {"ode", "finite"}
    counts : tuple of int
        Cells per dimension (finite systems: ``(n_states,)``).
    periodic : tuple of bool
    bounds : tuple of tuple of int
        Per dimension the piece boundaries ``0 = b_0 < b_1 < ... < b_p = n``;
        ``(0, n)`` for a dimension that is not cut.
    names : tuple of str
        Dimension names (for reports).
    """

    kind: str
    counts: tuple
    periodic: tuple
    bounds: tuple
    names: tuple = ()

    @property
    def pieces(self):
        return tuple(len(b) - 1 for b in self.bounds)

    @property
    def n_blocks(self) -> int:
        return int(np.prod(self.pieces))

    @property
    def cut_dims(self):
        return tuple(i for i, p in enumerate(self.pieces) if p > 1)

    def block_index(self, b):
        """Piece index per dimension of block ``b`` (row-major over pieces)."""
        return tuple(int(v) for v in np.unravel_index(b, self.pieces))

    def block_range(self, b):
        """Index range ``[lo, hi)`` of block ``b`` per dimension: two (d,) int64."""
        ix = self.block_index(b)
        lo = np.array([self.bounds[i][ix[i]] for i in range(len(ix))], dtype=np.int64)
        hi = np.array([self.bounds[i][ix[i] + 1] for i in range(len(ix))], dtype=np.int64)
        return lo, hi

    def describe(self):
        """``'x3:2,x4:2'``-style text of the cut (``'none'`` for one block);
        uneven pieces show their boundary indices, ``'x4:2@39'``."""
        parts = []
        for i in self.cut_dims:
            t = f"{self.names[i] if self.names else i}:{self.pieces[i]}"
            if tuple(self.bounds[i]) != _even_bounds(self.counts[i], self.pieces[i]):
                t += "@" + "/".join(str(b) for b in self.bounds[i][1:-1])
            parts.append(t)
        return ",".join(parts) or "none"


def parse_cut(text, names):
    """``--cut`` text -> {dim: pieces, None or tuple of floats}: ``'x3,x4'``
    (pieces chosen to reach the block count), ``'x3:2,x4:4'`` (pieces), or
    ``'x4=13'`` / ``'x4=9/13'`` (cuts at these state values, snapped to the
    nearest cell face)."""
    out = {}
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        if "=" in part:
            name, _, vals = part.partition("=")
            if name not in names:
                raise InputError(f"--cut {text!r}: unknown state {name!r}; the states are "
                                 + ", ".join(names))
            try:
                at = tuple(float(v) for v in vals.split("/"))
            except ValueError:
                raise InputError(f"--cut {text!r}: {name}=V1/V2/...: the values must be "
                                 "numbers") from None
            out[names.index(name)] = at
            continue
        name, sep, p = part.partition(":")
        if name not in names:
            raise InputError(f"--cut {text!r}: unknown state {name!r}; the states are "
                             + ", ".join(names))
        i = names.index(name)
        if i in out:
            raise InputError(f"--cut {text!r}: {name} named twice")
        if sep:
            if not p.isdigit() or int(p) < 1:
                raise InputError(f"--cut {text!r}: pieces of {name} must be a positive integer")
            out[i] = int(p)
        else:
            out[i] = None
    if not out:
        raise InputError(f"--cut {text!r}: name at least one state, e.g. --cut x3,x4")
    return out


def _factor(n):
    f, p = [], 2
    while n > 1:
        while n % p == 0:
            f.append(p)
            n //= p
        p += 1
    return f


def _even_bounds(n, p):
    return tuple(int(round(n * k / p)) for k in range(p + 1))


def target_coverage(grid, targets):
    """Per dimension, the fraction of its indices whose slice holds a target
    cell (the union of the inner cells of the target boxes; their conditions
    and the measurement error are ignored: a heuristic): (d,) float64."""
    d = grid.ndim
    hit = [np.zeros(int(n), dtype=bool) for n in grid.counts]
    for box in targets:
        bounds = box.bounds if hasattr(box, "bounds") else box
        per = [grid._interval_cells(i, lo, hi, True) for i, (lo, hi) in enumerate(bounds)]
        if all(len(p) for p in per):
            for i in range(d):
                hit[i][per[i]] = True
    return np.array([h.mean() for h in hit])


def estimate_reach(spec, grid, sample=2048):
    """Largest successor reach per dimension, in cells, over a sample of the
    classes (for choosing a cut; each block computes its exact halo):
    (d,) int64."""
    U = input_grid(spec.inputs)
    radius = growth_radii(spec, grid, U)
    dep = sorted(spec.f_deps)
    n_class = int(np.prod([grid.counts[i] for i in dep])) if dep else 1
    pick = np.unique(np.linspace(0, n_class - 1, min(sample, n_class)).astype(np.int64))
    sub = [int(grid.counts[i]) for i in dep]
    coords = np.zeros((pick.size, grid.ndim), dtype=np.int64)
    if dep:
        cc = np.array(np.unravel_index(pick, sub))
        for row, i in enumerate(dep):
            coords[:, i] = cc[row]
    off, ext, valid, _ = class_boxes(spec, grid, U, radius, coords)
    if not valid.any():
        return np.zeros(grid.ndim, dtype=np.int64)
    lo = np.where(valid[..., None], off, 0).min(axis=(0, 1))
    hi = np.where(valid[..., None], off + ext - 1, 0).max(axis=(0, 1))
    return np.maximum(-np.minimum(lo, 0), np.maximum(hi, 0)).astype(np.int64)


def plan_blocks(spec, n_blocks, cut=None):
    """Choose how to cut a spec's grid into ``n_blocks`` blocks.

    The heuristic (``docs/distributed.md``): values grow away from the
    target, so a cut across that direction makes the rounds serial (only the
    block next to the wavefront has work).  A dimension along which the
    target extends gives every block a piece of the target from round 1.
    Each prime factor of ``n_blocks`` goes to the dimension with the best
    score ``coverage - 2 * reach * pieces / count`` (coverage: the fraction
    of the dimension's indices that hold target cells; reach: the successor
    boxes' reach in cells, i.e. the halo width), among dimensions whose
    pieces stay at least ``2 * reach + 1`` cells wide.  Pieces are equal.

    Parameters
    ----------
    spec : OdeSpec or FiniteSpec
    n_blocks : int
    cut : dict, optional
        ``{dim: pieces or None}`` (:func:`parse_cut`): only these dimensions
        are cut; given piece counts are kept, the others chosen to reach
        ``n_blocks`` (which is then the product).

    Returns
    -------
    BlockPlan
    """
    if n_blocks < 1:
        raise InputError("--blocks must be at least 1")
    if spec.kind == "finite":
        n = spec.n_states
        if cut:
            raise InputError("--cut applies to grids (kind: ode); a finite system is cut "
                             "into ranges of states")
        p = min(n_blocks, n)
        return BlockPlan("finite", (n,), (False,), (_even_bounds(n, p),), ("state",))
    grid = Grid.from_states(spec.states)
    d = grid.ndim
    counts = [int(c) for c in grid.counts]
    pieces = [1] * d
    cov = target_coverage(grid, spec.targets)
    reach = estimate_reach(spec, grid)
    allowed = list(range(d))
    at = {}
    if cut:
        for i, p in list(cut.items()):
            if isinstance(p, tuple):
                idx = sorted({int(round((v - grid.lower[i]) / grid.width[i])) for v in p})
                idx = [j for j in idx if 0 < j < counts[i]]
                if not idx:
                    raise InputError(f"--cut: {grid.names[i]}={'/'.join(f'{v:g}' for v in p)} "
                                     f"does not cut the grid (it spans [{grid.lower[i]:g}, "
                                     f"{grid.upper[i]:g}])")
                at[i] = (0, *idx, counts[i])
                cut = {**cut, i: len(idx) + 1}
        allowed = sorted(cut)
        fixed = {i: p for i, p in cut.items() if p is not None}
        for i, p in fixed.items():
            if p > counts[i]:
                raise InputError(f"--cut: {grid.names[i]} has {counts[i]} cells, cannot cut it "
                                 f"into {p} pieces")
            pieces[i] = p
        free = [i for i in allowed if i not in fixed]
        prod = int(np.prod(pieces))
        if not free:
            n_blocks = prod
        elif n_blocks % prod:
            raise InputError(f"--blocks {n_blocks} is not a multiple of the {prod} pieces "
                             "given in --cut")
        allowed = free
        rest = n_blocks // prod if free else 1
    else:
        rest = n_blocks
    for f in sorted(_factor(rest), reverse=True):
        best, best_score = None, None
        for i in allowed:
            p = pieces[i] * f
            if counts[i] // p < 1:
                continue
            wide = counts[i] // p >= 2 * int(reach[i]) + 1
            score = (1 if wide else 0, cov[i] - 2.0 * reach[i] * p / counts[i], counts[i])
            if best_score is None or score > best_score:
                best, best_score = i, score
        if best is None:
            raise InputError(f"cannot cut the grid ({'x'.join(map(str, counts))} cells) into "
                             f"{n_blocks} blocks along "
                             + ", ".join(grid.names[i] for i in allowed))
        pieces[best] *= f
    bounds = tuple(at[i] if i in at else _even_bounds(counts[i], pieces[i]) for i in range(d))
    return BlockPlan("ode", tuple(counts), tuple(bool(p) for p in grid.periodic), bounds,
                     tuple(grid.names))


# ------------------------------------------------------------------- windows
@dataclass(frozen=True)
class Window:
    """Where a block's window lies in the global grid (small, picklable).

    BOX: window cell with window indices ``l`` is the global cell
    ``(l + wlo) mod n`` per dimension (no wrap where the window does not
    cover a periodic dimension whole).  CSR: ``gids`` lists the window's
    states (the block's states first, then its halo, sorted).
    """

    kind: str
    wlo: tuple = ()
    wn: tuple = ()
    wper: tuple = ()
    blo: tuple = ()
    bhi: tuple = ()
    lo: tuple = ()
    hi: tuple = ()
    gids: np.ndarray = None

    @property
    def size(self) -> int:
        if self.kind == "finite":
            return int(self.gids.shape[0])
        return int(np.prod(self.wn))

    def local_of_global(self, gco, counts, periodic):
        """Window flat index of global cells (``gco`` (d, M) int64 indices),
        ``-1`` outside the window: (M,) int64.  (BOX only.)"""
        d = len(self.wn)
        flat = np.zeros(gco.shape[1], dtype=np.int64)
        ok = np.ones(gco.shape[1], dtype=bool)
        stride = 1
        for i in range(d - 1, -1, -1):
            n = int(counts[i])
            li = gco[i] - self.wlo[i]
            if periodic[i]:
                li = np.mod(li, n)
            ok &= (li >= 0) & (li < self.wn[i])
            flat += li * stride
            stride *= int(self.wn[i])
        return np.where(ok, flat, -1)


def _range_overlap(lo, hi, wlo, wn, n, periodic):
    """Number of indices in ``[lo, hi)`` that the window ``[wlo, wlo + wn)``
    (mod ``n`` when periodic) contains."""
    if periodic:
        cells = np.mod(np.arange(lo, hi), n)
        rel = np.mod(cells - wlo, n)
        return int((rel < wn).sum())
    a, b = max(lo, wlo), min(hi, wlo + wn)
    return max(0, b - a)


def boundary_cells(plan, windows):
    """Cells of each block that lie in another block's window, summed over
    ordered pairs (a cell in two windows counts twice), and the senders of
    each block: (int, list of list of int)."""
    B = plan.n_blocks
    senders = [[] for _ in range(B)]
    total = 0
    for n in range(B):
        wn_ = windows[n]
        for b in range(B):
            if b == n:
                continue
            if plan.kind == "finite":
                lo, hi = plan.block_range(b)
                g = wn_.gids
                c = int(((g >= lo[0]) & (g < hi[0])).sum())
            else:
                lo, hi = plan.block_range(b)
                c = 1
                for i in range(len(plan.counts)):
                    c *= _range_overlap(int(lo[i]), int(hi[i]), wn_.wlo[i], wn_.wn[i],
                                        plan.counts[i], plan.periodic[i])
                    if c == 0:
                        break
            if c:
                senders[n].append(b)
                total += c
    return total, senders


# -------------------------------------------------------------- block states
_SPECS = {}


def _spec(spec_text):
    """The parsed spec of ``spec_text`` (cached per process)."""
    key = hash(spec_text)
    s = _SPECS.get(key)
    if s is None or s.text != spec_text:
        from .spec import load_spec

        s = load_spec(spec_text, source="(distributed spec)")
        _SPECS.clear()
        _SPECS[key] = s
    return s


@dataclass
class BlockState:
    """One block: its local system and its values (lives on a worker).

    Successive rounds return new ``BlockState`` objects that share the
    arrays (values, inputs, counters) and update them in place: values only
    decrease, so a message read from an older round's object that sees newer
    values still carries upper bounds of ``V*`` (``docs/distributed.md``).
    """

    b: int
    plan: BlockPlan
    window: Window
    L: tuple
    bpos: np.ndarray
    V: np.ndarray
    inp: np.ndarray
    reached: np.ndarray
    counter: np.ndarray
    gmin: np.ndarray
    cellco: np.ndarray
    classes: dict
    n_cells: int
    n_solve: int
    rounds: int = 0
    changed: np.ndarray = field(default_factory=lambda: _I64)
    work: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=np.int64))
    received_bytes: int = 0
    received_cells: int = 0
    seconds: float = 0.0

    def shallow(self):
        """A new round's object sharing the arrays."""
        new = BlockState(**{k: getattr(self, k) for k in self.__dataclass_fields__})
        new.work = self.work.copy()
        return new

    # ------------------------------------------------------------ geometry
    def global_ids(self, local):
        """Global flat cell ids of window cells: (M,) int64."""
        w = self.window
        local = np.asarray(local, dtype=np.int64)
        if w.kind == "finite":
            return w.gids[local]
        counts = self.plan.counts
        flat = np.zeros(local.shape[0], dtype=np.int64)
        for i in range(len(counts)):  # one column at a time (memory)
            gi = self.cellco[local, i].astype(np.int64) + w.wlo[i]
            if self.plan.periodic[i]:
                gi = np.mod(gi, counts[i])
            flat *= counts[i]
            flat += gi
        return flat

    def block_cells(self):
        """Window ids of the block's own cells (row-major order): (M,) int64."""
        w = self.window
        if w.kind == "finite":
            return np.arange(self.n_cells, dtype=np.int64)
        d = len(w.wn)
        flat = np.zeros((1,) * d, dtype=np.int64)
        stride = 1
        for i in range(d - 1, -1, -1):
            shape = [1] * d
            shape[i] = w.bhi[i] - w.blo[i]
            flat = flat + (np.arange(w.blo[i], w.bhi[i], dtype=np.int64) * stride).reshape(shape)
            stride *= w.wn[i]
        return flat.reshape(-1)


def _box_block(spec, plan, b):
    """Set up block ``b`` of a grid: local abstraction, window, arrays."""
    from .kernels import boxes as KB
    from .kernels import inverse as KI

    grid = Grid.from_states(spec.states)
    d = grid.ndim
    counts = grid.counts.astype(np.int64)
    per = grid.periodic
    U = input_grid(spec.inputs)
    nu = U.shape[0]
    radius = growth_radii(spec, grid, U)
    lo, hi = plan.block_range(b)
    dep = np.array(sorted(spec.f_deps), dtype=np.int64)
    dep_mask = np.zeros(d, dtype=np.uint8)
    dep_mask[dep] = 1
    # the block's classes: its index ranges in the dependent dimensions
    brange = [np.arange(lo[i], hi[i]) for i in range(d)]
    cls_rng = [brange[i] if dep_mask[i] else np.zeros(1, dtype=np.int64) for i in range(d)]
    mesh = np.meshgrid(*cls_rng, indexing="ij")
    gcoords = np.stack([m.reshape(-1) for m in mesh], axis=1).astype(np.int64)
    off, ext, valid, radius = class_boxes(spec, grid, U, radius, gcoords)
    # halo: the largest reach of the block's pairs
    if valid.any():
        rlo = np.minimum(np.where(valid[..., None], off, 0).min(axis=(0, 1)), 0)
        rhi = np.maximum(np.where(valid[..., None], off + ext - 1, 0).max(axis=(0, 1)), 0)
    else:
        rlo = rhi = np.zeros(d, dtype=np.int64)
    wlo = np.zeros(d, dtype=np.int64)
    wn = np.zeros(d, dtype=np.int64)
    wper = np.zeros(d, dtype=np.uint8)
    for i in range(d):
        a, z = int(lo[i] + rlo[i]), int(hi[i] - 1 + rhi[i])
        if per[i]:
            if z - a + 1 >= counts[i]:
                wlo[i], wn[i], wper[i] = lo[i], counts[i], 1
            else:
                wlo[i], wn[i] = a, z - a + 1
        else:
            a, z = max(a, 0), min(z, int(counts[i]) - 1)
            wlo[i], wn[i] = a, z - a + 1
    blo = lo - wlo
    bhi = blo + (hi - lo)
    wstr = np.ones(d, dtype=np.int64)
    for i in range(d - 2, -1, -1):
        wstr[i] = wstr[i + 1] * wn[i + 1]
    Nw = int(np.prod(wn))
    # local classes: the window's sub-grid of the dependent dimensions
    cstr = subgrid_strides(wn, dep)
    cls_coords = subgrid_coords(wn, dep)
    nc = cls_coords.shape[0]
    l_off = np.zeros((nc, nu, d), dtype=np.int32)
    l_ext = np.zeros((nc, nu, d), dtype=np.int32)
    l_valid = np.zeros((nc, nu), dtype=np.uint8)
    lcoords = gcoords - wlo[None, :]
    for i in range(d):
        if per[i]:
            lcoords[:, i] = np.mod(lcoords[:, i], counts[i])
    lcoords[:, dep_mask == 0] = 0
    lidx = (lcoords * cstr[None, :]).sum(axis=1)
    l_off[lidx] = off
    l_ext[lidx] = ext
    l_valid[lidx] = valid
    # costs: the window's sub-grid of the cost dimensions, the block's part
    cdims = np.array(sorted(spec.cost_deps), dtype=np.int64)
    cmask = np.zeros(d, dtype=bool)
    cmask[cdims] = True
    crng = [brange[i] if cmask[i] else np.zeros(1, dtype=np.int64) for i in range(d)]
    cmesh = np.meshgrid(*crng, indexing="ij")
    ccoords = np.stack([m.reshape(-1) for m in cmesh], axis=1).astype(np.int64)
    cost = cost_table(spec, grid, U, ccoords)
    ccstr = subgrid_strides(wn, cdims)
    ncc = int(np.prod([wn[i] for i in cdims])) if len(cdims) else 1
    l_cost = np.ones((ncc, nu), dtype=np.float64)
    lc = ccoords - wlo[None, :]
    for i in range(d):
        if per[i]:
            lc[:, i] = np.mod(lc[:, i], counts[i])
    lc[:, ~cmask] = 0
    l_cost[(lc * ccstr[None, :]).sum(axis=1)] = cost
    # window cells: indices, sets, codes
    wg = []
    for i in range(d):
        g = wlo[i] + np.arange(wn[i])
        wg.append(np.mod(g, counts[i]) if per[i] else g)
    cellco = np.ascontiguousarray(np.indices(tuple(int(n) for n in wn), dtype=np.int32)
                                  .reshape(d, -1).T)
    z = spec.measurement_error
    tgt = region_mask(grid, spec.targets, True, margin=z, index=wg)
    obs = region_mask(grid, spec.obstacles, False, margin=z, index=wg)
    classes_raw_tgt = np.packbits(tgt)
    tgt &= ~obs
    inblock = np.ones(Nw, dtype=bool)
    for i in range(d):
        inblock &= (cellco[:, i] >= blo[i]) & (cellco[:, i] < bhi[i])
    bpos = np.full(Nw, HALO, dtype=np.int32)
    solve = inblock & ~tgt & ~obs
    bpos[solve] = np.arange(int(solve.sum()), dtype=np.int32)
    bpos[obs] = OBSTACLE
    bpos[tgt] = TARGET
    V = np.full(Nw, np.inf)
    V[tgt] = 0.0
    inp = np.full(Nw, -1, dtype=np.int32)
    # the window's predecessor index (the kernels of the in-process solver)
    counts_w = wn.astype(np.int64)
    inv_ptr, inv_k = KI.build_inverse(counts_w, wper, dep, cls_coords, l_off, l_ext, l_valid)
    dptr, delta, ylo, yhi = KI.build_inverse_deltas(counts_w, wper, wstr, dep_mask, cls_coords,
                                                    l_off, l_ext, inv_ptr, inv_k)
    per_qu = dptr[inv_ptr[1:]] - dptr[inv_ptr[:-1]]
    maxpred = int(per_qu.max()) if per_qu.size else 1
    maxsucc = int(KB.max_box_volume(l_ext))
    Mb = int(solve.sum())
    ctype = np.int16 if maxsucc < np.iinfo(np.int16).max else np.int32
    counter = np.zeros(Mb * nu, dtype=ctype)
    L = (0, nu, Nw, Mb, counts_w, wper, wstr, blo.astype(np.int64), bhi.astype(np.int64),
         dep_mask, cstr, ccstr, cls_coords, l_off, l_ext, l_valid, l_cost, inv_ptr, inv_k, dptr,
         delta, ylo, yhi, cellco, _I64, _I64, _I64, _I64, _F64, maxsucc, maxpred)
    win = Window("ode", tuple(int(v) for v in wlo), tuple(int(v) for v in wn),
                 tuple(int(v) for v in wper), tuple(int(v) for v in blo),
                 tuple(int(v) for v in bhi), tuple(int(v) for v in lo), tuple(int(v) for v in hi))
    # transitions of the block's cells (as synthesis.count_transitions counts them)
    o64, e64 = off.astype(np.int64), ext.astype(np.int64)
    ok = np.ones(off.shape[:2], dtype=np.int64) * valid
    for i in range(d):
        if per[i]:
            nn = 1 if dep_mask[i] else int(hi[i] - lo[i])
        elif dep_mask[i]:
            c = gcoords[:, i][:, None]
            nn = ((c + o64[..., i] >= 0) & (c + o64[..., i] + e64[..., i] <= counts[i]))
        else:
            a_ = np.maximum(lo[i], -o64[..., i])
            z_ = np.minimum(hi[i], counts[i] - o64[..., i] - e64[..., i] + 1)
            nn = np.clip(z_ - a_, 0, None)
        ok = ok * nn
    n_trans = int((ok * np.prod(e64, axis=2)).sum())
    classes = {"gcoords": gcoords, "off_lo": off, "ext": ext, "valid": valid, "transitions": n_trans,
               "ccoords": ccoords, "cost": cost, "any_valid": bool(valid.any()),
               "dep_mask": dep_mask.astype(bool), "cost_mask": cmask,
               "target_bits": classes_raw_tgt, "radius": radius}
    return BlockState(b=b, plan=plan, window=win, L=L, bpos=bpos, V=V, inp=inp,
                      reached=np.zeros(Nw, dtype=np.uint8), counter=counter,
                      gmin=np.full(Mb, np.inf), cellco=cellco, classes=classes,
                      n_cells=int(inblock.sum()), n_solve=Mb)


def _csr_block(spec, plan, b):
    """Set up block ``b`` of a finite system: local successor lists."""
    nu = spec.n_inputs
    lo, hi = (int(v[0]) for v in plan.block_range(b))
    Mb = hi - lo
    ptr = np.asarray(spec.succ_ptr, dtype=np.int64)
    a, z = ptr[lo * nu], ptr[hi * nu]
    gsucc = np.asarray(spec.succ[a:z], dtype=np.int64)
    lptr = ptr[lo * nu:hi * nu + 1] - a
    outside = np.unique(gsucc[(gsucc < lo) | (gsucc >= hi)])
    gids = np.concatenate([np.arange(lo, hi, dtype=np.int64), outside])
    Nw = gids.shape[0]
    inb = (gsucc >= lo) & (gsucc < hi)
    lsucc = np.where(inb, gsucc - lo, Mb + np.searchsorted(outside, gsucc))
    cost = np.asarray(spec.cost[lo * nu:hi * nu], dtype=np.float64)
    # predecessors of each window cell under each input (block states only)
    lens = np.diff(lptr)
    pair = np.repeat(np.arange(Mb * nu, dtype=np.int64), lens)
    key = lsucc * nu + pair % nu
    order = np.argsort(key, kind="stable")
    pred_x = (pair // nu)[order]
    pred_ptr = np.zeros(Nw * nu + 1, dtype=np.int64)
    np.cumsum(np.bincount(key, minlength=Nw * nu), out=pred_ptr[1:])
    tg = np.asarray(spec.targets, bool)[gids]
    ob = np.asarray(spec.obstacles, bool)[gids]
    raw_tgt = np.packbits(tg)
    tg &= ~ob
    bpos = np.full(Nw, HALO, dtype=np.int32)
    solve = np.zeros(Nw, dtype=bool)
    solve[:Mb] = ~tg[:Mb] & ~ob[:Mb]
    bpos[solve] = np.flatnonzero(solve).astype(np.int32)
    bpos[ob] = OBSTACLE
    bpos[tg] = TARGET
    V = np.full(Nw, np.inf)
    V[tg] = 0.0
    maxsucc = int(lens.max()) if lens.size else 1
    maxpred = int(np.diff(pred_ptr).max()) if Nw * nu else 1
    ctype = np.int16 if maxsucc < np.iinfo(np.int16).max else np.int32
    e2 = np.zeros((0, 0), dtype=np.int64)
    L = (1, nu, Nw, Mb, np.zeros(1, np.int64), np.zeros(1, np.uint8), np.ones(1, np.int64),
         np.zeros(1, np.int64), np.ones(1, np.int64), np.zeros(1, np.uint8),
         np.zeros(1, np.int64), np.zeros(1, np.int64), e2, np.zeros((0, 0, 0), np.int32),
         np.zeros((0, 0, 0), np.int32), np.zeros((0, 0), np.uint8), np.zeros((0, 0)), _I64,
         _I32, _I64, _I64, e2, e2, np.zeros((0, 0), np.int32), lptr, lsucc, pred_ptr, pred_x,
         cost, maxsucc, maxpred)
    win = Window("finite", lo=(lo,), hi=(hi,), gids=gids)
    return BlockState(b=b, plan=plan, window=win, L=L, bpos=bpos, V=V,
                      inp=np.full(Nw, -1, dtype=np.int32), reached=np.zeros(Nw, dtype=np.uint8),
                      counter=np.zeros(Mb * nu, dtype=ctype), gmin=np.full(Mb, np.inf),
                      cellco=np.zeros((Nw, 0), dtype=np.int32),
                      classes={"target_bits": raw_tgt, "transitions": int(lptr[-1])},
                      n_cells=Mb,
                      n_solve=int(solve.sum()))


#: A later round that does more work than this fraction of the block's round 1
#: (predecessor entries plus scanned box cells) stops, and the block is solved
#: afresh with its current halo: a round of decreases costs at most about
#: (1 + REDO_AFTER) times a fresh solve.
REDO_AFTER = 0.25
#: ... but never below this much work.
REDO_MIN = 1 << 16


def _round(st, first, seeds):
    import time

    from .kernels.blocks import block_round

    t0 = time.perf_counter()
    stats = np.zeros(5, dtype=np.int64)
    budget = -1 if first else max(int(REDO_AFTER * st.classes.get("first_work", 0)), REDO_MIN)
    ch = block_round(st.L, first, st.bpos, st.V, st.inp, st.reached, st.counter, st.gmin,
                     np.ascontiguousarray(seeds, dtype=np.int64), stats, budget)
    if stats[4]:
        # too many decreases: solve the block afresh, given the current halo
        solve = st.bpos >= 0
        st.V[solve] = np.inf
        st.inp[solve] = -1
        st.reached[:] = 0
        st.counter[:] = 0
        st.classes["redos"] = st.classes.get("redos", 0) + 1
        s2 = np.zeros(5, dtype=np.int64)
        ch = block_round(st.L, True, st.bpos, st.V, st.inp, st.reached, st.counter, st.gmin,
                         _I64, s2, -1)
        stats[:4] += s2[:4]
    elif first:
        st.classes["first_work"] = int(stats[0] + stats[1])
    st.changed = ch
    st.work = st.work + stats[:4]
    st.rounds += 1
    st.seconds += time.perf_counter() - t0
    return st


# ------------------------------------------------ task functions (picklable)
def start_block(spec_text, plan, b):
    """Build block ``b`` (its abstraction and window) and solve round 1."""
    spec = _spec(spec_text)
    st = _box_block(spec, plan, b) if plan.kind == "ode" else _csr_block(spec, plan, b)
    return _round(st, True, _I64)


def block_info(st):
    """What the driver needs to know of a block after a round (small)."""
    return {"b": st.b, "window": st.window, "changed": int(st.changed.shape[0]),
            "rounds": st.rounds, "work": st.work.tolist(), "cells": st.n_cells,
            "solve_cells": st.n_solve, "window_cells": int(st.V.shape[0]),
            "received_bytes": st.received_bytes, "received_cells": st.received_cells,
            "seconds": st.seconds, "any_valid": st.classes.get("any_valid", True),
            "transitions": st.classes.get("transitions", 0), "redos": st.classes.get("redos", 0),
            "radius": st.classes.get("radius")}


def outbox(st, win):
    """The cells of ``st`` that changed in its last round and lie in the
    window ``win`` of another block: (window ids in ``win``, values)."""
    ch = st.changed
    if ch.shape[0] == 0:
        return _I64, _F64
    gid = st.global_ids(ch)
    if win.kind == "finite":
        # the receiver's window: its own states, then its halo (sorted)
        mb = win.hi[0] - win.lo[0]
        halo = win.gids[mb:]
        if halo.shape[0] == 0:
            return _I64, _F64
        pos = np.minimum(np.searchsorted(halo, gid), halo.shape[0] - 1)
        ok = halo[pos] == gid
        return (mb + pos[ok]).astype(np.int64), st.V[ch[ok]].copy()
    gco = np.array(np.unravel_index(gid, st.plan.counts))
    loc = win.local_of_global(gco, st.plan.counts, st.plan.periodic)
    ok = loc >= 0
    return loc[ok], st.V[ch[ok]].copy()


def step_block(st, *msgs):
    """Apply the neighbours' messages (lower halo values) and solve a round."""
    new = st.shallow()
    seeds = []
    nbytes = ncells = 0
    for idx, val in msgs:
        nbytes += idx.nbytes + val.nbytes
        ncells += idx.shape[0]
        if idx.shape[0] == 0:
            continue
        lower = val < new.V[idx]
        if lower.any():
            ii = idx[lower]
            new.V[ii] = np.minimum(new.V[ii], val[lower])
            seeds.append(ii)
    new.received_bytes += nbytes
    new.received_cells += ncells
    seeds = np.unique(np.concatenate(seeds)) if seeds else _I64
    if seeds.shape[0] == 0:
        new.changed = _I64
        new.rounds += 1
        return new
    return _round(new, False, seeds)


def block_piece(st, a, z):
    """The block's results on the global cells ``a <= id < z``: (positions
    relative to ``a``, value, input, target, obstacle)."""
    cache = st.classes.get("_piece_ids")
    if cache is None:  # the block's cells sorted by global id, kept while the file is written
        cells = st.block_cells()
        gid = st.global_ids(cells)
        order = np.argsort(gid, kind="stable")
        cache = st.classes["_piece_ids"] = (cells[order], gid[order])
    cells, gid = cache
    lo_, hi_ = np.searchsorted(gid, a), np.searchsorted(gid, z)
    cells, gid = cells[lo_:hi_], gid[lo_:hi_]
    sel = np.ones(cells.shape[0], dtype=bool)
    cells, gid = cells[sel], gid[sel]
    code = st.bpos[cells]
    V = st.V[cells].copy()
    inp = st.inp[cells].copy()
    inp[code == TARGET] = -2
    inp[~np.isfinite(V)] = -1
    raw = np.unpackbits(st.classes["target_bits"], count=st.V.shape[0]).astype(bool)[cells]
    return gid - a, V, inp, raw, code == OBSTACLE


def class_piece(st, which, a, z):
    """Rows ``a <= k < z`` of the global class table (``which`` = "boxes"
    or "cost") that block ``st`` owns: (positions relative to ``a``, arrays).

    A class belongs to the block that holds it whose piece index is 0 in the
    cut dimensions the class does not depend on."""
    plan = st.plan
    ix = plan.block_index(st.b)
    spec_dims = st.classes
    if which == "boxes":
        co, dims_mask = spec_dims["gcoords"], spec_dims["dep_mask"]
    else:
        co, dims_mask = spec_dims["ccoords"], spec_dims["cost_mask"]
    for i in plan.cut_dims:
        if not dims_mask[i] and ix[i] != 0:
            return _I64, ()
    gstr = np.zeros(len(plan.counts), dtype=np.int64)
    acc = 1
    for i in range(len(plan.counts) - 1, -1, -1):
        if dims_mask[i]:
            gstr[i] = acc
            acc *= plan.counts[i]
    k = (co * gstr[None, :]).sum(axis=1)
    sel = (k >= a) & (k < z)
    if which == "boxes":
        arrs = (spec_dims["off_lo"][sel], spec_dims["ext"][sel], spec_dims["valid"][sel])
    else:
        arrs = (spec_dims["cost"][sel],)
    return k[sel] - a, arrs


# ------------------------------------------------------------------ executors
class _Done:
    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


class LocalExecutor:
    """Runs every task at once in this process (blocks one after another):
    the same round loop without a cluster, for tests and small problems."""

    def submit(self, fn, *args, **kwargs):
        return _Done(fn(*[a.value if isinstance(a, _Done) else a for a in args]))

    def gather(self, futures):
        return [f.value for f in futures]


# ------------------------------------------------------------------ the loop
@dataclass
class RoundReport:
    """What the rounds did (the JSON summary's ``distributed`` entry)."""

    blocks: int
    cut: str
    transitions: int
    rounds: int
    block_rounds: int
    boundary_cells: int
    bytes_exchanged: int
    cells_exchanged: int
    window_cells: int
    cells: int
    work: dict
    per_round: list

    def as_dict(self):
        return {"blocks": self.blocks, "cut": self.cut, "rounds": self.rounds,
                "block_rounds": self.block_rounds, "boundary_cells": self.boundary_cells,
                "bytes_exchanged": self.bytes_exchanged, "cells_exchanged": self.cells_exchanged,
                "window_cells": self.window_cells, "halo_ratio": self.window_cells / max(self.cells, 1),
                "work": self.work, "work_per_transition": self.work["pred_entries"]
                / max(self.transitions, 1), "per_round": self.per_round}


def run_rounds(spec_text, plan, ex, progress=None, submit_kw=None):
    """Solve the blocks of ``plan`` round by round until no value changes.

    Parameters
    ----------
    spec_text : str
    plan : BlockPlan
    ex : executor
        ``ex.submit(fn, *args, **submit_kw)`` -> future, ``ex.gather(futures)``.
    progress : callable, optional
        ``progress(round, changed_cells)`` after each round.

    Returns
    -------
    (list of futures of BlockState, list of dict, RoundReport)
        The blocks' final states (on the workers), their last infos, and
        the report.
    """
    kw = dict(submit_kw or {})
    B = plan.n_blocks
    sts = [ex.submit(start_block, spec_text, plan, b, **_kw(kw, "start", b)) for b in range(B)]
    infos = ex.gather([ex.submit(block_info, s, **_kw(kw, "info", b)) for b, s in enumerate(sts)])
    if plan.kind == "ode" and not any(i["any_valid"] for i in infos):
        raise SynthesisError("the dynamics are not finite at any cell and input: check the "
                             "dynamics expressions")
    windows = [i["window"] for i in infos]
    bcells, senders = boundary_cells(plan, windows)
    per_round = [{"round": 1, "blocks": B, "changed": sum(i["changed"] for i in infos)}]
    if progress:
        progress(1, per_round[-1]["changed"])
    block_rounds = B
    rounds = 1
    last = list(infos)
    while True:
        active = {b for b in range(B) if last[b]["changed"] > 0}
        todo = {}
        for n in range(B):
            srcs = [b for b in senders[n] if b in active]
            if not srcs:
                continue
            msgs = [ex.submit(outbox, sts[b], windows[n], **_kw(kw, "outbox", b)) for b in srcs]
            todo[n] = ex.submit(step_block, sts[n], *msgs, **_kw(kw, "step", n))
        if not todo:
            break
        rounds += 1
        block_rounds += len(todo)
        for n, f in todo.items():
            sts[n] = f
        got = ex.gather([ex.submit(block_info, todo[n], **_kw(kw, "info", n)) for n in todo])
        for n in range(B):
            last[n] = dict(last[n], changed=0)
        for i in got:
            last[i["b"]] = i
        per_round.append({"round": rounds, "blocks": len(todo),
                          "changed": sum(i["changed"] for i in got)})
        if progress:
            progress(rounds, per_round[-1]["changed"])
    work = np.sum([i["work"] for i in last], axis=0).tolist()
    rep = RoundReport(
        blocks=B, cut=plan.describe(), transitions=int(sum(i["transitions"] for i in infos)),
        rounds=rounds, block_rounds=block_rounds,
        boundary_cells=bcells, bytes_exchanged=int(sum(i["received_bytes"] for i in last)),
        cells_exchanged=int(sum(i["received_cells"] for i in last)),
        window_cells=int(sum(i["window_cells"] for i in last)),
        cells=int(sum(i["cells"] for i in last)),
        work={"pred_entries": work[0], "box_cells_scanned": work[1], "pops": work[2],
              "pair_evaluations": work[3], "fresh_solves": int(sum(i["redos"] for i in last)),
              "block_seconds": float(sum(i["seconds"] for i in last))},
        per_round=per_round)
    return sts, last, rep


def _kw(kw, what, b):
    if not kw:
        return {}
    out = dict(kw)
    if out.pop("keys", False):
        out["key"] = f"symctl-{what}-{b}-{uuid.uuid4().hex[:12]}"
    return out


def write_blocks(path, spec, plan, sts, ex, meta=None, progress=None, infos=None):
    """Write the controller file of a block solve, piece by piece.

    The file has the layout of :func:`symctl.artifact.save` (the same code
    lays it out); the per-cell datasets are filled in pieces of whole HDF5
    chunks, each piece gathered from the blocks (so the caller holds one
    piece at a time), the class tables likewise.  The temp file is renamed
    over ``path`` at the end: a failure leaves ``path`` untouched.

    ``infos`` are the blocks' last :func:`block_info` (their growth radii:
    the file's ``radius`` is the largest over the blocks, as over the classes
    in-process).

    Returns
    -------
    dict : ``inputs``, ``winning_cells``, ``target_cells``, ``obstacle_cells``.
    """
    from .abstraction import BoxAbstraction
    from .artifact import _RAW_CHUNK, Artifact, Deferred, save_blockwise
    from .solver import Controller, CsrArrays

    N = int(np.prod(plan.counts))
    B = len(sts)
    if spec.kind == "ode":
        grid = Grid.from_states(spec.states)
        U = input_grid(spec.inputs)
        nu, d = U.shape[0], grid.ndim
        dep = np.array(sorted(spec.f_deps), dtype=np.int64)
        cdims = np.array(sorted(spec.cost_deps), dtype=np.int64)
        n_class = int(np.prod([grid.counts[i] for i in dep])) if dep.size else 1
        ncc = int(np.prod([grid.counts[i] for i in cdims])) if cdims.size else 1
        ab = BoxAbstraction(grid=grid, inputs=U, dep_dims=dep,
                            off_lo=Deferred((n_class, nu, d), np.int32),
                            ext=Deferred((n_class, nu, d), np.int32),
                            valid=Deferred((n_class, nu), np.uint8), cost_dims=cdims,
                            cost=Deferred((ncc, nu), np.float64),
                            radius=_radius(spec, grid, U, infos),
                            measurement_error=spec.measurement_error)
        system = None
    else:
        ab, nu = None, spec.n_inputs
        system = CsrArrays.from_spec(spec)
    art = Artifact(kind=spec.kind, name=spec.name, spec_text=spec.text, abstraction=ab,
                   system=system, state_names=tuple(spec.state_names),
                   input_names=tuple(spec.input_names), target=Deferred((N,), bool),
                   obstacle=Deferred((N,), bool),
                   controller=Controller(Deferred((N,), np.float64), Deferred((N,), np.int32)),
                   meta=dict(meta or {}))

    summ = {"inputs": int(nu), "winning_cells": 0, "target_cells": 0, "obstacle_cells": 0}

    def fill(f):
        cuts = piece_bounds(N, B, _RAW_CHUNK)
        for t, (a, z) in enumerate(zip(cuts[:-1], cuts[1:])):
            V = np.full(z - a, np.inf)
            inp = np.full(z - a, -1, dtype=np.int32)
            tgt = np.zeros(z - a, dtype=bool)
            obs = np.zeros(z - a, dtype=bool)
            for pos, v, i, tg, ob in ex.gather([ex.submit(block_piece, s, a, z) for s in sts]):
                V[pos], inp[pos], tgt[pos], obs[pos] = v, i, tg, ob
            f["controller/value"][a:z] = V
            f["controller/input"][a:z] = inp.astype(f["controller/input"].dtype)
            f["sets/target"][a:z] = tgt.astype(np.uint8)
            f["sets/obstacle"][a:z] = obs.astype(np.uint8)
            summ["winning_cells"] += int(np.isfinite(V).sum())
            summ["target_cells"] += int((tgt & ~obs).sum())
            summ["obstacle_cells"] += int(obs.sum())
            if progress:
                progress(z, N)
        if spec.kind != "ode":
            return
        for which, n, names in (("boxes", n_class, ("off_lo", "ext", "valid")),
                                ("cost", ncc, ("cost",))):
            cuts = piece_bounds(n, B, 1 << 16)
            for a, z in zip(cuts[:-1], cuts[1:]):
                parts = ex.gather([ex.submit(class_piece, s, which, a, z) for s in sts])
                for nm_i, nm in enumerate(names):
                    ds = f[f"transitions/{nm}"]
                    buf = np.zeros((z - a,) + ds.shape[1:], dtype=ds.dtype)
                    seen = np.zeros(z - a, dtype=bool)
                    for pos, arrs in parts:
                        if pos.shape[0]:
                            buf[pos] = arrs[nm_i]
                            seen[pos] = True
                    if not seen.all():  # pragma: no cover - a bug in class ownership
                        raise RuntimeError(f"class table {nm}: rows {a}..{z} not all owned")
                    ds[a:z] = buf

    save_blockwise(path, art, fill)
    return summ


def _radius(spec, grid, U, infos):
    rs = [i["radius"] for i in (infos or ()) if i.get("radius") is not None]
    if not rs:
        return growth_radii(spec, grid, U)
    return np.max(np.stack(rs), axis=0)


def gather_controller(plan, sts, ex, n_cells=None):
    """The whole value function and inputs, assembled on the caller
    (tests and small problems; the CLI writes pieces, :func:`pieces`)."""
    N = int(np.prod(plan.counts))
    V = np.full(N, np.inf)
    inp = np.full(N, -1, dtype=np.int32)
    tgt = np.zeros(N, dtype=bool)
    obs = np.zeros(N, dtype=bool)
    for s in sts:
        pos, v, i, t, o = ex.gather([ex.submit(block_piece, s, 0, N)])[0]
        V[pos], inp[pos], tgt[pos], obs[pos] = v, i, t, o
    return V, inp, tgt, obs


def piece_bounds(n, n_pieces, align):
    """Piece boundaries over ``n`` entries: about ``n_pieces`` pieces whose
    starts are multiples of ``align`` (the HDF5 chunk length)."""
    step = max(align, int(math.ceil(n / max(n_pieces, 1) / align)) * align)
    return list(range(0, n, step)) + [n]
