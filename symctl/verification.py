"""An independent check of a controller file (``symctl verify``).

Deliberately simple code that shares nothing with the solver or the
insertion kernels: it expands successor boxes on its own and checks

* safety: every cell with a symbol has, under its input, a successor set that
  stays in the domain and consists of valid cells (not an obstacle, and a
  target or a cell with a symbol);
* for a file marked optimal, the Bellman equation of the reach-avoid problem:
  ``V = 0`` on targets, ``V(x) = g(x, mu(x)) + max V(F(x, mu(x)))`` on the
  other winning cells, ``V(x) <= g(x, u) + max V(F(x, u))`` for every input
  (so ``mu`` is a minimizer), every input of a losing cell fails or has a
  losing successor, and ``V`` is finite exactly on the targets and the cells
  with a symbol.

For a safety controller (``objective: safety``, :func:`verify_safety`), with
``W`` the cells with an allowed input and ``S`` the safe cells that are not
obstacles:

* ``W ⊆ S``;
* invariance and exact permissive sets: at every cell of ``S``, an input is
  allowed exactly when its pair stays in the domain and all its successors
  lie in ``W`` (so every closed loop that picks allowed inputs stays in
  ``W`` forever, and ``W = S ∩ Pre(W)`` is a fixpoint);
* the greatest fixpoint: the Kleene iteration ``R := {x ∈ R : some input
  keeps x in W ∪ R}`` from ``R = S \\ W`` ends empty (no cell outside ``W``
  can be kept in ``S`` forever).

Every check enumerates the successors of pairs through one contract,
:func:`successor_checks`: per pair, whether it fails, the largest value over
its successors and whether they all lie in a mask.  Two engines implement it,
both written from the definition of the transition systems and sharing no
code with the solver: the numba kernels of :mod:`symctl.kernels.verify`
(one pass over each box, a few ns per transition) and plain numpy
(:func:`_max_over_successors`: one vectorized step per position of the
largest box of a chunk; the reference the tests compare the kernels with,
bit for bit).  ``engine="auto"`` runs numpy on small files, so that reading
commands on them never import numba (about half a second), and the kernels
otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .threads import kernel_threads, map_slices

TOL = 1e-9

#: The ways to enumerate successors (:func:`successor_checks`).
ENGINES = ("auto", "kernel", "numpy")

#: ``engine="auto"`` stays on numpy while the numpy enumeration costs at most
#: this many (pair, box position) steps (:func:`numpy_work`): measured, a
#: fresh process pays about 0.4 s to import numba and load the kernels, numpy
#: takes 0.15 s for the 5.8 million steps of specs/tiny/uav-small.yaml and
#: 1.3 s for the 11 million of specs/tiny/vehicle-small.yaml (the kernels
#: 0.1 s).
NUMPY_UP_TO = 8_000_000

#: Pairs of one kernel call from which the kernels' checks are split over
#: threads (:mod:`symctl.threads`).
THREAD_PAIRS = 4096


@dataclass
class VerifyReport:
    checked_cells: int = 0
    checked_pairs: int = 0
    optimal_checked: bool = False
    violations: list = field(default_factory=list)
    violation_count: int = 0
    objective: str = "reach-avoid"
    #: safety controllers: the greatest-fixpoint iteration ran (its rounds)
    maximal_checked: bool = False
    rounds: int = 0

    @property
    def ok(self):
        return self.violation_count == 0

    def add(self, kind, cells, inputs, limit=100):
        cells = np.asarray(cells)
        self.violation_count += int(cells.size)
        for c, u in zip(cells[: max(0, limit - len(self.violations))],
                        np.asarray(inputs)[: max(0, limit - len(self.violations))]):
            self.violations.append({"kind": kind, "cell": int(c), "input": int(u)})

    def as_dict(self):
        d = {"ok": self.ok, "objective": self.objective, "checked_cells": self.checked_cells,
             "checked_pairs": self.checked_pairs, "optimal_checked": self.optimal_checked,
             "violation_count": self.violation_count, "violations": self.violations}
        if self.objective == "safety":
            d.update(maximal_checked=self.maximal_checked, rounds=self.rounds)
        return d


def _box_successors(ab, cells, inputs):
    """Successor sets of pairs (cells[i], inputs[i]) of a box abstraction.

    Returns ``fail`` (M,) bool and a generator of ``(active (M,) bool,
    succ (M,) int64)``, one per position in the largest box.
    """
    g = ab.grid
    j = np.array(np.unravel_index(cells, tuple(g.counts)))  # (d, M)
    stride = np.zeros(g.ndim, dtype=np.int64)
    acc = 1
    for i in sorted(ab.dep_dims, reverse=True):
        stride[i] = acc
        acc *= int(g.counts[i])
    k = (j * stride[:, None]).sum(axis=0)
    lo = j + ab.off_lo[k, inputs].T.astype(np.int64)
    ext = ab.ext[k, inputs].T.astype(np.int64)
    n = g.counts[:, None]
    per = g.periodic[:, None]
    fail = ~ab.valid[k, inputs] | np.any(~per & ((lo < 0) | (lo + ext > n)), axis=0)
    vol = np.prod(ext, axis=0)
    # the longest box of a pair that does not fail (a failing pair may carry
    # any extent: it has no successors)
    top = int(vol[~fail].max()) if (~fail).any() else 0
    gstrides = g.strides[:, None]

    def gen():
        for t in range(top):
            active = (t < vol) & ~fail
            rem = np.full(cells.shape, t, dtype=np.int64)
            idx = np.zeros_like(lo)
            for i in range(g.ndim - 1, -1, -1):
                idx[i] = rem % ext[i]
                rem //= ext[i]
            c = lo + idx
            c = np.where(per, np.mod(c, n), np.clip(c, 0, n - 1))
            yield active, (c * gstrides).sum(axis=0)

    return fail, gen()


def _csr_successors(sys, cells, inputs):
    p = cells * sys.n_inputs + inputs
    a, b = sys.succ_ptr[p], sys.succ_ptr[p + 1]
    fail = b == a
    top = int((b - a).max()) if p.size else 0

    def gen():
        for t in range(top):
            active = (a + t < b)
            yield active, sys.succ[np.where(active, a + t, 0)]

    return fail, gen()


def _pair_costs(art, cells):
    """The running costs of ``cells`` under each input: a function ``u ->
    (M,) float64`` (the cells' cost classes are computed once)."""
    if art.kind == "ode":
        ab = art.abstraction
        g = ab.grid
        j = np.array(np.unravel_index(cells, tuple(g.counts)))
        stride = np.zeros(g.ndim, dtype=np.int64)
        acc = 1
        for i in sorted(ab.cost_dims, reverse=True):
            stride[i] = acc
            acc *= int(g.counts[i])
        kc = (j * stride[:, None]).sum(axis=0)
        return lambda u: ab.cost[kc, u]
    sys = art.system
    return lambda u: sys.cost[cells * sys.n_inputs + u]


def _pair_cost(art, cells, inputs):
    """Running cost of the pairs (cells[i], inputs[i]): (M,) float64."""
    return _pair_costs(art, cells)(inputs)


def _max_over_successors(art, cells, inputs, values, ok_mask=None):
    """(fail, max V over successors, all successors satisfy ok_mask)."""
    succ = _box_successors if art.kind == "ode" else _csr_successors
    fail, gen = succ(art.abstraction if art.kind == "ode" else art.system, cells, inputs)
    mx = np.full(cells.shape, -np.inf)
    allok = np.ones(cells.shape, dtype=bool)
    for active, s in gen:
        mx = np.where(active, np.maximum(mx, values[s]), mx)
        if ok_mask is not None:
            allok &= ~active | ok_mask[s]
    return fail, mx, allok


def _expand(art, cells, inputs):
    """Explicit successor lists of the pairs (cells[i], inputs[i]):
    (fail (M,) bool, succ (K, M) int64, active (K, M) bool)."""
    succ_fn = _box_successors if art.kind == "ode" else _csr_successors
    fail, gen = succ_fn(art.abstraction if art.kind == "ode" else art.system, cells, inputs)
    rows = list(gen)
    if not rows:
        return fail, np.zeros((0, cells.size), np.int64), np.zeros((0, cells.size), bool)
    return fail, np.stack([s for _, s in rows]), np.stack([a for a, _ in rows])


def numpy_work(art, n_pairs):
    """What the numpy engine pays for ``n_pairs`` pairs: pairs times the
    volume of the largest box (box systems) or the longest list (finite
    systems), an upper bound of its steps."""
    if art.kind == "ode":
        ab = art.abstraction
        if ab.ext.size == 0:
            return 0
        vol = np.prod(ab.ext.astype(np.float64), axis=2)
        top = float(vol[ab.valid.astype(bool)].max()) if ab.valid.any() else 0.0
    else:
        ptr = art.system.succ_ptr
        top = float(np.diff(ptr).max()) if ptr.size > 1 else 0.0
    return float(n_pairs) * top


def _kernel_checks(art):
    """The kernels' version of :func:`_max_over_successors` for ``art``: the
    static arrays converted once."""
    from .kernels.compiled import get

    KV = get("verify")
    box_pairs, csr_pairs = KV.box_pairs, KV.csr_pairs

    def mask(m, N):
        if m is None:
            return np.zeros(0, dtype=np.uint8)
        return np.ascontiguousarray(m, dtype=bool).reshape(N).view(np.uint8)

    def outputs(M):
        return np.empty(M, dtype=np.uint8), np.empty(M, dtype=np.float64), np.empty(M, np.uint8)

    threads = kernel_threads()

    def split(kernel, args, cells, inputs, values, ok):
        """``kernel(*args, cells, inputs, values, ok, fail, mx, allok)`` on
        slices of the pairs, over the threads (each pair is checked on its
        own: a slice writes only its outputs)."""
        cells = np.ascontiguousarray(cells, dtype=np.int64)
        inputs = np.ascontiguousarray(inputs, dtype=np.int64)
        values = np.ascontiguousarray(values, dtype=np.float64)
        fail, mx, allok = outputs(cells.size)
        map_slices(lambda i, j: kernel(*args, cells[i:j], inputs[i:j], values, ok, fail[i:j],
                                       mx[i:j], allok[i:j]),
                   cells.size, threads, THREAD_PAIRS)
        return fail.view(bool), mx, allok.view(bool)

    if art.kind == "ode":
        ab = art.abstraction
        g = ab.grid
        counts = np.ascontiguousarray(g.counts, dtype=np.int64)
        periodic = np.ascontiguousarray(g.periodic, dtype=np.uint8)
        strides = np.ascontiguousarray(g.strides, dtype=np.int64)
        cls_stride = np.zeros(g.ndim, dtype=np.int64)
        acc = 1
        for i in sorted(int(i) for i in ab.dep_dims)[::-1]:
            cls_stride[i] = acc
            acc *= int(g.counts[i])
        off_lo = np.ascontiguousarray(ab.off_lo, dtype=np.int32)
        ext = np.ascontiguousarray(ab.ext, dtype=np.int32)
        valid = np.ascontiguousarray(ab.valid, dtype=np.uint8)
        N = g.size

        def run(cells, inputs, values, ok_mask=None):
            return split(box_pairs, (counts, periodic, strides, cls_stride, off_lo, ext, valid),
                         cells, inputs, values, mask(ok_mask, N))
    else:
        sys = art.system
        ptr = np.ascontiguousarray(sys.succ_ptr, dtype=np.int64)
        succ = np.ascontiguousarray(sys.succ, dtype=np.int64)
        nu, N = int(sys.n_inputs), int(sys.n_states)

        def run(cells, inputs, values, ok_mask=None):
            return split(csr_pairs, (nu, ptr, succ), cells, inputs, values, mask(ok_mask, N))
    return run


def _check_engine(engine):
    if engine not in ENGINES:
        raise InputError(f"unknown verify engine {engine!r}; expected one of "
                         f"{', '.join(ENGINES)}")


def choose_engine(art, engine="auto", n_pairs=0):
    """The engine that checks ``n_pairs`` pairs of ``art``: "kernel" or
    "numpy" as asked, and for "auto" numpy while :func:`numpy_work` is at
    most :data:`NUMPY_UP_TO`, else the kernels.

    Raises
    ------
    InputError
        An unknown engine.
    """
    _check_engine(engine)
    if engine == "auto":
        return "numpy" if numpy_work(art, n_pairs) <= NUMPY_UP_TO else "kernel"
    return engine


def successor_checks(art, engine="kernel"):
    """The successor checks of ``art``'s pairs, by ``engine``.

    Parameters
    ----------
    art : Artifact
    engine : {"kernel", "numpy"}
        The kernels of :mod:`symctl.kernels.verify`, or
        :func:`_max_over_successors`.

    Returns
    -------
    callable
        ``check(cells (M,) int64, inputs (M,) int64, values (N,) float64,
        ok_mask (N,) bool or None) -> (fail (M,) bool, max V over successors
        (M,) float64, all successors in ok_mask (M,) bool)``; a failing pair
        has ``-inf`` and True.  Both engines return the same arrays, bit for
        bit.
    """
    if choose_engine(art, engine) == "kernel":
        return _kernel_checks(art)
    return lambda cells, inputs, values, ok_mask=None: _max_over_successors(
        art, cells, inputs, values, ok_mask)


def verify_safety(art, chunk=1 << 16, progress=None, engine="auto"):
    """Check a safety controller (see the module docstring); returns a
    :class:`VerifyReport`.  ``engine``: see :func:`successor_checks`."""
    rep = VerifyReport(objective="safety")
    A = np.asarray(art.controller.allowed, dtype=bool)
    N, nu = A.shape
    W = A.any(axis=1)
    S = np.asarray(art.safe, dtype=bool) & ~np.asarray(art.obstacle, dtype=bool)
    out = np.flatnonzero(W & ~S)
    if out.size:
        rep.add("winning cell outside the safe set (or in an obstacle)", out,
                np.argmax(A[out], axis=1))
    cand = np.flatnonzero(S)
    R = np.flatnonzero(S & ~W)
    rep.checked_cells = int(cand.size)
    total = cand.size * nu
    engine = choose_engine(art, engine, (cand.size + R.size) * nu)
    check = successor_checks(art, engine)
    zeros = np.zeros(N)
    done = 0
    for s in range(0, cand.size, chunk):
        c = cand[s:s + chunk]
        for u in range(nu):
            uu = np.full(c.size, u, dtype=np.int64)
            fail, _, allin = check(c, uu, zeros, W)
            keeps = ~fail & allin
            al = A[c, u]
            bad = al & ~keeps
            if bad.any():
                rep.add("an allowed input leaves the winning set or the domain (not invariant)",
                        c[bad], uu[bad])
            miss = ~al & keeps & W[c]
            if miss.any():
                rep.add("an input that keeps the cell in the winning set is not allowed (the "
                        "permissive set is not exact)", c[miss], uu[miss])
            out = ~al & keeps & ~W[c]
            if out.any():
                rep.add("a safe cell outside the winning set has an input that keeps it in the "
                        "winning set (not a fixpoint)", c[out], uu[out])
            rep.checked_pairs += int(c.size)
            done += c.size
        if progress:
            progress(done, total)
    # the greatest fixpoint: nothing outside W can stay in S forever
    if R.size:
        if engine == "kernel":
            alive = _kleene_rounds(rep, check, R, nu, W, zeros, chunk)
        else:
            alive = _kleene_rounds_numpy(rep, art, R, nu, W)
        inR = alive.reshape(R.size, nu).any(axis=1)
        rest = R[inR]
        if rest.size:
            rep.add("cells outside the winning set can be kept in the safe set forever (not the "
                    "greatest fixpoint)", rest, np.argmax(alive.reshape(R.size, nu)[inR],
                                                          axis=1))
    rep.maximal_checked = True
    return rep


def _kleene_rounds_numpy(rep, art, R, nu, W):
    """The Kleene iteration of :func:`verify_safety` over explicit successor
    lists (:func:`_expand`); returns the pairs of ``R`` (cells x inputs,
    flat) that survive: some successor-closed choice keeps them in ``W ∪
    R``."""
    N = W.size
    cells = np.repeat(R, nu)
    inputs = np.tile(np.arange(nu, dtype=np.int64), R.size)
    fail, succ, active = _expand(art, cells, inputs)
    alive = ~fail
    inR = np.zeros(N, dtype=bool)
    inR[R] = True
    while True:
        rep.rounds += 1
        keep = W | inR
        ok = alive & np.all(~active | keep[succ], axis=0)
        alive = ok
        still = ok.reshape(R.size, nu).any(axis=1)
        if np.array_equal(still, inR[R]):
            break
        inR[R] = still
    return alive


def _kleene_rounds(rep, check, R, nu, W, zeros, chunk):
    """The same iteration as :func:`_kleene_rounds_numpy`, each round
    enumerating the successors of the surviving pairs again (no explicit
    lists: memory stays that of the pairs)."""
    N = W.size
    cells = np.repeat(R, nu)
    inputs = np.tile(np.arange(nu, dtype=np.int64), R.size)
    alive = np.ones(cells.size, dtype=bool)
    inR = np.zeros(N, dtype=bool)
    inR[R] = True
    while True:
        rep.rounds += 1
        keep = W | inR
        idx = np.flatnonzero(alive)
        for s in range(0, idx.size, chunk):
            i = idx[s:s + chunk]
            fail, _, allin = check(cells[i], inputs[i], zeros, keep)
            alive[i] = ~fail & allin
        still = alive.reshape(R.size, nu).any(axis=1)
        if np.array_equal(still, inR[R]):
            break
        inR[R] = still
    return alive


def verify(art, chunk=1 << 16, progress=None, engine="auto"):
    """Check a loaded artifact; returns a :class:`VerifyReport`.

    ``engine`` enumerates the successors (:func:`successor_checks`): "auto"
    (numpy on small files, the kernels of :mod:`symctl.kernels.verify`
    otherwise), "kernel" or "numpy"; every engine gives the same report.

    Raises
    ------
    InputError
        An unknown engine.
    """
    _check_engine(engine)
    if getattr(art, "safety", False):
        return verify_safety(art, chunk, progress, engine)
    rep = VerifyReport()
    ctrl = art.controller
    inp, V = ctrl.input, ctrl.value
    obstacle = art.obstacle
    target = art.target & ~obstacle
    valid = ~obstacle & (target | (inp >= 0))
    nu = art.n_inputs
    cells = np.flatnonzero(inp >= 0)
    rep.checked_cells = int(cells.size)
    bad_sym = np.flatnonzero(((inp >= 0) & obstacle) | ((inp == -2) & ~target))
    if bad_sym.size:
        rep.add("symbol on an obstacle or a non-target cell marked target", bad_sym, inp[bad_sym])
    cand = np.flatnonzero(~target & ~obstacle)
    total = cells.size + (cand.size * nu if art.optimal else 0)
    check = successor_checks(art, choose_engine(art, engine, total))
    done = 0
    for s in range(0, cells.size, chunk):
        c = cells[s:s + chunk]
        u = inp[c].astype(np.int64)
        fail, mx, allok = check(c, u, V, valid)
        rep.checked_pairs += int(c.size)
        if fail.any():
            rep.add("chosen input leaves the domain or is unavailable", c[fail], u[fail])
        bad = ~fail & ~allok
        if bad.any():
            rep.add("a successor under the chosen input is forbidden or has no symbol",
                    c[bad], u[bad])
        if art.optimal:
            g = _pair_cost(art, c, u)
            q = g + mx
            with np.errstate(invalid="ignore"):
                wrong = ~fail & ~(np.abs(q - V[c]) <= TOL * np.maximum(1.0, np.abs(V[c])))
            if wrong.any():
                rep.add("value is not g + max V(successors) under the chosen input",
                        c[wrong], u[wrong])
        done += c.size
        if progress:
            progress(done, total)
    if art.optimal:
        rep.optimal_checked = True
        win = np.isfinite(V)
        if (V[target] != 0).any():
            t = np.flatnonzero(target & (V != 0))
            rep.add("target cell with a non-zero value", t, np.full(t.size, -2))
        for s in range(0, cand.size, chunk):
            c = cand[s:s + chunk]
            cost = _pair_costs(art, c)
            for u in range(nu):
                uu = np.full(c.size, u, dtype=np.int64)
                fail, mx, _ = check(c, uu, V)
                q = np.where(fail, np.inf, cost(u) + mx)
                with np.errstate(invalid="ignore"):
                    better = np.isfinite(q) & (q < V[c] - TOL * np.maximum(1.0, np.abs(q)))
                if better.any():
                    rep.add("an input achieves a lower value than the stored one (not the "
                            "least fixpoint)", c[better], uu[better])
                rep.checked_pairs += int(c.size)
                done += c.size
            if progress:
                progress(done, total)
        lose = np.flatnonzero(~win & (inp >= 0))
        if lose.size:
            rep.add("cell with a symbol but infinite value", lose, inp[lose])
        # (the converse: a finite value claims the cell is won, which only a
        # symbol can do; the checks above never look at such a cell's value)
        claim = np.flatnonzero(win & (inp < 0) & ~target)
        if claim.size:
            rep.add("cell without a symbol but a finite value", claim, inp[claim])
    return rep
