"""Mission planning over a set of controllers (Section V of the paper).

Every target of a mission has its own controller (one artifact per target,
all on the same grid).  The cost of going from a point to a target is that
target's value function at the point's cell (the worst-case cost of its
controller); the cost of going from target ``i`` on to target ``j`` is
controller ``j``'s value at target ``i``'s representative point, the centroid
of the cells of ``i``'s target set.  :func:`plan_order` finds the order of the
remaining targets that minimizes the sum of costs exactly (Held-Karp dynamic
programming over subsets, ``O(2^n n^2)``), optionally ending at a fixed target
(e.g. the base).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: Held-Karp is exact and fast up to this many targets (2^12 * 12^2 steps).
MAX_TARGETS = 12


def plan_order(start, pair, end=None):
    """The order of the targets minimizing the total cost (Held-Karp).

    Parameters
    ----------
    start : ndarray (n,), float64
        Cost from the start position to each target (``inf`` allowed).
    pair : ndarray (n, n), float64
        ``pair[i, j]``: cost from target ``i`` to target ``j``.
    end : ndarray (n,), float64, optional
        Cost from each target to the final target (which is not reordered).

    Returns
    -------
    (order, cost) : (list of int, float)
        ``cost`` is ``inf`` (and ``order`` a best effort) when no finite order
        exists.

    Notes
    -----
    ``C(S, j)``, the least cost of visiting exactly the set ``S`` ending at
    ``j``, satisfies ``C({j}, j) = start[j]`` and ``C(S, j) = min_{i in S\\{j}}
    C(S\\{j}, i) + pair[i, j]``; the answer is ``min_j C(all, j) + end[j]``.
    """
    start = np.asarray(start, dtype=np.float64)
    n = start.shape[0]
    if n == 0:
        return [], 0.0
    if n > MAX_TARGETS:
        raise InputError(f"{n} targets: the exact planner handles at most {MAX_TARGETS}")
    pair = np.asarray(pair, dtype=np.float64)
    full = (1 << n) - 1
    C = np.full((1 << n, n), np.inf)
    P = np.full((1 << n, n), -1, dtype=np.int64)
    for j in range(n):
        C[1 << j, j] = start[j]
    bits = 1 << np.arange(n)
    for S in range(1, full + 1):
        if S & (S - 1) == 0:
            continue
        inS = (S & bits) != 0
        for j in np.flatnonzero(inS):
            prev = S & ~(1 << int(j))
            member = (prev & bits) != 0
            cand = np.where(member, C[prev, :] + pair[:, j], np.inf)
            i = int(np.argmin(cand)) if np.isfinite(cand).any() else int(np.argmax(member))
            C[S, j] = cand[i]
            P[S, j] = i
    last = C[full] + (np.asarray(end, dtype=np.float64) if end is not None else 0.0)
    j = int(np.argmin(last))
    cost = float(last[j])
    order = []
    S = full
    while j >= 0:
        order.append(j)
        i = int(P[S, j])
        S &= ~(1 << j)
        j = i
    return order[::-1], cost


@dataclass
class Plan:
    order: list
    cost: float
    legs: list  # (from, to, cost)


def target_point(art):
    """Representative point of a controller's target: the centroid of its
    target cells, (d,) float64."""
    tgt = np.flatnonzero(art.target & ~art.obstacle)
    if tgt.size == 0:
        raise InputError(f"controller {art.name!r} has no target cell")
    return art.grid.centers(tgt).mean(axis=1)


def value_at(art, point):
    """The value of a controller at a point (``inf`` outside the domain)."""
    c = int(art.grid.locate(np.asarray(point, dtype=np.float64)[None])[0])
    return float(art.controller.value[c]) if c >= 0 else np.inf


def check_same_grid(named):
    """Raise InputError unless all artifacts are reach-avoid controllers
    (recognition and planning read their values as costs to the target) and
    share one grid."""
    items = list(named.items())
    if not items:
        raise InputError("no controllers given (--controller NAME=FILE.h5)")
    for n, a in items:
        if getattr(a, "safety", False):
            raise InputError(f"controller {n}: is a safety controller (objective: safety), which "
                             "has no target and no costs; plan recognition and mission planning "
                             "read a reach-avoid controller's values as costs to its target")
        if a.kind != "ode":
            raise InputError(f"controller {n}: needs a grid controller (kind: ode); this one "
                             "is a finite system")
    n0, a0 = items[0]
    for n, a in items[1:]:
        g, h = a0.grid, a.grid
        if a.kind != "ode" or not (np.array_equal(g.counts, h.counts)
                                   and np.allclose(g.lower, h.lower) and
                                   np.allclose(g.upper, h.upper)):
            raise InputError(f"controllers {n0} and {n} are on different grids; all "
                             "controllers of a mission must share one grid")


def plan(named, position, remaining, end=None):
    """Plan the order of ``remaining`` targets from ``position``.

    Parameters
    ----------
    named : dict name -> Artifact
    position : (d,) array_like
    remaining : list of str
    end : str, optional
        Target to finish at (e.g. ``"base"``).

    Returns
    -------
    Plan
    """
    check_same_grid(named)
    for t in list(remaining) + ([end] if end else []):
        if t not in named:
            raise InputError(f"unknown target {t!r}; controllers: {', '.join(named)}")
    if len(set(remaining)) != len(remaining):
        raise InputError("a target is listed twice in --remaining")
    if end in remaining:
        raise InputError(f"the end target {end!r} is also in --remaining")
    g = next(iter(named.values())).grid
    if g.locate(np.asarray(position, dtype=np.float64)[None])[0] < 0:
        raise InputError("position (" + ", ".join(f"{float(v):g}" for v in position)
                         + ") is outside the domain")
    pts = {t: target_point(named[t]) for t in remaining}
    start = np.array([value_at(named[t], position) for t in remaining])
    pair = np.array([[value_at(named[b], pts[a]) if a != b else 0.0 for b in remaining]
                     for a in remaining])
    endc = np.array([value_at(named[end], pts[t]) for t in remaining]) if end else None
    if not remaining:
        c = value_at(named[end], position) if end else 0.0
        return Plan([end] if end else [], c, [("position", end, c)] if end else [])
    order, cost = plan_order(start, pair, endc)
    names = [remaining[i] for i in order]
    legs = [("position", names[0], float(start[order[0]]))]
    for a, b in zip(order, order[1:]):
        legs.append((remaining[a], remaining[b], float(pair[a, b])))
    if end:
        legs.append((names[-1], end, float(endc[order[-1]])))
        names.append(end)
    return Plan(names, cost, legs)
