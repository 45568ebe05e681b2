"""The kernels' faster load from numba's cache (``symctl.kernels._jit``).

The loader skips numba's refresh of its whole target context; these tests
run the same syntheses in fresh processes with and without it and require
the same controllers, bit for bit, and check that the skip really happened
(the refresh imports numba's linalg implementations: a process that only
loaded cached kernels must not have them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Synthesize each spec (argv[1:]) in this fresh process and print, as JSON:
#: whether the fast loader is installed, whether numba's linalg
#: implementations were imported (the refresh does that), the kernels'
#: cache misses (a compile refreshes the context by itself), and a digest
#: of each controller's arrays.
PROBE = """\
import hashlib, json, sys
import numpy as np
import symctl
out = {}
for path in sys.argv[1:]:
    c = symctl.synthesize(path)
    h = hashlib.sha256()
    arrs = [c.value, c.input] + ([c.allowed] if c.objective == "safety" else [])
    for a in arrs:
        h.update(np.ascontiguousarray(a).tobytes())
    out[path] = {"digest": h.hexdigest(), "winning": int(np.isfinite(c.value).sum())}
from symctl.kernels import _jit
from symctl.warmup import dispatchers
misses = 0
for d in dispatchers().values():
    misses += sum(d.stats.cache_misses.values())
print(json.dumps({"installed": _jit.INSTALLED, "linalg": "numba.np.linalg" in sys.modules,
                  "misses": misses, "results": out}))
"""

SPECS = [str(ROOT / "specs/tiny/demo.yaml"), str(ROOT / "specs/tiny/dcdc-small.yaml"),
         str(ROOT / "specs/fig3.yaml")]


def _probe(full_refresh):
    env = {k: v for k, v in os.environ.items() if k != "SYMCTL_NUMBA_FULL_REFRESH"}
    env["SYMCTL_AOT"] = "0"  # numba's kernels (what this loader loads)
    if full_refresh:
        env["SYMCTL_NUMBA_FULL_REFRESH"] = "1"
    r = subprocess.run([sys.executable, "-c", PROBE, *SPECS], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.slow
def test_fast_load_gives_the_same_controllers_and_skips_the_refresh():
    fast = _probe(full_refresh=False)
    full = _probe(full_refresh=True)
    assert fast["installed"] is True
    assert full["installed"] is False
    assert fast["results"] == full["results"]
    assert all(r["winning"] > 0 for r in fast["results"].values())
    # numba's own loader refreshes the context: its linalg is imported
    assert full["linalg"] is True
    if fast["misses"] == 0:
        # every kernel came from the cache: the refresh must not have run
        assert fast["linalg"] is False
