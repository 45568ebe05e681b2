"""symctl.synthesis: the pipeline spec -> abstraction -> controller."""

from __future__ import annotations

import os
from pathlib import Path

import mp_oracle as O
import numpy as np
import pytest

from symctl.spec import load_spec
from symctl.synthesis import synthesize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPECS = Path(ROOT) / "specs"


def test_progress_reports_each_phase_under_its_own_name():
    """A grid's synthesis reports the abstraction (in pairs) and then the
    solve (in cells: at most the cells that are neither target nor
    obstacle), each counting up to its own total; a progress bar labels
    them by these names (the solve was once reported as the abstraction)."""
    calls = []
    art, rep = synthesize(load_spec(os.path.join(ROOT, "specs", "tiny", "demo.yaml")),
                          progress=lambda phase, done, total: calls.append((phase, done, total)))
    phases = [c[0] for c in calls]
    assert set(phases) == {"abstraction", "solve"}
    # the abstraction first, then the solve
    assert phases.index("solve") > max(i for i, p in enumerate(phases) if p == "abstraction")
    free = int((~art.target & ~art.obstacle).sum())
    for name in ("abstraction", "solve"):
        done = [d for p, d, _ in calls if p == name]
        totals = {t for p, _, t in calls if p == name}
        assert len(totals) == 1 and np.all(np.diff(done) >= 0)
        assert done[-1] == totals.pop()
    assert {t for p, _, t in calls if p == "solve"} == {free}


# -- the sets a synthesis solves with, against the spec's own regions ----------
# The masks themselves are checked against brute force in test_grid.py and
# test_measurement.py; here the controller of ``synthesize`` is checked end to
# end by sampling the points the controller may be at: a cell counts as a
# target (or safe) only if every point within the measurement error ``z`` of
# the cell satisfies a target (safe) entry of the spec, box and ``where:``
# condition evaluated exactly (tests/mp_oracle.py); a cell that is not an
# obstacle has no point within ``z`` in an obstacle entry.  Swapping inner and
# outer approximations, or dropping ``z``, fails it.

def _in_entry(entry, names, p):
    """Whether the point ``p`` (d,) lies in the spec entry (closed box, then
    its condition, exactly)."""
    for (a, b), x in zip(entry.bounds, p):
        if not (a <= x <= b):
            return False
    if entry.where is None:
        return True
    return O.truth(entry.where.tree, dict(zip(names, map(float, p)))) is True


def _points(grid, z, cells, rng, k):
    """``k`` points in each cell grown by ``z`` (its corners, pulled in by a
    hair so that an exact face is not the question, and random ones):
    (len(cells), k + 2^d, d)."""
    d = grid.ndim
    idx = np.stack(grid.unravel(cells), axis=1) if len(cells) else np.zeros((0, d), int)
    lo = grid.lower + idx * grid.width - z
    hi = lo + grid.width + 2 * z
    eps = 1e-9 * grid.width
    corners = np.array(np.meshgrid(*[[0, 1]] * d, indexing="ij")).reshape(d, -1).T
    c = lo[:, None, :] + eps + corners[None] * (hi - lo - 2 * eps)[:, None, :]
    r = lo[:, None, :] + rng.random((len(cells), k, d)) * (hi - lo)[:, None, :]
    return np.concatenate([c, r], axis=1)


@pytest.mark.parametrize("name", ["noisy-corridor", "dcdc-small"])
def test_target_safe_and_obstacle_cells_against_the_spec(name):
    spec = load_spec(str(SPECS / "tiny" / f"{name}.yaml"))
    art, _ = synthesize(spec)
    g = art.grid
    z = np.asarray(spec.measurement_error, dtype=float)
    assert (z > 0).all()  # (the cases are chosen with a measurement error)
    names = list(spec.state_names)
    rng = np.random.default_rng(7)
    safety = getattr(art, "safety", False)
    inner_set, entries = (art.safe, spec.safe) if safety else (art.target, spec.targets)
    inner_cells = np.flatnonzero(inner_set & ~art.obstacle)
    assert inner_cells.size > 0
    pick = rng.choice(inner_cells, size=min(400, inner_cells.size), replace=False)
    for P in _points(g, z, pick, rng, 8):
        for p in P:
            assert any(_in_entry(e, names, p) for e in entries), p
    free = np.flatnonzero(~art.obstacle)
    pick = rng.choice(free, size=min(1500, free.size), replace=False)
    for cell, P in zip(pick, _points(g, z, pick, rng, 8)):
        for p in P:
            assert not any(_in_entry(e, names, p) for e in spec.obstacles), (cell, p)
    # (and the sets are not empty approximations: some cells are obstacles)
    assert art.obstacle.any()
