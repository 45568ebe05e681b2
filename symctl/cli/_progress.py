"""tqdm progress bars on stderr for the core's progress callbacks."""

from __future__ import annotations

import sys


class PhaseProgress:
    """A callable ``(phase, done, total)`` that draws one bar per phase."""

    def __init__(self, enabled=True):
        self.enabled = enabled and sys.stderr is not None
        self.bar = None
        self.phase = None

    def __call__(self, phase, done, total):
        if not self.enabled:
            return
        if phase != self.phase:
            self.close()
            self.phase = phase
            from tqdm import tqdm  # (imported only when a bar is drawn: -q never pays it)

            unit = {"abstraction": "pairs", "solve": "cells", "verify": "pairs"}.get(phase, "")
            self.bar = tqdm(total=total, desc=phase, file=sys.stderr, leave=False,
                            unit=f" {unit}" if unit else "", unit_scale=True,
                            dynamic_ncols=True, mininterval=0.2)
        if done > self.bar.n:
            self.bar.update(done - self.bar.n)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
