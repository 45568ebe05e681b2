"""Block decomposition of a synthesis: plans, per-block abstraction and exact
local solves, boundary messages and the round loop.

The grid is cut into boxes of cells (*blocks*).  Each block builds its own
part of the abstraction (the factored boxes make that local: a block needs
only the classes of its own cells) and runs the box solver's Dijkstra on its
*window* (the block plus the halo its successor boxes reach), resumed round
after round (:func:`symctl.kernels.blocks.box_round`, ``csr_round``): a
round applies the halo values its neighbours sent, pops cells in value
order up to a value bound and a work budget (:class:`Schedule`), and sends
the popped cells that lie in other blocks' windows.  A halo value that
arrives below what the block has already popped takes the kernels' late
path, so the result stays exact.  The rounds end when every block's heap is
empty and nothing is in flight.

Every value is an upper bound of the least fixpoint ``V*`` and only
decreases; at the end the values are a fixpoint of the whole Bellman
operator, hence ``V*``: the values equal the in-process solve, bit for bit
(the same ``g + max`` of the same numbers), whatever the schedule.  Inputs
follow the in-process rule, which depends only on the final values: the
smallest input index attaining ``min_u [g(x, u) + max_{y in F(x, u)} V(y)]``
(:func:`finish_block`).  ``docs/distributed.md`` states the argument.

Nothing here imports dask: :func:`run_rounds` takes any executor with
``submit(fn, *args)`` and ``gather(futures)`` (:class:`LocalExecutor` runs the
blocks one after another in this process; :mod:`symctl.distributed` passes a
``dask.distributed.Client``).  Block states live where the executor keeps
them (on the workers); the caller holds only their futures, the windows and
the per-round statistics.
"""

from __future__ import annotations

import math
import time
import uuid
from dataclasses import dataclass

import numpy as np

from .abstraction import (class_boxes, cost_table, growth_radii, input_grid, subgrid_coords,
                          subgrid_strides)
from .errors import InputError, SynthesisError
from .grid import Grid
from .kernels import codes as KC
from .kernels.codes import N_STATS as KB_N_STATS
from .sets import region_mask
from .solver import packed_cost_classes


def _kernels(module):
    """The kernels of ``symctl.kernels.<module>``: the ahead-of-time compiled
    ones where they apply (:mod:`symctl.kernels.compiled`; they release the
    GIL, so a Dask worker's event loop runs beside them), numba's otherwise."""
    from .kernels.compiled import get

    return get(module)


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

    def id_range(self, b):
        """The least and the largest global (row-major) cell id of block
        ``b``: its cells lie in ``[first, last]``; ints."""
        lo, hi = self.block_range(b)
        return (int(np.ravel_multi_index(tuple(lo), self.counts)),
                int(np.ravel_multi_index(tuple(hi - 1), self.counts)))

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


def plan_blocks(spec, n_blocks, cut=None, exact=False):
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
    exact : bool
        ``n_blocks`` was asked for (``--blocks``), not a default: a ``cut``
        whose pieces are all given must make that many blocks.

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
            if exact and n_blocks != prod:
                raise InputError(f"--blocks {n_blocks} disagrees with --cut, whose pieces make "
                                 f"{prod} blocks; drop --blocks, or name a dimension without "
                                 "pieces (e.g. x1 instead of x1:2) for --blocks to fill")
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

    BOX: the window cell with window indices ``l`` is the global cell
    ``(l + wlo) mod n`` per dimension (no wrap where the window does not
    cover a periodic dimension whole); cells are numbered in the box
    solver's internal order (the dimensions the dynamics read, then the
    others, row-major): index ``sum(l * istr)``.  CSR: ``gids`` lists the
    window's states (the block's states first, then its halo, sorted).
    """

    kind: str
    wlo: tuple = ()
    wn: tuple = ()
    wper: tuple = ()
    blo: tuple = ()
    bhi: tuple = ()
    lo: tuple = ()
    hi: tuple = ()
    istr: tuple = ()
    gids: np.ndarray = None

    @property
    def size(self) -> int:
        if self.kind == "finite":
            return int(self.gids.shape[0])
        return int(np.prod(self.wn))

    def dim_index(self, i, g, n, periodic):
        """Window indices along dimension ``i`` of the global indices ``g``
        (int64 array), ``-1`` outside the window."""
        li = np.asarray(g, dtype=np.int64) - self.wlo[i]
        if periodic:
            li = np.mod(li, n)
        return np.where((li >= 0) & (li < self.wn[i]), li, -1)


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
    each block (the blocks whose cells lie in its window): (int, list of
    list of int)."""
    B = plan.n_blocks
    senders = [[] for _ in range(B)]
    total = 0
    for n in range(B):
        wn_ = windows[n]
        for b in range(B):
            if b == n:
                continue
            lo, hi = plan.block_range(b)
            if plan.kind == "finite":
                g = wn_.gids
                c = int(((g >= lo[0]) & (g < hi[0])).sum())
            else:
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


def _internal_strides(wn, perm):
    """Stride of each dimension in the internal order ``perm``: (d,) int64."""
    d = len(wn)
    istr = np.zeros(d, dtype=np.int64)
    acc = 1
    for a in range(d - 1, -1, -1):
        istr[perm[a]] = acc
        acc *= int(wn[perm[a]])
    return istr


def _outer_sum(parts, dtype=np.int64):
    """``sum_i parts[i]`` broadcast over the grid of their lengths, flattened
    row-major (``parts`` are 1-D arrays, one per dimension)."""
    d = len(parts)
    out = np.zeros((1,) * d, dtype=dtype)
    for i, p in enumerate(parts):
        shape = [1] * d
        shape[i] = len(p)
        out = out + np.asarray(p, dtype=dtype).reshape(shape)
    return out.reshape(-1)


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


class BlockState:
    """One block: its local system, values and solver state (lives on a
    worker, kept from round to round).

    The round tasks update it in place and return it (the same object under
    a new key): values only decrease, so anything that reads an older
    round's key sees upper bounds of ``V*`` too; what a round sends is kept
    per round (:attr:`outs`), so a message task that runs late, or again,
    returns what that round sent.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)
        self.rounds = 0
        self.stats = np.zeros(KB_N_STATS, dtype=np.int64)
        self.dep_imp = np.zeros(len(self.senders), dtype=np.int64)
        self.outs = {}
        self.rinfo = {}
        self.received_bytes = 0
        self.received_cells = 0
        self.sent_cells = 0
        self.seconds = 0.0
        self.sendto = {}
        self.inp = None
        self.chg = np.empty(1024, dtype=np.int64)

    def __sizeof__(self):
        # what dask's scheduler weighs when it places the round tasks: the
        # arrays (so that it never moves a block between workers lightly)
        tot = 0
        for v in self.__dict__.values():
            if isinstance(v, np.ndarray):
                tot += v.nbytes
            elif isinstance(v, tuple):
                tot += sum(a.nbytes for a in v if isinstance(a, np.ndarray))
        return int(tot) + 1024

    @property
    def heap_top(self):
        return float(self.hv[0]) if self.n > 0 else math.inf


def _box_geometry(spec, plan, b):
    """What every block of a grid computes first, whatever the objective:
    the block's classes (their boxes and costs), its window (the halo its
    successor boxes reach, internal order of the box solver), the window's
    obstacle cells and the owners of its halo cells.  Returns a
    ``types.SimpleNamespace`` of these (names as in :func:`_box_block`)."""
    import types

    KBk = _kernels("blocks")

    grid = Grid.from_states(spec.states)
    d = grid.ndim
    counts = grid.counts.astype(np.int64)
    per = grid.periodic
    U = input_grid(spec.inputs)
    nu = U.shape[0]
    radius = growth_radii(spec, grid, U)
    lo, hi = plan.block_range(b)
    dep = np.array(sorted(spec.f_deps), dtype=np.int64)
    trans = np.array([i for i in range(d) if i not in set(dep.tolist())], dtype=np.int64)
    perm = np.concatenate([dep, trans]).astype(np.int64)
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
    istr = _internal_strides(wn, perm)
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
    # the window cells' cost classes (internal order), as two small tables,
    # and per window cell its code
    ccls = packed_cost_classes(wn, ccstr, dep, trans)
    wg = []
    for i in range(d):
        g = wlo[i] + np.arange(wn[i])
        wg.append(np.mod(g, counts[i]) if per[i] else g)
    z = spec.measurement_error

    def internal(mask):
        return np.ascontiguousarray(mask.reshape(tuple(int(v) for v in wn)).transpose(perm)
                                    ).reshape(-1)

    tgt_raw = internal(region_mask(grid, spec.targets, True, margin=z, index=wg))
    obs = internal(region_mask(grid, spec.obstacles, False, margin=z, index=wg))
    target_bits = np.packbits(tgt_raw)
    tgt = tgt_raw & ~obs
    del tgt_raw
    inb_dim = [((np.arange(wn[i]) >= blo[i]) & (np.arange(wn[i]) < bhi[i])) for i in perm]
    inblock = _outer_sum([~m for m in inb_dim], np.int8) == 0
    # owners of the halo cells (their block), by the plan's piece bounds
    pstride = np.ones(d, dtype=np.int64)
    for i in range(d - 2, -1, -1):
        pstride[i] = pstride[i + 1] * plan.pieces[i + 1]
    piece = [np.searchsorted(np.asarray(plan.bounds[i][1:]), wg[i], side="right") for i in perm]
    owner = _outer_sum([piece[a] * pstride[perm[a]] for a in range(d)], np.int32)
    st = np.full(Nw, KC.INNER, dtype=np.uint8)
    senders = sorted(int(v) for v in np.unique(owner[~inblock]))
    slot = np.zeros(plan.n_blocks, dtype=np.int64)
    slot[senders] = np.arange(len(senders))
    halo = ~inblock
    st[halo] = (KC.HALO + slot[owner[halo]]).astype(np.uint8)
    del owner, halo
    st[obs] = KC.OBSTACLE
    st[tgt] = KC.TARGET
    if len(senders) > 255 - KC.HALO:
        raise InputError(f"block {b} has {len(senders)} neighbours; at most {255 - KC.HALO}: "
                         "cut into fewer blocks")
    return types.SimpleNamespace(**{k: v for k, v in locals().items()
                                    if k not in ("spec", "plan", "b", "types", "KBk")})


def block_transitions(off, ext, valid, gcoords, lo, hi, counts, per, dep_mask):
    """Transitions of a block's cells (as synthesis.count_transitions
    counts them): per class, input and dimension, how many of the block's
    positions keep the box in the domain, times the box volume, summed."""
    o64, e64 = off.astype(np.int64), ext.astype(np.int64)
    ok = np.ones(off.shape[:2], dtype=np.int64) * valid
    for i in range(len(counts)):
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
    return int((ok * np.prod(e64, axis=2)).sum())


def _box_block(spec, plan, b):
    """Set up block ``b`` of a grid: local abstraction, window (internal
    layout of the box solver), codes, counters, and the window's targets
    finalized (:func:`symctl.kernels.blocks.box_start`)."""
    KBk = _kernels("blocks")
    KS = _kernels("boxsolve")
    KI = _kernels("inverse")

    g = _box_geometry(spec, plan, b)
    (grid, d, counts, per, U, nu, radius, lo, hi, dep, trans, perm, dep_mask, gcoords, off, ext,
     valid, wlo, wn, wper, blo, bhi, istr, Nw, cls_coords, nc, l_off, l_ext, l_valid, cmask,
     ccoords, cost, l_cost, ccls, st, senders, target_bits) = (
        getattr(g, k) for k in (
            "grid", "d", "counts", "per", "U", "nu", "radius", "lo", "hi", "dep", "trans",
            "perm", "dep_mask", "gcoords", "off", "ext", "valid", "wlo", "wn", "wper", "blo",
            "bhi", "istr", "Nw", "cls_coords", "nc", "l_off", "l_ext", "l_valid", "cmask",
            "ccoords", "cost", "l_cost", "ccls", "st", "senders", "target_bits"))
    del g
    # the box solver's tables on the window
    counts_w = wn.astype(np.int64)
    off_n, ext_n, vol = KS.box_tables(counts_w, wper, dep_mask, cls_coords, l_off, l_ext, l_valid)
    inv_ptr, inv_k = KI.build_inverse(counts_w, wper, dep, cls_coords, l_off, l_ext, l_valid)
    del l_off, l_ext
    tcount, tper, ts, T, tof, tex, tlo, thi = KS.trans_tables(counts_w, wper, trans, off_n, ext_n)
    gminc = KS.gmin_per_class(l_cost)
    predw, room = KS.pred_room(inv_ptr, inv_k, ext_n, trans, nu, nc)
    pc = counts_w[perm].copy()
    pp = wper[perm].copy()
    pst = np.ones(d, dtype=np.int64)
    for a in range(d - 2, -1, -1):
        pst[a] = pst[a + 1] * pc[a + 1]
    ctype = _counter_type(int(vol.max(initial=0)))
    # the set-up's temporaries are gone: hand their memory back before the
    # counters (most of a block's memory) are first touched
    release_free_memory()
    cnt = np.empty(Nw * nu, dtype=ctype)
    words = (Nw >> 6) + 2
    act = np.zeros(words, dtype=np.uint64)
    R = np.zeros(words, dtype=np.uint64)
    V = np.empty(Nw)
    S = (nu, int(T), len(trans), trans, tcount, tper, ts, tof, tex, tlo, thi, inv_ptr, inv_k,
         ccls, l_cost, gminc, dep, cls_coords, off_n, ext_n, vol, perm, pc, pp, pst, predw,
         int(max(room, 1)))
    win = Window("ode", tuple(int(v) for v in wlo), tuple(int(v) for v in wn),
                 tuple(int(v) for v in wper), tuple(int(v) for v in blo),
                 tuple(int(v) for v in bhi), tuple(int(v) for v in lo), tuple(int(v) for v in hi),
                 tuple(int(v) for v in istr))
    n_trans = block_transitions(off, ext, valid, gcoords, lo, hi, counts, per, dep_mask)
    classes = {"gcoords": gcoords, "off_lo": off, "ext": ext, "valid": valid, "transitions": n_trans,
               "ccoords": ccoords, "cost": cost, "any_valid": bool(valid.any()),
               "dep_mask": dep_mask.astype(bool), "cost_mask": cmask,
               "target_bits": target_bits, "radius": radius}
    st_ = BlockState(b=b, plan=plan, window=win, kind="ode", S=S, st=st, V=V, cnt=cnt, act=act,
                     R=R, classes=classes, senders=tuple(senders),
                     n_cells=int(np.prod(hi - lo)), n_solve=int((st == KC.INNER).sum()),
                     M=0.0)
    t0 = time.perf_counter()
    st_.hv, st_.hx, st_.n, st_.tv, st_.tx, st_.tn = KBk.box_start(S, st, V, cnt, act, R,
                                                                   st_.stats)
    st_.seconds += time.perf_counter() - t0
    return st_


def release_free_memory():
    """Return the C heap's free pages to the operating system (glibc's
    ``malloc_trim``; a no-op elsewhere).  Freed numpy temporaries below
    glibc's mmap threshold stay in the process's heap, and so in its
    resident size, until then."""
    global _TRIM
    if _TRIM is None:
        _TRIM = False
        try:
            import ctypes

            _TRIM = ctypes.CDLL(None).malloc_trim  # (the process's own libc)
        except (OSError, AttributeError, TypeError):
            pass
    if _TRIM:
        _TRIM(0)


_TRIM = None


def _counter_type(vmax):
    for dt in (np.uint8, np.uint16, np.int32):
        if vmax <= np.iinfo(dt).max:
            return dt
    return np.int64


def _csr_window(spec, plan, b):
    """The window of block ``b`` of a finite system: ``(lo, hi, Mb, gids,
    lptr, lsucc, pred_ptr, pred_x, senders, slot, owner)`` (the block's
    states ``lo <= x < hi``, ``Mb`` of them, first in ``gids``; local
    successor lists; predecessors of each window state per input, block
    states only; the blocks that own the halo)."""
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
    # predecessors of each window cell under each input (block states only)
    lens = np.diff(lptr)
    pair = np.repeat(np.arange(Mb * nu, dtype=np.int64), lens)
    key = lsucc * nu + pair % nu
    order = np.argsort(key, kind="stable")
    pred_x = (pair // nu)[order]
    pred_ptr = np.zeros(Nw * nu + 1, dtype=np.int64)
    np.cumsum(np.bincount(key, minlength=Nw * nu), out=pred_ptr[1:])
    owner = np.searchsorted(np.asarray(plan.bounds[0][1:]), gids, side="right")
    senders = sorted(int(v) for v in np.unique(owner[Mb:]))
    slot = np.zeros(plan.n_blocks, dtype=np.int64)
    slot[senders] = np.arange(len(senders))
    if len(senders) > 255 - KC.HALO:
        raise InputError(f"block {b} has {len(senders)} neighbours; at most {255 - KC.HALO}: "
                         "cut into fewer blocks")
    return lo, hi, Mb, gids, lptr, lsucc, pred_ptr, pred_x, senders, slot, owner


def _csr_block(spec, plan, b):
    """Set up block ``b`` of a finite system: local successor lists."""
    KBk = _kernels("blocks")

    lo, hi, Mb, gids, lptr, lsucc, pred_ptr, pred_x, senders, slot, owner = _csr_window(
        spec, plan, b)
    nu = spec.n_inputs
    Nw = gids.shape[0]
    lens = np.diff(lptr)
    cost = np.asarray(spec.cost[lo * nu:hi * nu], dtype=np.float64)
    tg = np.asarray(spec.targets, bool)[gids]
    ob = np.asarray(spec.obstacles, bool)[gids]
    raw_tgt = np.packbits(tg)
    tg &= ~ob
    st = np.full(Nw, KC.INNER, dtype=np.uint8)
    st[Mb:] = (KC.HALO + slot[owner[Mb:]]).astype(np.uint8)
    st[ob] = KC.OBSTACLE
    st[tg] = KC.TARGET
    maxsucc = int(lens.max()) if lens.size else 1
    cnt = np.zeros(Mb * nu, dtype=_counter_type(maxsucc))
    V = np.empty(Nw)
    R = np.zeros((Nw >> 6) + 2, dtype=np.uint64)
    win = Window("finite", lo=(lo,), hi=(hi,), gids=gids)
    st_ = BlockState(b=b, plan=plan, window=win, kind="finite",
                     C=(nu, lptr, lsucc, cost, pred_ptr, pred_x), st=st, V=V, cnt=cnt, R=R,
                     classes={"target_bits": raw_tgt, "transitions": int(lptr[-1])},
                     senders=tuple(senders), n_cells=Mb,
                     n_solve=int(((st == KC.INNER)).sum()), M=0.0, tv=None, tx=None, tn=0)
    st_.hv, st_.hx, st_.n = KBk.csr_start(nu, lptr, lsucc, cost, pred_ptr, pred_x, st, V, cnt, R,
                                         st_.stats)
    return st_


def _connect(st, windows):
    """The cells of block ``st`` that lie in other blocks' windows (code
    EDGE), and for each such block their indices in its window
    (``st.sendto[n] = (own window indices sorted, theirs)``)."""
    for n, own, theirs in send_pairs(st.plan, st.window, st.b, windows,
                                     [int(i) for i in st.S[21]] if st.kind == "ode" else None):
        solve = (st.st[own] == KC.INNER) | (st.st[own] == KC.EDGE)
        own, theirs = own[solve], theirs[solve]
        if own.shape[0]:
            st.st[own] = KC.EDGE
            st.sendto[n] = (own, theirs)


def send_pairs(plan, w, b, windows, perm=None):
    """The cells of block ``b`` (window ``w``) that lie in another block's
    window: yields ``(n, own, theirs)`` per such block ``n``, ``own`` their
    indices in ``w`` (sorted, int64) and ``theirs`` in ``windows[n]``.
    ``perm``: the internal order of the dimensions (grids)."""
    B = plan.n_blocks
    for n in range(B):
        if n == b:
            continue
        wn_ = windows[n]
        if plan.kind == "finite":
            lo, hi = w.lo[0], w.hi[0]
            g = wn_.gids
            mb = wn_.hi[0] - wn_.lo[0]
            halo = g[mb:]
            mine = (halo >= lo) & (halo < hi)
            if not mine.any():
                continue
            own = (halo[mine] - lo).astype(np.int64)
            theirs = (mb + np.flatnonzero(mine)).astype(np.int64)
        else:
            counts, per = plan.counts, plan.periodic
            own_d, their_d = [], []
            for i in range(len(counts)):
                li = np.arange(w.blo[i], w.bhi[i], dtype=np.int64)
                g = li + w.wlo[i]
                if per[i]:
                    g = np.mod(g, counts[i])
                ti = wn_.dim_index(i, g, counts[i], per[i])
                ok = ti >= 0
                own_d.append(li[ok] * w.istr[i])
                their_d.append(ti[ok] * wn_.istr[i])
            if not all(len(o) for o in own_d):
                continue
            own = _outer_sum([own_d[i] for i in perm])
            theirs = _outer_sum([their_d[i] for i in perm])
        order = np.argsort(own, kind="stable")
        yield n, own[order], theirs[order]



def _round(st, r, ctrl, msgs):
    """Run round ``r`` of block ``st`` (in place)."""
    KBk = _kernels("blocks")

    t0 = time.perf_counter()
    c0 = time.thread_time()
    if ctrl.get("windows") is not None and not st.sendto and st.rounds == 0:
        _connect(st, ctrl["windows"])
    # the halo values that arrived, and the bound of the round
    theta = math.inf
    parts_i, parts_v = [], []
    bound = dict(ctrl.get("bound", ()))
    mine = st.outs.get(r - 1, {})
    for m in msgs:
        idx, val, a, src = m
        st.received_bytes += idx.nbytes + val.nbytes + 16
        st.received_cells += idx.shape[0]
        if idx.shape[0]:
            parts_i.append(idx)
            parts_v.append(val)
        if src in bound:
            if a == math.inf and src in mine and mine[src][1].shape[0]:
                # an idle sender pops next from the values this block sent
                # it in the round before, not from infinity
                a = float(mine[src][1].min())
            theta = min(theta, a + bound[src])
    if r == 1 and bound:
        # no sender has reported yet: each has reached at least 0
        theta = min(bound.values())
    hidx = np.concatenate(parts_i).astype(np.int64) if parts_i else _I64
    hval = np.concatenate(parts_v) if parts_v else _F64
    budget = int(ctrl.get("budget", -1))
    work0 = int(st.stats[KC.ST_WORK])
    if st.kind == "ode":
        (st.hv, st.hx, st.n, st.tv, st.tx, st.tn, st.M, st.chg, nch) = KBk.box_round(
            st.S, st.st, st.V, st.cnt, st.act, st.R, st.hv, st.hx, st.n, st.tv, st.tx, st.tn,
            st.M, theta, budget, hidx, hval, st.stats, st.dep_imp, st.chg)
    else:
        nu, lptr, lsucc, cost, pred_ptr, pred_x = st.C
        st.hv, st.hx, st.n, st.M, st.chg, nch = KBk.csr_round(
            nu, lptr, lsucc, cost, pred_ptr, pred_x, st.st, st.V, st.cnt, st.R, st.hv, st.hx,
            st.n, st.M, theta, budget, hidx, hval, st.stats, st.dep_imp, st.chg)
    # what this round sends: the popped EDGE cells, per receiving block
    ch = np.sort(st.chg[:nch])
    outs = {}
    for n, (own, theirs) in st.sendto.items():
        if ch.shape[0] == 0:
            outs[n] = (_I32, _F64)
            continue
        pos = np.minimum(np.searchsorted(own, ch), own.shape[0] - 1)
        hit = own[pos] == ch
        outs[n] = (theirs[pos[hit]].astype(np.int32), st.V[ch[hit]].copy())
        st.sent_cells += int(hit.sum())
    st.outs[r] = outs
    st.rounds += 1
    dt = time.perf_counter() - t0
    st.seconds += dt
    st.cpu_seconds = getattr(st, "cpu_seconds", 0.0) + time.thread_time() - c0
    st.rinfo[r] = {"b": st.b, "round": r, "theta": theta, "reached": st.heap_top, "budget": budget,
                   "M": float(st.M), "idle": st.n == 0, "sent": int(nch),
                   "sent_to": {int(n): int(o[0].shape[0]) for n, o in outs.items() if o[0].shape[0]},
                   "work": int(st.stats[KC.ST_WORK]) - work0, "seconds": dt,
                   "dep": {int(st.senders[s]): int(v) for s, v in enumerate(st.dep_imp) if v},
                   "stats": st.stats.tolist(), "received": len(hidx),
                   "rx_bytes": st.received_bytes, "rx_cells": st.received_cells,
                   "total_seconds": st.seconds, "total_cpu_seconds": st.cpu_seconds,
                   "heap": [int(st.n), int(st.hv.shape[0]),
                            int(st.tn), int(st.tv.shape[0]) if st.tv is not None else 0]}


# ------------------------------------------------ task functions (picklable)
def start_block(spec_text, plan, b):
    """Build block ``b`` (its abstraction and window) and finalize its
    window's targets."""
    t0 = time.perf_counter()
    spec = _spec(spec_text)
    st = _box_block(spec, plan, b) if plan.kind == "ode" else _csr_block(spec, plan, b)
    st.start_seconds = time.perf_counter() - t0
    return st


def start_info(st):
    """What the driver needs to know of a block after its start (small)."""
    return {"b": st.b, "window": st.window, "cells": st.n_cells, "solve_cells": st.n_solve,
            "window_cells": int(st.V.shape[0]), "any_valid": st.classes.get("any_valid", True),
            "transitions": st.classes.get("transitions", 0), "radius": st.classes.get("radius"),
            "senders": st.senders, "bytes": st.__sizeof__(), "seconds": st.start_seconds,
            "cost_median": float(np.median(st.classes["cost"])) if "cost" in st.classes
            else float(np.median(st.C[3])) if st.C[3].size else 1.0}


def step_block(st, r, ctrl, *msgs):
    """Round ``r`` of block ``st``: apply the neighbours' messages of round
    ``r - 1`` (:func:`outbox`), pop up to the round's bound (``ctrl``:
    ``budget``; ``bound``, pairs ``(sender, allowance)``: ``theta`` is the
    least of the value the sender reached plus the allowance; ``windows``
    in round 1) and keep what to send.  Returns ``st`` (updated in place)."""
    if r not in st.outs:  # (a task that runs again after a lost result finds it done)
        _round(st, r, ctrl, msgs)
    return st


def outbox(st, r, n):
    """What block ``st`` sent to block ``n`` in round ``r``: (window indices
    in ``n``'s window, values, the value ``st`` reached, ``st``'s index)."""
    idx, val = st.outs[r].get(n, (_I32, _F64))
    return idx, val, st.rinfo[r]["reached"], st.b


def round_info(st, r):
    """The statistics of round ``r`` of block ``st`` (small)."""
    return st.rinfo[r]


def finish_block(st):
    """The block's inputs by the rule of :func:`symctl.solver.canonical_inputs`
    (from its final values and its halo's), computed once."""
    if st.inp is not None:
        return st
    KS = _kernels("boxsolve")

    # the round state is no longer needed (a finished block is never stepped again)
    st.cnt = st.act = None
    st.hv = st.hx = st.tv = st.tx = None
    state = np.zeros(st.st.shape[0], dtype=np.uint8)
    state[(st.st == KC.INNER) | (st.st == KC.EDGE)] = 1
    state[st.st == KC.TARGET] = 2
    inp = np.empty(st.st.shape[0], dtype=np.int32)
    if st.kind == "ode":
        S = st.S
        trans, cls_coords, off_n, ext_n, vol = S[3], S[17], S[18], S[19], S[20]
        dep = S[16]
        counts_w = np.array(st.window.wn, dtype=np.int64)
        wper = np.array(st.window.wper, dtype=np.uint8)
        bad = KS.canonical_box(counts_w, wper, dep, trans, off_n, ext_n, vol, cls_coords, S[13],
                               S[14], st.V, state, inp)
    else:
        nu, lptr, lsucc, cost, _, _ = st.C
        bad = KS.canonical_csr(nu, lptr, lsucc, cost, st.V, state, inp)
    if bad:
        raise RuntimeError(f"block {st.b}: {bad} cells have a finite value that no input "
                           "attains (the rounds did not reach the fixpoint: a bug)")
    st.inp = inp
    st.raw_target = np.unpackbits(st.classes["target_bits"], count=st.V.shape[0]).astype(bool)
    return st


def _box_count_below(a, lo, hi, counts):
    """How many cells of the box ``lo <= j < hi`` of a row-major grid with
    ``counts`` have a global id below ``a`` (``0 <= a <= N``)."""
    d = len(counts)
    ext = [int(h) - int(l) for l, h in zip(lo, hi)]
    rest = int(np.prod(ext))
    if a >= int(np.prod(counts)):
        return rest
    c = np.unravel_index(int(a), tuple(int(n) for n in counts))
    total = 0
    for i in range(d):
        rest //= ext[i]
        if c[i] < lo[i]:
            return total
        if c[i] >= hi[i]:
            return total + ext[i] * rest
        total += (int(c[i]) - int(lo[i])) * rest
    return total


def own_range(window, plan, a, z, chunk=1 << 16):
    """A block's own cells among the global ids ``a <= id < z``, in
    increasing id, in runs of about ``chunk`` cells (whole rows of the
    block's last dimension): yields ``(k, pos, loc)``, the run's offset among
    the range's cells of the block, their ids minus ``a`` (K,) int32 and
    their window indices (K,) int64.

    A block is a box of the global grid, so its cells in row-major order
    have increasing ids: the range is a run ``i0 <= k < i1`` of the block's
    own row-major order (:func:`_box_count_below`), unravelled over the
    block's box alone a few rows at a time; work in proportion to the
    block's cells in the range, memory to ``chunk`` (no per-cell table of
    the whole block is kept).  It needs only the block's :class:`Window` and
    the plan, so the client computes the positions and a block the window
    indices of the same cells, in the same order."""
    w = window
    if w.kind == "finite":
        lo, hi = w.lo[0], w.hi[0]
        i0, i1 = max(a, lo) - lo, max(min(z, hi), max(a, lo)) - lo
        for k0 in range(i0, i1, chunk):
            loc = np.arange(k0, min(k0 + chunk, i1), dtype=np.int64)
            yield k0 - i0, (loc + (lo - a)).astype(np.int32), loc
        return
    counts, per = plan.counts, plan.periodic
    d = len(counts)
    i0 = _box_count_below(a, w.lo, w.hi, counts)
    i1 = _box_count_below(z, w.lo, w.hi, counts)
    shape = tuple(int(h - l) for l, h in zip(w.lo, w.hi))
    gtab, ltab = [], []  # per dimension: the ids' and window indices' parts
    gstr = 1
    for i in range(d - 1, -1, -1):
        g = np.arange(w.lo[i], w.hi[i], dtype=np.int64)
        gtab.append(g * gstr)
        ltab.append(w.dim_index(i, g, counts[i], per[i]) * w.istr[i])
        gstr *= int(counts[i])
    gtab, ltab = gtab[::-1], ltab[::-1]
    # rows of the block's box along its last dimension: a row's ids and
    # window indices are the row's first plus those of the last dimension
    e = shape[-1]
    outer = shape[:-1]
    per_chunk = max(1, chunk // e)
    r_end = -(-i1 // e)
    for r0 in range(i0 // e, r_end, per_chunk):
        r1 = min(r0 + per_chunk, r_end)
        jr = np.unravel_index(np.arange(r0, r1, dtype=np.int64), outer) if outer else ()
        g0 = np.zeros(r1 - r0, dtype=np.int64)
        l0 = np.zeros(r1 - r0, dtype=np.int64)
        for i in range(d - 1):
            g0 += gtab[i][jr[i]]
            l0 += ltab[i][jr[i]]
        gid = (g0[:, None] + gtab[-1][None, :]).reshape(-1)
        loc = (l0[:, None] + ltab[-1][None, :]).reshape(-1)
        k0, k1 = max(i0, r0 * e), min(i1, r1 * e)
        s = slice(k0 - r0 * e, k1 - r0 * e)
        yield k0 - i0, (gid[s] - a).astype(np.int32), loc[s]


def own_count(window, plan, a, z):
    """How many of a block's own cells have a global id ``a <= id < z``."""
    w = window
    if w.kind == "finite":
        return max(0, min(z, w.hi[0]) - max(a, w.lo[0]))
    return (_box_count_below(z, w.lo, w.hi, plan.counts)
            - _box_count_below(a, w.lo, w.hi, plan.counts))


def own_positions(window, plan, a, z):
    """The positions relative to ``a`` of a block's own cells among the
    global ids ``a <= id < z``, in increasing id: (K,) int32."""
    pos = np.empty(own_count(window, plan, a, z), dtype=np.int32)
    for k, p, _ in own_range(window, plan, a, z):
        pos[k:k + p.shape[0]] = p
    return pos


def block_window(st):
    """The block's :class:`Window` (small)."""
    return st.window


def _input_wire_type(nu):
    """The smallest signed integer type that holds the inputs ``-2 .. nu - 1``."""
    for dt in (np.int8, np.int16):
        if nu - 1 <= np.iinfo(dt).max:
            return dt
    return np.int32


def block_piece(st, a, z):
    """The block's results on the global cells ``a <= id < z``, in increasing
    id, packed for the trip to the client (:func:`unpack_piece`; the client
    knows which cells they are, :func:`own_positions`): ``(K, finite,
    values, inputs, target, obstacle)``: the number of cells, a bitmap of
    those with a finite value (``np.packbits``), their values (float64) and
    inputs (the smallest type that holds them) in the same order, and
    bitmaps of the target and obstacle cells.  A cell with an infinite value
    has the input ``-1`` (:func:`symctl.solver.canonical_inputs`), so
    neither travels: SCOTS's aircraft sends 2.8 bytes per cell instead of
    18.  Work in proportion to the block's cells in the range."""
    finish_block(st)
    K = own_count(st.window, st.plan, a, z)
    fin = np.empty(K, dtype=bool)
    tgt = np.empty(K, dtype=bool)
    obs = np.empty(K, dtype=bool)
    vals, inps = [], []
    wt = _input_wire_type(int(st.S[0]) if st.kind == "ode" else int(st.C[0]))
    for k, p, cells in own_range(st.window, st.plan, a, z):
        s = slice(k, k + p.shape[0])
        v = st.V[cells]
        f = v < np.inf
        i = st.inp[cells]
        if (i[~f] != -1).any():  # pragma: no cover - canonical_box sets -1 there
            raise RuntimeError(f"block {st.b}: a cell with an infinite value has an input")
        fin[s] = f
        vals.append(v[f])
        inps.append(i[f].astype(wt))
        tgt[s] = st.raw_target[cells]
        obs[s] = st.st[cells] == KC.OBSTACLE
    cat = (lambda xs, dt: np.concatenate(xs) if xs else np.zeros(0, dtype=dt))
    return (K, np.packbits(fin), cat(vals, np.float64), cat(inps, wt), np.packbits(tgt),
            np.packbits(obs))


def unpack_piece(packed):
    """The arrays of a :func:`block_piece`: (value (K,) float64, input (K,)
    int32, target (K,) bool, obstacle (K,) bool)."""
    K, fin, vals, inps, tgt, obs = packed
    fin = np.unpackbits(fin, count=K).astype(bool)
    V = np.full(K, np.inf)
    V[fin] = vals
    inp = np.full(K, -1, dtype=np.int32)
    inp[fin] = inps
    return (V, inp, np.unpackbits(tgt, count=K).astype(bool),
            np.unpackbits(obs, count=K).astype(bool))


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


# ------------------------------------------------------------------ the schedule
#: Seconds of work per block and round the schedule aims at.
ROUND_SECONDS = 0.3
#: Work (predecessor cells visited and box cells scanned) of a block's first
#: round; the next EARLY_ROUNDS rounds double it, then each block's budget
#: follows its measured seconds per round towards ROUND_SECONDS (by a factor
#: of at most 4 per round).
FIRST_BUDGET = 1 << 21
EARLY_ROUNDS = 3
#: A block waits for a neighbour when that neighbour's halo values improved
#: at least DEPENDS times more of its cells than its values improved of the
#: neighbour's (and at least DEPENDS_MIN cells).
DEPENDS = 2.0
DEPENDS_MIN = 16
#: A round whose late pops (repairs of cells popped at a value that a halo
#: value then lowered: work done too early) number at least LATE_MIN and
#: more than LATE_RATIO times its first pops quarters the block's budget,
#: down to MIN_BUDGET.
LATE_RATIO = 1.0
LATE_MIN = 64
MIN_BUDGET = 1 << 15


class Schedule:
    """The rounds' bounds: per block a work budget and a value bound
    ``theta``, the least over some of its senders ``c`` of the value ``c``
    has reached plus an allowance (0: *waits* for ``c``; ``window``: a value
    window).  A sender with an empty heap counts as having reached the least
    value the block sent it in the round before, if any (it pops next from
    there: :func:`_round`).

    At first every block keeps within a value window of its senders (so
    that no block runs far ahead of the others on values that they will
    lower), each window starting at the median running cost and doubling
    while the block runs out of work before its budget.  The statistics then
    show which way the values flow: block ``n`` *depends* on a sender ``c``
    when ``c``'s halo values improved many more of ``n``'s cells than the
    other way round; then ``n`` waits for ``c`` and ``c`` no longer keeps
    within a window of ``n`` (a pipeline: ``c`` works on the values above,
    ``n`` on the values that ``c`` has passed, and the halo values ``n``
    receives arrive in order).  A wait is set only from a larger to a
    smaller potential (the net improvements a block received; ties by
    index) and frees the reverse edge, so the waits set at one time never
    form a cycle (waits once set are kept while the potentials change).
    Deadlock cannot occur anyway: from round 2 on, the block with the least
    value on its heap can always pop it.  A block whose senders have all finished
    (nothing left, nothing sent, nothing sent to them) has no budget; a round
    that was mostly repairs (late pops) quarters the block's budget.  Any schedule gives the same
    values: it decides only how much work is done twice and how long the
    workers wait.
    """

    def __init__(self, senders, budget=None, seconds=None, wait="auto", window=1.0):
        """``budget``: a fixed work budget per round (tests); ``wait``:
        ``"auto"`` (by the statistics), ``"none"`` (no bounds), ``"window"``
        (value windows only) or ``"index"`` (every block waits for its
        senders of lower index and is free of the others: tests);
        ``window``: the first value window."""
        self.B = len(senders)
        self.senders = senders
        self.dep = [dict() for _ in range(self.B)]
        self.budget = [FIRST_BUDGET] * self.B
        self.fixed = budget
        self.seconds = ROUND_SECONDS if seconds is None else seconds
        self.mode = wait
        self.free = False
        self.finished = [False] * self.B
        self.prev = [(0, 0)] * self.B
        self.seen = 0
        self.window = [float(window)] * self.B
        # per block, per sender: "wait", "window" or "free"
        if wait == "index":
            self.edge = [{c: ("wait" if c < n else "free") for c in senders[n]}
                         for n in range(self.B)]
        elif wait == "none":
            self.edge = [{c: "free" for c in senders[n]} for n in range(self.B)]
        else:
            self.edge = [{c: "window" for c in senders[n]} for n in range(self.B)]

    @property
    def waits(self):
        return [tuple(c for c, e in self.edge[n].items() if e == "wait") for n in range(self.B)]

    def update(self, infos):
        """Take the statistics of the latest round read (one dict per block)."""
        self.seen += 1
        fed = {n for i in infos for n in i.get("sent_to", ())}
        for i in infos:
            b = i["b"]
            self.dep[b] = dict(i["dep"])
            # finished: nothing left, nothing sent, nothing on its way to it
            self.finished[b] = bool(i["idle"] and not i["sent"] and b not in fed)
            used = i["budget"]
            late, pops = i["stats"][KC.ST_LATE], i["stats"][KC.ST_POPS]
            late, pops, self.prev[b] = late - self.prev[b][0], pops - self.prev[b][1], (late, pops)
            if used is None or used < 0 or i["seconds"] <= 0:
                continue
            if late >= LATE_MIN and late > LATE_RATIO * pops:
                # the block ran ahead on values that were lowered later
                self.budget[b] = int(max(MIN_BUDGET, used // 4))
                continue
            if i["work"] < used // 2 and not i["idle"] and i["theta"] < math.inf:
                self.window[b] *= 2.0  # the window held too little work
            if self.seen <= EARLY_ROUNDS:
                self.budget[b] = 2 * used
            elif i["work"] >= used:  # the round used its budget: scale it to the target time
                f = min(4.0, max(0.25, self.seconds / i["seconds"]))
                self.budget[b] = int(max(FIRST_BUDGET, used * f))
        if self.mode == "auto":
            self._orient()
        # a round in which nobody could pop while some heaps are not empty
        # (waits that block each other): the next round is free
        self.free = (not all(i["idle"] for i in infos) and not any(i["work"] for i in infos)
                     and not any(i["sent"] for i in infos))

    def _orient(self):
        B = self.B
        D = self.dep
        pot = [sum(D[n].get(c, 0) - D[c].get(n, 0) for c in self.senders[n]) for n in range(B)]
        for n in range(B):
            for c in self.senders[n]:
                mine, theirs = D[n].get(c, 0), D[c].get(n, 0)
                if mine >= DEPENDS_MIN and mine > DEPENDS * theirs and (pot[n], n) > (pot[c], c):
                    self.edge[n][c] = "wait"
                    if n in self.edge[c]:
                        self.edge[c][n] = "free"

    def ctrl(self, b, r, windows=None):
        """The round's arguments of block ``b``: ``budget`` (work; -1: no
        limit), ``bound`` (pairs ``(sender, allowance)``) and, in round 1, the
        ``windows`` of every block."""
        if self.fixed is not None:
            budget = self.fixed
        elif not self.senders[b] or all(self.finished[c] for c in self.senders[b]):
            budget = -1  # no halo to wait for: the block's values come final
        else:
            budget = int(self.budget[b])
        bound = ()
        if not self.free:
            bound = tuple((c, 0.0 if e == "wait" else self.window[b])
                          for c, e in self.edge[b].items() if e != "free")
        out = {"budget": budget, "bound": bound}
        if windows is not None:
            out["windows"] = windows
        return out


# ------------------------------------------------------------------ the loop
@dataclass
class RoundReport:
    """What the rounds did (the JSON summary's ``distributed`` entry)."""

    blocks: int
    cut: str
    transitions: int
    rounds: int
    boundary_cells: int
    bytes_exchanged: int
    cells_exchanged: int
    window_cells: int
    cells: int
    work: dict
    per_round: list
    waits: list

    def as_dict(self):
        return {"blocks": self.blocks, "cut": self.cut, "rounds": self.rounds,
                "boundary_cells": self.boundary_cells,
                "bytes_exchanged": self.bytes_exchanged, "cells_exchanged": self.cells_exchanged,
                "window_cells": self.window_cells,
                "halo_ratio": self.window_cells / max(self.cells, 1),
                "work": self.work,
                "work_per_transition": self.work["total"] / max(self.transitions, 1),
                "waits": self.waits, "per_round": self.per_round}


def start_blocks(spec_text, plan, ex, submit_kw, start, info):
    """The first tasks of a block solve (reach-avoid or safety): every
    block's ``start(spec_text, plan, b)`` on the executor, their
    ``info(state)`` gathered, the windows and who sends to whom.

    Returns
    -------
    (sub, states, infos, t_start, windows, boundary_cells, senders, receivers)
        ``sub(fn, what, b, *args)`` submits a task of block ``b`` with the
        ``submit_kw`` of its kind (``"start"`` tasks placed by
        ``worker_of``).
    """
    kw = dict(submit_kw or {})
    place = kw.pop("worker_of", None)
    B = plan.n_blocks

    def sub(fn, what, b, *args):
        k = _kw(kw, what, b)
        if what == "start" and place is not None:
            k.update(place(b))
        return ex.submit(fn, *args, **k)

    t0 = time.perf_counter()
    sts = [sub(start, "start", b, spec_text, plan, b) for b in range(B)]
    infos = ex.gather([sub(info, "info", b, st) for b, st in enumerate(sts)])
    t_start = time.perf_counter() - t0
    if plan.kind == "ode" and not any(i["any_valid"] for i in infos):
        raise SynthesisError("the dynamics are not finite at any cell and input: check the "
                             "dynamics expressions")
    windows = [i["window"] for i in infos]
    bcells, senders = boundary_cells(plan, windows)
    receivers = [[n for n in range(B) if b in senders[n]] for b in range(B)]
    return sub, sts, infos, t_start, windows, bcells, senders, receivers


def run_rounds(spec_text, plan, ex, progress=None, submit_kw=None, schedule=None):
    """Solve the blocks of ``plan`` round by round until no value changes.

    Each round submits, per block, its round task (it takes the block's
    state and its neighbours' messages of the round before), the messages it
    sends and its statistics; the next round is submitted before this one's
    statistics are read, so the workers never wait for the caller.

    Parameters
    ----------
    spec_text : str
    plan : BlockPlan
    ex : executor
        ``ex.submit(fn, *args, **submit_kw)`` -> future, ``ex.gather(futures)``.
    progress : callable, optional
        ``progress(round, sent)`` after each round's statistics are read
        (``sent``: the boundary cells the blocks popped in it).
    submit_kw : dict, optional
        Keyword arguments of every submit (``keys=True``: unique task keys;
        ``worker_of``: ``worker_of(b)`` -> submit keywords that place block
        ``b``'s first task).
    schedule : dict, optional
        Keyword arguments of :class:`Schedule` (budgets and waits).

    Returns
    -------
    (list of futures of BlockState, list of dict, RoundReport)
        The blocks' final states (on the workers), their start infos, and
        the report.
    """
    B = plan.n_blocks
    sub, sts, infos, t_start, windows, bcells, senders, receivers = start_blocks(
        spec_text, plan, ex, submit_kw, start_block, start_info)
    t0 = time.perf_counter() - t_start  # (when the block starts were submitted)
    skw = dict(schedule or {})
    skw.setdefault("window", float(np.median([i["cost_median"] for i in infos])))
    sched = Schedule(senders, **skw)
    outs = {}
    pending = {}
    per_round = []
    last = None
    r = 0
    while True:
        r += 1
        for n in range(B):
            msgs = [outs[(c, r - 1, n)] for c in senders[n]] if r > 1 else []
            ctrl = sched.ctrl(n, r, windows if r == 1 else None)
            sts[n] = sub(step_block, "step", n, sts[n], r, ctrl, *msgs)
        for b in range(B):
            for n in receivers[b]:
                outs[(b, r, n)] = sub(outbox, "outbox", b, sts[b], r, n)
        pending[r] = [sub(round_info, "info", b, sts[b], r) for b in range(B)]
        # the statistics of the round before (this one is queued behind it)
        done = False
        for q in sorted(k for k in pending if k < r):
            got = ex.gather(pending.pop(q))
            sched.update(got)
            last = got
            per_round.append(_round_summary(q, got))
            if progress:
                progress(q, sum(g["sent"] for g in got))
            if all(g["idle"] for g in got) and not any(g["sent"] for g in got):
                done = True
        if done:
            break
    # the round submitted last has nothing to do; wait for it
    for q in sorted(pending):
        got = ex.gather(pending.pop(q))
        last = got
        per_round.append(_round_summary(q, got))
    from .kernels.codes import ST_HALO, ST_HALO_LATE, ST_LATE, ST_POPS, ST_SCAN, ST_WORK

    tot = np.sum([g["stats"] for g in last], axis=0)
    rep = RoundReport(
        blocks=B, cut=plan.describe(), transitions=int(sum(i["transitions"] for i in infos)),
        rounds=r, boundary_cells=bcells,
        bytes_exchanged=int(sum(g["rx_bytes"] for g in last)),
        cells_exchanged=int(sum(g["rx_cells"] for g in last)),
        window_cells=int(sum(i["window_cells"] for i in infos)),
        cells=int(sum(i["cells"] for i in infos)),
        work={"total": int(tot[ST_WORK]), "pops": int(tot[ST_POPS]),
              "late_pops": int(tot[ST_LATE]), "box_cells_scanned": int(tot[ST_SCAN]),
              "halo_pops": int(tot[ST_HALO]), "late_halo_pops": int(tot[ST_HALO_LATE]),
              "block_seconds": [round(float(i["total_seconds"]), 3) for i in last],
              "block_cpu_seconds": [round(float(i["total_cpu_seconds"]), 3) for i in last],
              "start_seconds": round(t_start, 3),
              "rounds_seconds": round(time.perf_counter() - t0 - t_start, 3)},
        per_round=per_round, waits=[list(w) for w in sched.waits])
    return sts, infos, rep


def _round_summary(q, got):
    return {"round": q, "work": [g["work"] for g in got], "theta": [g["theta"] for g in got],
            "reached": [g["reached"] for g in got], "sent": sum(g["sent"] for g in got),
            "late": [g["stats"][1] for g in got], "seconds": [round(g["seconds"], 4) for g in got]}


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
    from .solver import CsrArrays, Policy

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
    safety = getattr(spec, "objective", "reach-avoid") == "safety"
    if safety:
        # the permissive sets, packed as /controller/allowed stores them
        import types

        ctrl = types.SimpleNamespace(value=Deferred((N,), np.float64),
                                     input=Deferred((N,), np.int32),
                                     allowed=Deferred((N, -(-nu // 8)), np.uint8))
        extra = dict(objective="safety", safe=Deferred((N,), bool), value_semantics="safety")
    else:
        ctrl = Policy(Deferred((N,), np.float64), Deferred((N,), np.int32))
        extra = {}
    art = Artifact(kind=spec.kind, name=spec.name, spec_text=spec.text, abstraction=ab,
                   system=system, state_names=tuple(spec.state_names),
                   input_names=tuple(spec.input_names), target=Deferred((N,), bool),
                   obstacle=Deferred((N,), bool), controller=ctrl, meta=dict(meta or {}),
                   **extra)

    summ = {"inputs": int(nu), "winning_cells": 0, "target_cells": 0, "obstacle_cells": 0}
    if safety:
        summ.update(safe_cells=0, allowed_pairs=0)

    def safety_piece(f, a, z):
        from . import blocks_safety as BS
        from .artifact import pack_allowed

        al = np.zeros((z - a, nu), dtype=bool)
        sf = np.zeros(z - a, dtype=bool)
        obs = np.zeros(z - a, dtype=bool)
        for pos, al_, sf_, ob_ in ex.gather([ex.submit(BS.block_piece, sts[b], a, z)
                                             for b in blocks_in(a, z)]):
            al[pos], sf[pos], obs[pos] = al_, sf_, ob_
        win = al.any(axis=1)
        inp = np.argmax(al, axis=1).astype(np.int32)
        inp[~win] = -1
        f["controller/value"][a:z] = np.where(win, 0.0, np.inf)
        f["controller/input"][a:z] = inp.astype(f["controller/input"].dtype)
        f["controller/allowed"][a:z] = pack_allowed(al)
        f["sets/target"][a:z] = np.zeros(z - a, dtype=np.uint8)
        f["sets/safe"][a:z] = sf.astype(np.uint8)
        f["sets/obstacle"][a:z] = obs.astype(np.uint8)
        summ["winning_cells"] += int(win.sum())
        summ["obstacle_cells"] += int(obs.sum())
        summ["safe_cells"] += int((sf & ~obs).sum())
        summ["allowed_pairs"] += int(al.sum())

    ids = [plan.id_range(b) for b in range(B)]
    windows = ([i["window"] for i in infos] if infos else
               ex.gather([ex.submit(block_window, s) for s in sts]))

    def blocks_in(a, z):
        """The blocks with cells in ``[a, z)`` (each piece asks only those)."""
        return [b for b in range(B) if ids[b][0] < z and ids[b][1] >= a]

    def fill(f):
        # pieces of whole HDF5 chunks, about one block's cells each (at most
        # 2**21 cells: 30 MB): what a worker and the client hold at a time,
        # in few round trips
        cuts = piece_bounds(N, max(B, -(-N // (1 << 21))), _RAW_CHUNK)
        for t, (a, z) in enumerate(zip(cuts[:-1], cuts[1:])):
            if safety:
                safety_piece(f, a, z)
                if progress:
                    progress(z, N)
                continue
            V = np.full(z - a, np.inf)
            inp = np.full(z - a, -1, dtype=np.int32)
            tgt = np.zeros(z - a, dtype=bool)
            obs = np.zeros(z - a, dtype=bool)
            bs = blocks_in(a, z)
            for b, packed in zip(bs, ex.gather([ex.submit(block_piece, sts[b], a, z)
                                                for b in bs])):
                pos = own_positions(windows[b], plan, a, z)
                if pos.size and int(pos[-1]) - int(pos[0]) + 1 == pos.size:
                    pos = slice(int(pos[0]), int(pos[-1]) + 1)  # (increasing: a run)
                V[pos], inp[pos], tgt[pos], obs[pos] = unpack_piece(packed)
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

    # every block computes its inputs now, beside the others (each piece asks
    # only the blocks it holds cells of, one piece after the other)
    finishing = [] if safety else [ex.submit(finish_block, st) for st in sts]
    save_blockwise(path, art, fill)
    del finishing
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
        packed, window = ex.gather([ex.submit(block_piece, s, 0, N),
                                    ex.submit(block_window, s)])
        pos = own_positions(window, plan, 0, N)
        V[pos], inp[pos], tgt[pos], obs[pos] = unpack_piece(packed)
    return V, inp, tgt, obs


def piece_bounds(n, n_pieces, align):
    """Piece boundaries over ``n`` entries: about ``n_pieces`` pieces whose
    starts are multiples of ``align`` (the HDF5 chunk length)."""
    step = max(align, int(math.ceil(n / max(n_pieces, 1) / align)) * align)
    return list(range(0, n, step)) + [n]
