"""symctl.synthesis: the pipeline spec -> abstraction -> controller."""

from __future__ import annotations

import os

import numpy as np

from symctl.spec import load_spec
from symctl.synthesis import synthesize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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
