"""The benchmark harness's measurement of a whole process (bench/run.py's
run_child): its peak RSS is the child's own, whatever the size of the
process that runs the benchmarks."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import run as R  # noqa: E402  (bench/run.py)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ru_maxrss semantics of Linux")
def test_peak_is_the_childs_own_not_the_parents():
    big = np.ones(300 * 2**20 // 8)  # 300 MB resident in this (the parent) process
    small = R.run_child([sys.executable, "-c", "pass"])
    grow = R.run_child([sys.executable, "-c",
                        "import numpy as np; a = np.ones(200 * 2**20 // 8); print(a.sum() > 0)"])
    assert big.sum() > 0
    assert small.returncode == 0 and small.peak_rss_mb < 60, small
    assert grow.returncode == 0 and grow.stdout == "True\n"
    assert 200 <= grow.peak_rss_mb < 290, grow


def test_exit_status_streams_and_a_missing_program():
    r = R.run_child([sys.executable, "-c",
                     "import sys; print('out'); sys.stderr.write('err'); sys.exit(3)"])
    assert (r.returncode, r.stdout, r.stderr) == (3, "out\n", "err")
    assert r.wall_s > 0
    r = R.run_child(["/nonexistent/program"])
    assert r.returncode == 127 and "/nonexistent/program" in r.stderr
