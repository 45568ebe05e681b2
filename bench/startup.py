"""Start-up, first-run and per-command latencies of the command line, as whole
processes (registered into ``bench/run.py`` as the ``startup`` benchmark).

Every row is the wall time of a child process, from starting it to reaping
it, as a shell pipeline pays it: Python start-up, imports, loading compiled
kernels from numba's cache, the file I/O and the work.  Two anchors measured
in the same run give the floor any command pays on this machine: the bare
interpreter (``python -c pass``) and the imports every command that reads a
controller file needs (numpy, h5py, click); the ``x floor`` column is the
median over the second anchor.

With ``--full`` it also measures the install-time compilation of every kernel
(``python -m symctl.warmup`` with an empty numba cache, what ``make install``
runs once) and a synthesis that compiles its kernels on first use (the first
run before this change).
"""

from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile

import run as R  # bench/run.py (it registers itself under this name before importing us)

#: H_dyn of the two-UAV scenario (specs/mission/firefighting.yaml), inserted
#: into UAV1's controller of target A1.
H_DYN = "x=0.22:0.5,y=0.55:0.58,z=0.5:0.85"

STARTUP_COLUMNS = [
    R.Column("case", "case"),
    R.Column("command", "command"),
    R.Column("runs", "runs"),
    R.Column("min s", "min_s", "{:.3f}"),
    R.Column("median s", "median_s", "{:.3f}"),
    R.Column("x floor", "x_floor", "{:.2f}"),
    R.Column("goal s", "goal_s", "<= {:g}"),
]


def _times(argv, n, env=None, before=None):
    """Wall times of ``n`` runs of ``argv`` (``before()`` runs before each,
    untimed); raises RuntimeError on a failing run."""
    out = []
    for _ in range(n):
        if before is not None:
            before()
        r = R.run_child(argv) if env is None else _run_env(argv, env)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)}: exit {r.returncode}: {r.stderr.strip()[-300:]}")
        out.append(r.wall_s)
    return out


def _run_env(argv, env):
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        return R.run_child(argv)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _short(argv, tmp):
    """The command line as a user types it (the temporary directory as TMP)."""
    def one(a):
        if a.startswith(tmp):
            return "TMP" + a[len(tmp):]
        return os.path.relpath(a, R.ROOT) if os.path.isabs(a) else a

    s = " ".join([os.path.basename(argv[0])] + [one(a) for a in argv[1:]])
    return s if len(s) <= 70 else s[:67] + "..."


@R.benchmark("startup")
def bench_startup(ctx) -> R.Section:
    """start-up, first-run and per-command latencies (whole processes)"""
    sec = R.Section("startup", "start-up, first run and per-command latency (whole processes)",
                    STARTUP_COLUMNS, [])
    n = max(5, ctx.repeat)
    py, exe = sys.executable, ctx.symctl
    uav = os.path.join(ctx.out_dir, "uav-a1.h5")
    if not os.path.exists(uav):
        r = R.run_child([exe, "synthesize", "specs/uav/a1.yaml", "-o", uav, "-q"])
        if r.returncode != 0:
            sec.errors.append(f"specs/uav/a1.yaml: {r.stderr.strip()}")
            return sec
    tmp = tempfile.mkdtemp(prefix="symctl-bench-startup-")
    work = os.path.join(tmp, "uav-a1.h5")
    demo = os.path.join(tmp, "demo.h5")

    def fresh_copy():
        shutil.copy(uav, work)

    cases = [
        ("anchor: interpreter", [py, "-c", "pass"], None, None, None),
        ("anchor: numpy, h5py, click", [py, "-c", "import numpy, h5py, click"], None, None, None),
        ("--version", [exe, "--version"], None, 0.3, None),
        ("--help", [exe, "--help"], None, 0.3, None),
        ("info (UAV, 64,000 cells)", [exe, "info", uav], None, 0.3, None),
        ("insert-obstacle H_dyn (UAV)", [exe, "insert-obstacle", work, "--box", H_DYN, "-q"],
         None, 0.5, fresh_copy),
        ("first synthesize after make install (demo)",
         [exe, "synthesize", "specs/tiny/demo.yaml", "-o", demo, "-q"], None, 10.0, None),
    ]
    if ctx.full:
        cold = os.path.join(tmp, "numba-cache")

        def empty_cache():
            shutil.rmtree(cold, ignore_errors=True)
            os.makedirs(cold)

        cases += [
            ("compile every kernel (make install, empty cache)", [py, "-m", "symctl.warmup"],
             {"NUMBA_CACHE_DIR": cold, "SYMCTL_AOT": "0"}, None, empty_cache),
            ("synthesize demo, compiling on first use (empty cache)",
             [exe, "synthesize", "specs/tiny/demo.yaml", "-o", demo, "-q"],
             {"NUMBA_CACHE_DIR": cold, "SYMCTL_AOT": "0"}, None, empty_cache),
        ]
    floor = None
    try:
        for case, argv, env, goal, before in cases:
            runs = 1 if env else n
            try:
                ts = _times(argv, runs, env=env, before=before)
            except RuntimeError as e:
                sec.errors.append(str(e))
                continue
            med = statistics.median(ts)
            if case.startswith("anchor: numpy"):
                floor = med
            rec = {"case": case, "command": _short(argv, tmp), "runs": runs, "min_s": min(ts),
                   "median_s": med, "x_floor": med / floor if floor else None, "goal_s": goal}
            sec.records.append(rec)
            if goal is not None:
                sec.checks.append(R.Check(subject=case, goal=f"<= {goal:g} s (median)",
                                          measured=med, limit=goal, unit="s",
                                          passed=med <= goal))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return sec
