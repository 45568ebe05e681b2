"""From a spec to a controller artifact: abstraction, sets, solver.

The core pipeline behind ``symctl synthesize``; it reports progress through
an optional callback and never prints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .abstraction import build_abstraction
from .artifact import Artifact
from .grid import Grid
from .sets import region_mask
from .solver import BoxArrays, CsrArrays, solve_boxes, solve_finite


@dataclass
class SynthesisReport:
    """Sizes and timings of one synthesis."""

    cells: int
    inputs: int
    pairs: int
    transitions: int
    winning_cells: int
    target_cells: int
    obstacle_cells: int
    seconds: dict = field(default_factory=dict)

    def as_dict(self):
        return {"cells": self.cells, "inputs": self.inputs, "pairs": self.pairs,
                "transitions": self.transitions, "winning_cells": self.winning_cells,
                "target_cells": self.target_cells, "obstacle_cells": self.obstacle_cells,
                "seconds": {k: round(v, 6) for k, v in self.seconds.items()}}


def count_transitions(ab):
    """Number of (cell, input, successor) triples of non-failing pairs: int."""
    g = ab.grid
    lo = ab.off_lo.astype(np.int64)
    ex = ab.ext.astype(np.int64)
    n = g.counts[None, None, :]
    coords = ab.cls_coords[:, None, :]
    dep = np.zeros(g.ndim, dtype=bool)
    dep[ab.dep_dims] = True
    # per class, input and dimension: how many of the class's positions keep the box inside
    inv_ok = np.clip(np.minimum(n - 1, n - lo - ex) - np.maximum(0, -lo) + 1, 0, None)
    dep_ok = ((coords + lo >= 0) & (coords + lo + ex <= n)).astype(np.int64)
    ok = np.where(dep[None, None, :], dep_ok, inv_ok)
    ok = np.where(g.periodic[None, None, :], np.where(dep, 1, n), ok)
    cells = np.prod(ok, axis=2) * ab.valid
    return int((cells * np.prod(ex, axis=2)).sum())


def synthesize(spec, progress=None):
    """Abstract and solve a spec.

    Parameters
    ----------
    spec : OdeSpec or FiniteSpec
    progress : callable, optional
        ``progress(phase, done, total)``.

    Returns
    -------
    (Artifact, SynthesisReport)
    """
    t = {}
    t0 = time.perf_counter()
    if spec.kind == "finite":
        system = CsrArrays.from_spec(spec)
        t["abstraction"] = time.perf_counter() - t0
        target, obstacle = spec.targets.astype(bool), spec.obstacles.astype(bool)
        t1 = time.perf_counter()
        ctrl = solve_finite(system, target, obstacle)
        t["solve"] = time.perf_counter() - t1
        ab = None
        n_inputs = spec.n_inputs
        transitions = int(system.succ.shape[0])
    else:
        cb = (lambda done, total: progress("abstraction", done, total)) if progress else None
        ab = build_abstraction(spec, progress=cb)
        t["abstraction"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        grid: Grid = ab.grid
        z = spec.measurement_error
        target = region_mask(grid, spec.targets, inner=True, margin=z)
        obstacle = region_mask(grid, spec.obstacles, inner=False, margin=z)
        t["sets"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        arr = BoxArrays.from_abstraction(ab)
        cb = (lambda done, total: progress("solve", done, total)) if progress else None
        ctrl = solve_boxes(arr, target, obstacle, progress=cb)
        t["solve"] = time.perf_counter() - t1
        system = None
        n_inputs = ab.n_inputs
        transitions = count_transitions(ab)
    art = Artifact(kind=spec.kind, name=spec.name, spec_text=spec.text, abstraction=ab,
                   system=system, state_names=tuple(spec.state_names),
                   input_names=tuple(spec.input_names), target=target, obstacle=obstacle,
                   controller=ctrl)
    t["total"] = time.perf_counter() - t0
    art.meta["synthesis_seconds"] = t["total"]
    n = art.n_cells
    rep = SynthesisReport(cells=n, inputs=n_inputs, pairs=n * n_inputs, transitions=transitions,
                          winning_cells=int(np.isfinite(ctrl.value).sum()),
                          target_cells=int((target & ~obstacle).sum()),
                          obstacle_cells=int(obstacle.sum()), seconds=t)
    return art, rep
