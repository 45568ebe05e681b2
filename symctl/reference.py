"""Plain numpy reference implementations of the kernels' contracts.

Deliberately simple and slow: the tests run them beside the numba kernels on
small systems.  (``symctl verify`` has its own, equally independent, code in
:mod:`symctl.verification`.)
"""

from __future__ import annotations

import numpy as np


def expand_boxes(ab):
    """Explicit successor lists of a :class:`~symctl.abstraction.BoxAbstraction`.

    Returns
    -------
    succ_ptr : ndarray (N * nu + 1,), int64
    succ : ndarray (n_transitions,), int64
        Successors of pair ``p = x * nu + u``, sorted; empty when the pair
        fails (its box leaves the domain or its successor is not finite).
    """
    g = ab.grid
    N, nu, d = g.size, ab.n_inputs, g.ndim
    lists = []
    ptr = np.zeros(N * nu + 1, dtype=np.int64)
    idx = g.unravel(np.arange(N))  # (d, N)
    cls = (idx * ab.cls_stride[:, None]).sum(axis=0)
    for x in range(N):
        k = cls[x]
        for u in range(nu):
            lo = idx[:, x] + ab.off_lo[k, u]
            ext = ab.ext[k, u]
            cells = []
            ok = bool(ab.valid[k, u])
            for i in range(d):
                r = np.arange(lo[i], lo[i] + ext[i])
                if g.periodic[i]:
                    r = np.unique(np.mod(r, g.counts[i]))
                elif lo[i] < 0 or lo[i] + ext[i] > g.counts[i]:
                    ok = False
                cells.append(r)
            if ok:
                mesh = np.meshgrid(*cells, indexing="ij")
                flat = sum(m.reshape(-1) * s for m, s in zip(mesh, g.strides))
                flat = np.unique(flat)
            else:
                flat = np.zeros(0, dtype=np.int64)
            lists.append(flat)
            ptr[x * nu + u + 1] = ptr[x * nu + u] + len(flat)
    succ = np.concatenate(lists).astype(np.int64) if lists else np.zeros(0, dtype=np.int64)
    return ptr, succ


def pair_costs(ab):
    """Running cost per pair of a box abstraction: (N * nu,) float64."""
    g = ab.grid
    idx = g.unravel(np.arange(g.size))
    ccls = (idx * ab.cost_stride[:, None]).sum(axis=0)
    return ab.cost[ccls].reshape(-1)


def value_iteration(n_states, n_inputs, succ_ptr, succ, cost, target, obstacle):
    """Brute-force min-max value iteration (Jacobi) until nothing changes.

    ``V_{k+1}(x) = min_u [ g(x,u) + max_{y in F(x,u)} V_k(y) ]`` from
    ``V_0 = inf`` off the target, ``0`` on it; obstacle cells stay ``inf``,
    pairs with an empty successor list are unavailable.

    Returns
    -------
    ndarray (n_states,), float64
    """
    nu = n_inputs
    tgt = np.asarray(target, bool) & ~np.asarray(obstacle, bool)
    obs = np.asarray(obstacle, bool)
    V = np.where(tgt, 0.0, np.inf)
    npairs = n_states * nu
    for _ in range(n_states + 2):
        Q = np.full(npairs, np.inf)
        for p in range(npairs):
            a, b = succ_ptr[p], succ_ptr[p + 1]
            if b > a:
                Q[p] = cost[p] + V[succ[a:b]].max()
        newV = Q.reshape(n_states, nu).min(axis=1)
        newV[tgt] = 0.0
        newV[obs] = np.inf
        if np.array_equal(newV, V):
            break
        V = newV
    return V
