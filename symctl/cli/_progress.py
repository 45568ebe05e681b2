"""tqdm progress bars on stderr for the core's progress callbacks."""

from __future__ import annotations

import sys

from tqdm import tqdm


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
            self.bar = tqdm(total=total, desc=phase, file=sys.stderr, leave=False,
                            unit="", dynamic_ncols=True, mininterval=0.2)
        self.bar.n = done
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
