"""From a spec to a controller artifact: abstraction, sets, solver (the
reach-avoid solver of :mod:`symctl.solver`, or the safety game of
:mod:`symctl.safety` for ``objective: safety``).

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
from .safety import solve_safety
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
    objective: str = "reach-avoid"
    safe_cells: int = None
    allowed_pairs: int = None
    #: (cell, input) pairs of a grid abstraction that fail because the RK4
    #: error estimate of their nominal successor is outside its regime
    #: (:func:`symctl.abstraction.rk4_unreliable`); None for finite systems
    rk4_unreliable_pairs: int = None

    def as_dict(self):
        d = {"objective": self.objective, "cells": self.cells, "inputs": self.inputs,
             "pairs": self.pairs, "transitions": self.transitions,
             "winning_cells": self.winning_cells, "target_cells": self.target_cells,
             "obstacle_cells": self.obstacle_cells}
        if self.objective == "safety":
            d.update(safe_cells=self.safe_cells, allowed_pairs=self.allowed_pairs)
        if self.rk4_unreliable_pairs is not None:
            d["rk4_unreliable_pairs"] = self.rk4_unreliable_pairs
        d["seconds"] = {k: round(v, 6) for k, v in self.seconds.items()}
        return d


def count_transitions(ab):
    """Number of (cell, input, successor) triples of non-failing pairs: int
    (:func:`symctl.kernels.boxes.count_transitions`, closed form per class
    and input; no successor is enumerated)."""
    from .kernels.compiled import get

    g = ab.grid
    dep = np.zeros(g.ndim, dtype=np.uint8)
    dep[ab.dep_dims] = 1
    return int(get("boxes").count_transitions(
        np.ascontiguousarray(g.counts, dtype=np.int64), g.periodic.astype(np.uint8), dep,
        np.ascontiguousarray(ab.cls_coords, dtype=np.int64), ab.off_lo, ab.ext,
        np.ascontiguousarray(ab.valid, dtype=bool)))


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
    safety = getattr(spec, "objective", "reach-avoid") == "safety"
    safe = None
    cb = (lambda done, total: progress("solve", done, total)) if progress else None
    if spec.kind == "finite":
        system = CsrArrays.from_spec(spec)
        t["abstraction"] = time.perf_counter() - t0
        target, obstacle = spec.targets.astype(bool), spec.obstacles.astype(bool)
        t1 = time.perf_counter()
        if safety:
            safe = spec.safe.astype(bool)
            ctrl = solve_safety(system, safe & ~obstacle, progress=cb)
        else:
            ctrl = solve_finite(system, target, obstacle)
        t["solve"] = time.perf_counter() - t1
        ab = None
        n_inputs = spec.n_inputs
        transitions = int(system.succ.shape[0])
    else:
        acb = (lambda done, total: progress("abstraction", done, total)) if progress else None
        ab = build_abstraction(spec, progress=acb)
        t["abstraction"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        grid: Grid = ab.grid
        z = spec.measurement_error
        obstacle = region_mask(grid, spec.obstacles, inner=False, margin=z)
        if safety:
            # the safe set is inner-approximated (shrunk by z, as a target)
            safe = region_mask(grid, spec.safe, inner=True, margin=z)
            target = np.zeros(grid.size, dtype=bool)
        else:
            target = region_mask(grid, spec.targets, inner=True, margin=z)
        t["sets"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        arr = BoxArrays.from_abstraction(ab)
        if safety:
            ctrl = solve_safety(arr, safe & ~obstacle, progress=cb)
        else:
            ctrl = solve_boxes(arr, target, obstacle, progress=cb)
        t["solve"] = time.perf_counter() - t1
        system = None
        n_inputs = ab.n_inputs
        # (a safety game on cells that are their own classes counted them
        # while it decided the available pairs)
        transitions = getattr(arr, "transitions", None)
        if transitions is None:
            transitions = count_transitions(ab)
    art = Artifact(kind=spec.kind, name=spec.name, spec_text=spec.text, abstraction=ab,
                   system=system, state_names=tuple(spec.state_names),
                   input_names=tuple(spec.input_names), target=target, obstacle=obstacle,
                   controller=ctrl, objective="safety" if safety else "reach-avoid", safe=safe,
                   value_semantics="safety" if safety else "optimal")
    t["total"] = time.perf_counter() - t0
    art.meta["synthesis_seconds"] = t["total"]
    n = art.n_cells
    rep = SynthesisReport(cells=n, inputs=n_inputs, pairs=n * n_inputs, transitions=transitions,
                          winning_cells=int(np.isfinite(ctrl.value).sum()),
                          target_cells=int((target & ~obstacle).sum()),
                          obstacle_cells=int(obstacle.sum()), seconds=t,
                          objective=art.objective,
                          rk4_unreliable_pairs=None if ab is None else
                          int(getattr(ab, "rk4_unreliable_pairs", 0)))
    if safety:
        rep.safe_cells = int((safe & ~obstacle).sum())
        rep.allowed_pairs = int(ctrl.allowed.sum())
    return art, rep
