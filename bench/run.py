#!/usr/bin/env python3
"""symctl benchmarks: problem size, time per phase and peak memory.

``make bench`` runs this script.  Each benchmark runs the real ``symctl``
console script as a child process (so that start-up, imports, the numba cache
and the file write are all counted, as a user would see them), measures the
wall time of the whole process and the child's peak resident set size
(``os.wait4``), prints a table and writes every number to
``artifacts/bench.json``.  See ``bench/README.md``.

Benchmarks are plain functions in :data:`BENCHMARKS`; each takes the
:class:`Context` and returns a :class:`Section` (a table plus goal checks).
Later benchmarks (obstacle insertion, closed-loop simulation, ...) are added by
writing one more function and decorating it with :func:`benchmark`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import glob
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARTIFACTS = os.path.join(ROOT, "artifacts")


# --------------------------------------------------------------------------- specs

@dataclass
class BenchSpec:
    """One spec to synthesize.

    ``heavy`` specs (minutes) run only with ``--full`` or ``SYMCTL_BENCH_FULL=1``
    and are measured once instead of ``--repeat`` times.
    """

    path: str
    heavy: bool = False

    @property
    def name(self) -> str:
        """The file's stem; ``scots-STEM`` for SCOTS's examples (``specs/scots/``),
        whose ``vehicle`` is not the paper's."""
        stem = os.path.splitext(os.path.basename(self.path))[0]
        parent = os.path.basename(os.path.dirname(self.path))
        return f"{parent}-{stem}" if parent == "scots" else stem


#: Specs besides everything under specs/bench/ (added only when the file exists).
EXTRA_SPECS = [
    BenchSpec("specs/scots/vehicle.yaml"),
    BenchSpec("specs/scots/dcdc.yaml"),
    BenchSpec("specs/tiny/vehicle-reduced.yaml"),
    BenchSpec("specs/scots/aircraft.yaml", heavy=True),
    BenchSpec("specs/vehicle.yaml", heavy=True),
]


#: Specs under specs/bench/ that take minutes (with --full only).
HEAVY_BENCH = {"specs/bench/aircraft-box.yaml"}


def bench_specs(full: bool):
    specs = [BenchSpec(r, heavy=r in HEAVY_BENCH) for r in (os.path.relpath(p, ROOT) for p in sorted(
        glob.glob(os.path.join(ROOT, "specs", "bench", "*.yaml")))) if full or r not in HEAVY_BENCH]
    have = {s.path for s in specs}
    for s in EXTRA_SPECS:
        if s.path not in have and os.path.isfile(os.path.join(ROOT, s.path)) and (full or not s.heavy):
            specs.append(s)
    return specs


# --------------------------------------------------------------------------- anchors and goals

@dataclass
class Goal:
    """A target for one measured quantity: ``measured OP limit``."""

    what: str          # human name
    metric: str        # key of the measured record
    op: str            # "<=" or "<"
    limit: float
    unit: str

    def check(self, rec):
        v = rec.get(self.metric)
        if v is None:
            return None
        return v <= self.limit if self.op == "<=" else v < self.limit


#: Reference numbers and goals per spec name (the spec file's stem): none
#: here.  Comparisons with SCOTS v0.2 run SCOTS itself beside symctl in the
#: same run (``bench/scots.py``), so that no SCOTS figure is stored.
ANCHORS = {}


# --------------------------------------------------------------------------- running a child

def symctl_exe():
    """The ``symctl`` console script of the interpreter running this script."""
    exe = os.path.join(os.path.dirname(sys.executable), "symctl")
    if os.access(exe, os.X_OK):
        return exe
    found = shutil.which("symctl")
    if found:
        return found
    sys.exit("bench: the symctl console script was not found (run `make install`)")


@dataclass
class ChildResult:
    returncode: int
    stdout: str
    stderr: str
    wall_s: float
    peak_rss_mb: Optional[float]


#: The launcher of :func:`run_child` (run as ``python -S -I -c``): forks,
#: execs ``argv``, waits with ``os.wait4`` and writes ``wall maxrss status``
#: to the file descriptor it is given.
_LAUNCHER = """\
import os, sys, time
fd, argv = int(sys.argv[1]), sys.argv[2:]
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    try:
        os.execvp(argv[0], argv)
    except OSError as e:
        os.write(2, ("%s: %s\\n" % (argv[0], e)).encode())
    finally:
        os._exit(127)
_, status, ru = os.wait4(pid, 0)
wall = time.perf_counter() - t0
os.write(fd, ("%r %d %d" % (wall, ru.ru_maxrss, status)).encode())
"""


def run_child(argv, cwd=ROOT) -> ChildResult:
    """Run ``argv``; wall time of the whole process and its peak RSS.

    The peak RSS comes from ``os.wait4`` (the rusage of exactly this child,
    unlike the cumulative ``RUSAGE_CHILDREN``), taken by a small launcher
    process that forks and execs ``argv``: on Linux a child's ``ru_maxrss``
    includes the resident size of the process it was forked from before
    its ``exec`` (the kernel keeps the larger of the old and the new image),
    so a child forked from this benchmark process (hundreds of MB after a
    few benchmarks) would report at least that; forked from the launcher
    (a bare ``python -S -I``, about 10 MB) it reports its own peak.  The
    wall time is the launcher's, from its fork to the child's exit.
    """
    with tempfile.TemporaryFile(mode="w+") as err:
        if hasattr(os, "wait4") and hasattr(os, "fork"):
            r, w = os.pipe()
            try:
                p = subprocess.Popen([sys.executable, "-S", "-I", "-c", _LAUNCHER, str(w),
                                      *map(str, argv)], cwd=cwd, stdout=subprocess.PIPE,
                                     stderr=err, text=True, pass_fds=(w,))
                os.close(w)
                w = None
                out = p.stdout.read()
                p.stdout.close()
                p.wait()
                with os.fdopen(r, "rb") as f:
                    r = None
                    msg = f.read().decode()
            finally:
                for fd in (r, w):
                    if fd is not None:
                        os.close(fd)
            if not msg:  # the launcher failed (its traceback is on stderr)
                err.seek(0)
                return ChildResult(p.returncode or 1, out, err.read(), 0.0, None)
            wall_s, maxrss, status = msg.split()
            wall = float(wall_s)
            returncode = os.waitstatus_to_exitcode(int(status))
            # ru_maxrss: KiB on Linux, bytes on macOS
            kib = int(maxrss) / 1024 if sys.platform == "darwin" else int(maxrss)
            peak = kib / 1024
        else:  # pragma: no cover - not POSIX
            t0 = time.perf_counter()
            p = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=err, text=True)
            out = p.stdout.read()
            p.stdout.close()
            p.wait()
            wall = time.perf_counter() - t0
            returncode, peak = p.returncode, None
        err.seek(0)
        return ChildResult(returncode, out, err.read(), wall, peak)


# --------------------------------------------------------------------------- benchmark registry

@dataclass
class Context:
    full: bool
    repeat: int
    warmup: bool
    symctl: str
    out_dir: str = ARTIFACTS
    #: a SCOTS v0.2 checkout (``--scots``; None: bench/scots.py's default)
    scots: Optional[str] = None


@dataclass
class Column:
    title: str
    key: str
    fmt: str = "{}"

    def cell(self, rec):
        v = rec.get(self.key)
        if v is None:
            return "-"
        try:
            return self.fmt.format(v)
        except (ValueError, TypeError):
            return str(v)


@dataclass
class Check:
    subject: str
    goal: str
    measured: Optional[float]
    limit: float
    unit: str
    reference: Optional[float] = None
    reference_name: str = ""
    passed: Optional[bool] = None


@dataclass
class Section:
    """What a benchmark returns: a table and goal checks."""

    name: str
    title: str
    columns: list
    records: list
    checks: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    notes: list = field(default_factory=list)  # (lines printed after the goals)


#: The benchmarks, in order.  Each is ``fn(ctx) -> Section``.
BENCHMARKS: list = []



def controller_file(ctx, spec, out):
    """Synthesize ``spec`` (a path relative to the repository) into ``out``
    unless ``out`` exists and is newer than the spec; returns None, or the
    error message of a failed synthesis."""
    p = os.path.join(ROOT, spec)
    if os.path.exists(out) and os.path.getmtime(out) >= os.path.getmtime(p):
        return None
    r = run_child([ctx.symctl, "synthesize", spec, "-o", out, "-q"])
    return None if r.returncode == 0 else f"{spec}: {r.stderr.strip()}"

def benchmark(name: str):
    """Register ``fn(ctx) -> Section`` under ``name`` (``--only NAME``)."""

    def deco(fn: Callable):
        fn.bench_name = name
        BENCHMARKS.append(fn)
        return fn

    return deco


# --------------------------------------------------------------------------- synthesize

SYNTH_COLUMNS = [
    Column("spec", "spec"),
    Column("cells", "cells", "{:,}"),
    Column("inputs", "inputs", "{:,}"),
    Column("pairs", "pairs", "{:,}"),
    Column("transitions", "transitions", "{:,}"),
    Column("winning", "winning_cells", "{:,}"),
    Column("abstr s", "abstraction_s", "{:.3f}"),
    Column("solve s", "solve_s", "{:.3f}"),
    Column("write s", "write_s", "{:.3f}"),
    Column("process s", "process_s", "{:.3f}"),
    Column("wall s", "wall_s", "{:.3f}"),
    Column("peak MB", "peak_rss_mb", "{:.0f}"),
]


def _median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


@benchmark("synthesize")
def bench_synthesize(ctx: Context) -> Section:
    """``symctl synthesize SPEC -o artifacts/bench-NAME.h5 --json --quiet``."""
    sec = Section("synthesize", "symctl synthesize (median of the measured runs; "
                  "peak = largest)", SYNTH_COLUMNS, [])
    for bs in bench_specs(ctx.full):
        out = os.path.join(ctx.out_dir, f"bench-{bs.name}.h5")
        argv = [ctx.symctl, "synthesize", bs.path, "-o", out, "--json", "--quiet"]
        n = 1 if bs.heavy else ctx.repeat
        print(f"bench: {bs.path}: {'warm-up + ' if ctx.warmup else ''}{n} measured run(s)",
              file=sys.stderr, flush=True)
        runs = []
        failed = None
        for i in range((1 if ctx.warmup else 0) + n):
            r = run_child(argv)
            if r.returncode != 0:
                failed = r
                break
            if ctx.warmup and i == 0:
                continue
            runs.append((r, json.loads(r.stdout)))
        if failed is not None:
            msg = (failed.stderr.strip().splitlines() or ["(no message)"])[-1]
            sec.errors.append(f"{bs.path}: exit {failed.returncode}: {msg}")
            sec.records.append({"spec": bs.name, "path": bs.path, "error": msg})
            continue
        first = runs[0][1]
        secs = [d["seconds"] for _, d in runs]
        rec = {
            "spec": bs.name, "path": bs.path, "spec_name": first.get("spec"),
            "output": os.path.relpath(out, ROOT), "runs": len(runs),
            **{k: first[k] for k in ("cells", "inputs", "pairs", "transitions", "winning_cells",
                                     "target_cells", "obstacle_cells") if k in first},
        }
        for phase in ("abstraction", "sets", "solve", "total", "write", "process"):
            rec[f"{phase}_s"] = _median([s.get(phase) for s in secs])
        rec["compute_s"] = _median([s.get("abstraction", 0) + s.get("sets", 0) + s.get("solve", 0)
                                    for s in secs])
        rec["wall_s"] = _median([r.wall_s for r, _ in runs])
        # every run, for judging the noise (the table shows medians)
        rec["wall_s_all"] = [round(r.wall_s, 4) for r, _ in runs]
        rec["compute_s_all"] = [round(s.get("abstraction", 0) + s.get("sets", 0)
                                      + s.get("solve", 0), 4) for s in secs]
        peaks = [r.peak_rss_mb for r, _ in runs if r.peak_rss_mb is not None]
        rec["peak_rss_mb"] = max(peaks) if peaks else None
        rec["file_bytes"] = os.path.getsize(out) if os.path.exists(out) else None
        sec.records.append(rec)
        anchor = ANCHORS.get(bs.name)
        if anchor:
            ref = anchor["values"]
            for g in anchor["goals"]:
                refv = ref.get(g.metric)
                if g.metric == "compute_s":
                    refv = ref.get("abstraction_s", 0) + ref.get("solve_s", 0)
                sec.checks.append(Check(
                    subject=bs.name, goal=f"{g.what} {g.op} {g.limit:g} {g.unit}",
                    measured=rec.get(g.metric), limit=g.limit, unit=g.unit,
                    reference=refv, reference_name=anchor["reference"], passed=g.check(rec)))
    return sec


# --------------------------------------------------------------------------- insertion

INSERT_COLUMNS = [
    Column("case", "case"),
    Column("cells", "cells", "{:,}"),
    Column("mode", "mode"),
    Column("obst cells", "obstacle_cells", "{:,}"),
    Column("forbidden", "newly_forbidden", "{:,}"),
    Column("switched", "switched", "{:,}"),
    Column("affected", "affected", "{:,}"),
    Column("insert ms", "insert_ms", "{:.1f}"),
    Column("resynth ms", "resynth_ms", "{:.0f}"),
    Column("ratio", "ratio", "{:.3f}"),
    Column("command s", "command_s", "{:.3f}"),
    Column("process s", "process_s", "{:.3f}"),
]

_SCALING_SPEC = """\
symctl: 1
name: bench-insert-{n}
description: kinematic 3-D point mass (as the UAV) on an {n}^3 grid, for the flat-time check
states:
  - {{name: x, lower: 0, upper: {L}, width: 0.05}}
  - {{name: y, lower: 0, upper: {L}, width: 0.05}}
  - {{name: z, lower: 0, upper: 1, width: 0.05}}
inputs:
  - {{name: vx, values: [-0.3, 0, 0.3]}}
  - {{name: vy, values: [-0.3, 0, 0.3]}}
  - {{name: vz, values: [-0.3, 0, 0.3]}}
sampling_time: 0.25
disturbance: {{x: 0.01, y: 0.01, z: 0.01}}
growth_bound: {{}}
dynamics: {{x: vx, y: vy, z: vz}}
target:
  - {{x: [0, 0.3], y: [0, 0.3], z: [0, 0.3]}}
"""


def _inprocess_insert(art_path, boxes, mode, repeat=5):
    """Fastest of ``repeat`` in-process insertions of the box ``boxes`` (a list
    of (lo, hi)) into fresh copies of a controller that is operating: its
    kernel arrays are in memory already (as in ``symctl simulate``), so the
    time is the insertion's alone.  Returns (seconds, report, prepare seconds)."""
    from symctl import artifact
    from symctl.insertion import insert, obstacle_cells, system_arrays
    from symctl.spec import Box

    times, prep, rep = [], [], None
    for i in range(repeat + 1):  # the first call warms the numba cache
        a = artifact.load(art_path)
        m = obstacle_cells(a, [Box(boxes)])
        t0 = time.perf_counter()
        system_arrays(a).system()
        t1 = time.perf_counter()
        rep = insert(a, m, mode)
        if i:
            times.append(time.perf_counter() - t1)
            prep.append(t1 - t0)
    return min(times), rep, min(prep)


def _resynth_seconds(spec_path, repeat=3):
    """Fastest of ``repeat`` in-process syntheses after a warm-up (the same
    statistic as :func:`_inprocess_insert`'s, so that their ratio compares
    like with like)."""
    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    spec = load_spec(spec_path)
    synthesize(spec)  # warm
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        synthesize(spec)
        times.append(time.perf_counter() - t0)
    return min(times)


def _cli_insert(ctx, art_path, box_args, mode):
    tmp = art_path + ".bench-copy.h5"
    shutil.copy(art_path, tmp)
    try:
        r = run_child([ctx.symctl, "insert-obstacle", tmp, *box_args, "--mode", mode, "--json",
                       "-q"])
        if r.returncode != 0:
            raise RuntimeError(r.stderr.strip().splitlines()[-1])
        return r.wall_s, json.loads(r.stdout)
    finally:
        for f in glob.glob(tmp + "*"):
            os.unlink(f)


@benchmark("insertion")
def bench_insertion(ctx: Context) -> Section:
    """obstacle insertion: latency, repair vs re-synthesis, time vs grid size"""
    sec = Section("insertion", "symctl insert-obstacle (insert ms: in-process, fastest of 5, "
                  "kernel arrays built; resynth ms: a full synthesis, fastest of 3; command s: the command "
                  "from opening the file to the renamed patched file; process s: the whole "
                  "process, Python start-up and JIT cache loading included)", INSERT_COLUMNS, [])
    work = tempfile.mkdtemp(prefix="symctl-bench-")
    try:
        # 1. a small obstacle on growing grids: the time follows the affected region
        small = []
        for n in (20, 40, 80, 120):
            L = round(n * 0.05, 2)
            spec = os.path.join(work, f"grid{n}.yaml")
            with open(spec, "w") as fh:
                fh.write(_SCALING_SPEC.format(n=n, L=L))
            out = os.path.join(work, f"grid{n}.h5")
            r = run_child([ctx.symctl, "synthesize", spec, "-o", out, "-q", "--json"])
            if r.returncode != 0:
                sec.errors.append(f"grid {n}: {r.stderr.strip()}")
                continue
            cells = json.loads(r.stdout)["cells"]
            box = [(0.5, 0.6), (0.5, 0.6), (0.3, 0.5)]
            resynth = _resynth_seconds(spec)
            for mode in ("stopgap", "optimal"):
                t, rep, _ = _inprocess_insert(out, box, mode)
                wall, d = _cli_insert(ctx, out, ["--box", "x=0.5:0.6,y=0.5:0.6,z=0.3:0.5"], mode)
                rec = {"case": f"small box, {n}x{n}x20", "cells": cells, "mode": mode,
                       "insert_ms": 1000 * t, "resynth_ms": 1000 * resynth,
                       "ratio": t / resynth, "command_s": d["seconds"]["process_total"],
                       "process_s": wall, **{
                           k: getattr(rep, k) for k in ("obstacle_cells", "newly_forbidden",
                                                        "switched", "lost_symbol", "affected")}}
                sec.records.append(rec)
                small.append(rec)
        # stopgap: the time itself stays flat; optimal: its work follows the
        # affected region (the cells whose optimal value increases), which
        # grows with the grid here (the obstacle's shadow lengthens), so the
        # time per affected cell stays flat
        for mode, key, what in (("stopgap", "insert_ms", "time"),
                                ("optimal", "per_cell_us", "time per affected cell")):
            rows = [r for r in small if r["mode"] == mode]
            for r in rows:
                r["per_cell_us"] = 1000 * r["insert_ms"] / max(r["affected"], 1)
            if len(rows) >= 2:
                growth = rows[-1][key] / rows[0][key]
                c0, c1 = rows[0]["cells"], rows[-1]["cells"]
                sec.checks.append(Check(
                    subject=f"small box, {mode}",
                    goal=f"about flat over {c0:,}..{c1:,} cells (x{c1 / c0:.0f}): {what} grows "
                         "<= x3", measured=growth, limit=3.0, unit="x", passed=growth <= 3.0))
        opt = [r for r in small if r["mode"] == "optimal"]
        if opt:
            big = opt[-1]
            sec.checks.append(Check(
                subject="optimal repair",
                goal=f"<= 10 % of a full re-synthesis (small box, {big['cells']:,} cells, "
                     f"{100 * big['affected'] / big['cells']:.1f} % affected)",
                measured=100 * big["ratio"], limit=10.0, unit="%", passed=big["ratio"] <= 0.10))
        # 2. H_dyn on the UAV controller towards the base
        uav = os.path.join(ROOT, "specs", "uav", "base.yaml")
        if os.path.exists(uav):
            out = os.path.join(work, "uav-base.h5")
            r = run_child([ctx.symctl, "synthesize", uav, "-o", out, "-q", "--json"])
            if r.returncode == 0:
                hdyn = [(0.22, 0.5), (0.55, 0.58), (0.50, 0.85)]
                t, rep, _ = _inprocess_insert(out, hdyn, "stopgap")
                wall, _ = _cli_insert(ctx, out, ["--box", "x=0.22:0.5,y=0.55:0.58,z=0.5:0.85"]
                                      if "name: x" in open(uav).read() else
                                      ["--box", "0.22:0.5,0.55:0.58,0.5:0.85"], "stopgap")
                rec = {"case": "UAV H_dyn", "cells": json.loads(r.stdout)["cells"],
                       "mode": "stopgap", "insert_ms": 1000 * t, "process_s": wall,
                       **{k: getattr(rep, k) for k in ("obstacle_cells", "newly_forbidden",
                                                       "switched")}}
                sec.records.append(rec)
                sec.checks.append(Check(subject="UAV H_dyn", goal="stopgap <= 50 ms",
                                        measured=1000 * t, limit=50.0, unit="ms",
                                        reference=276.0, reference_name="paper",
                                        passed=t <= 0.05))
            else:
                sec.errors.append(f"{uav}: {r.stderr.strip()}")
        # 3. H0 and H1 on the vehicle (the full 4-D controller with --full)
        cases = [("specs/tiny/vehicle-reduced.yaml", False)]
        if ctx.full:
            cases.append(("specs/vehicle.yaml", True))
        for path, full_grid in cases:
            p = os.path.join(ROOT, path)
            if not os.path.exists(p):
                continue
            name = os.path.splitext(os.path.basename(path))[0]
            out = os.path.join(ctx.out_dir, f"bench-{name}.h5")
            err = controller_file(ctx, path, out)
            if err:
                sec.errors.append(err)
                continue
            from symctl import artifact
            cells = artifact.load(out).n_cells
            for label, box in (("H0", "x1=20:40,x2=0:4"), ("H1", "x1=20:40,x2=0:8,x4=12:18")):
                wall, d = _cli_insert(ctx, out, ["--box", box], "stopgap")
                rec = {"case": f"{name} {label}", "cells": cells, "mode": "stopgap",
                       "insert_ms": 1000 * d["seconds"]["total"],
                       "command_s": d["seconds"]["process_total"], "process_s": wall,
                       **{k: d[k] for k in ("obstacle_cells", "newly_forbidden", "switched",
                                            "affected")}}
                sec.records.append(rec)
                if full_grid:
                    sec.checks.append(Check(subject=f"vehicle {label}", goal="<= 1 s incl. file I/O",
                                            measured=rec["command_s"], limit=1.0, unit="s",
                                            reference=25.0 if label == "H0" else 11.0,
                                            reference_name="paper, 24 threads",
                                            passed=rec["command_s"] <= 1.0))
            # the exact repair of a small box on the road: most of the cells
            # upstream route past it, so a large part of the winning set is
            # affected (informative; the synthesis time is the file's own)
            syn = artifact.load(out).meta.get("synthesis_seconds")
            wall, d = _cli_insert(ctx, out, ["--box", "x1=30:31,x2=5:6"], "optimal")
            t = d["seconds"]["total"]
            sec.records.append({
                "case": f"{name} 1x1 m box", "cells": cells, "mode": "optimal",
                "insert_ms": 1000 * t, "resynth_ms": 1000 * syn if syn else None,
                "ratio": t / syn if syn else None, "command_s": d["seconds"]["process_total"],
                "process_s": wall, **{k: d[k] for k in ("obstacle_cells", "newly_forbidden",
                                                        "switched", "affected")}})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return sec


# --------------------------------------------------------------------------- simulation

SIM_COLUMNS = [
    Column("controller", "case"),
    Column("cells", "cells", "{:,}"),
    Column("runs", "runs", "{:,}"),
    Column("steps", "steps", "{:,}"),
    Column("seconds", "seconds", "{:.2f}"),
    Column("steps/s", "steps_per_s", "{:,.0f}"),
    Column("success", "success_rate", "{:.3f}"),
]


@benchmark("simulate")
def bench_simulate(ctx: Context) -> Section:
    """closed-loop Monte Carlo on the real ODE: steps per second"""
    from symctl import artifact
    from symctl.simulation import simulate, summary, winning_starts
    from symctl.spec import load_spec

    sec = Section("simulate", "symctl simulate --runs 1000 (in-process, fastest of 3; cell "
                  "lookup + RK4 of the ODE with twice the spec's substeps + disturbance)",
                  SIM_COLUMNS, [])
    cases = [("specs/tiny/vehicle-reduced.yaml", "bench-vehicle-reduced.h5")]
    if ctx.full or os.path.exists(os.path.join(ctx.out_dir, "vehicle.h5")):
        cases.append(("specs/vehicle.yaml", "vehicle.h5"))
    for path, fname in cases:
        out = os.path.join(ctx.out_dir, fname)
        if not os.path.exists(out):
            if fname == "vehicle.h5" and not ctx.full:
                continue
            r = run_child([ctx.symctl, "synthesize", path, "-o", out, "-q"])
            if r.returncode != 0:
                sec.errors.append(f"{path}: {r.stderr.strip()}")
                continue
        art = artifact.load(out)
        spec = load_spec(art.spec_text)
        X0 = winning_starts(art, 1000, seed=1)
        simulate(art, spec, X0[:10], steps=5, seed=1)  # warm
        # the fastest of 3 runs (the same seed: the same steps), as the
        # insertion's and the re-synthesis's times: one run swung between
        # 67k and 138k steps/s across runs of one day
        dt = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            tr = simulate(art, spec, X0, steps=300, seed=2)
            dt = min(dt, time.perf_counter() - t0)
        steps = int(tr.steps.sum())
        rec = {"case": os.path.basename(path), "cells": art.n_cells, "runs": 1000,
               "steps": steps, "seconds": dt, "steps_per_s": steps / dt,
               "success_rate": summary(tr)["success_rate"]}
        sec.records.append(rec)
        sec.checks.append(Check(subject=rec["case"], goal=">= 100,000 closed-loop steps/s",
                                measured=steps / dt, limit=1e5, unit="steps/s",
                                passed=steps / dt >= 1e5))
    return sec


# --------------------------------------------------------------------------- verify

VERIFY_COLUMNS = [
    Column("controller", "case"),
    Column("cells", "cells", "{:,}"),
    Column("pairs checked", "checked_pairs", "{:,}"),
    Column("process s", "process_s", "{:.2f}"),
    Column("peak MB", "peak_rss_mb", "{:.0f}"),
    Column("kernel s", "kernel_s", "{:.3f}"),
    Column("numpy s", "numpy_s", "{:.3f}"),
    Column("numpy/kernel", "ratio", "{:.1f}"),
]


@benchmark("verify")
def bench_verify(ctx: Context) -> Section:
    """symctl verify: the whole command, and its two engines in-process"""
    from symctl import artifact
    from symctl.verification import verify

    sec = Section("verify", "symctl verify FILE --json -q (process s: the whole command; kernel "
                  "s / numpy s: verify() in-process with each engine, the same report; numpy "
                  "on vehicle-reduced only with --full: minutes)", VERIFY_COLUMNS, [])
    cases = [("specs/tiny/vehicle-small.yaml", False), ("specs/scots/dcdc.yaml", False),
             ("specs/tiny/vehicle-reduced.yaml", True)]
    for path, heavy in cases:
        name = BenchSpec(path).name
        out = os.path.join(ctx.out_dir, f"bench-{name}.h5")
        err = controller_file(ctx, path, out)
        if err:
            sec.errors.append(err)
            continue
        r = run_child([ctx.symctl, "verify", out, "--json", "-q"])
        if r.returncode != 0:
            sec.errors.append(f"verify {out}: exit {r.returncode}: {r.stderr.strip()}")
            continue
        d = json.loads(r.stdout)
        art = artifact.load(out)
        verify(art, engine="kernel")  # (loads the kernels)
        t0 = time.perf_counter()
        rep = verify(art, engine="kernel")
        rec = {"case": name, "cells": art.n_cells, "checked_pairs": d["checked_pairs"],
               "process_s": r.wall_s, "peak_rss_mb": r.peak_rss_mb,
               "kernel_s": time.perf_counter() - t0}
        if ctx.full or not heavy:
            t0 = time.perf_counter()
            ref = verify(art, engine="numpy")
            rec["numpy_s"] = time.perf_counter() - t0
            rec["ratio"] = rec["numpy_s"] / rec["kernel_s"]
            if ref.as_dict() != rep.as_dict():
                sec.errors.append(f"{name}: the engines' reports differ")
        sec.records.append(rec)
        if name == "vehicle-reduced":
            sec.checks.append(Check(subject=name, goal="symctl verify <= 10 s",
                                    measured=r.wall_s, limit=10.0, unit="s",
                                    passed=r.wall_s <= 10.0))
    return sec


# --------------------------------------------------------------------------- mission

MISSION_COLUMNS = [
    Column("what", "case"),
    Column("size", "size"),
    Column("ms", "ms", "{:.3f}"),
]


@benchmark("mission")
def bench_mission(ctx: Context) -> Section:
    """plan recognition per observation and candidate; Held-Karp mission planning"""
    import numpy as np

    from symctl import artifact
    from symctl.mission import plan_order
    from symctl.recognition import recognize
    from symctl.simulation import simulate, winning_starts
    from symctl.spec import load_spec

    sec = Section("mission", "recognize and mission-plan (in-process)", MISSION_COLUMNS, [])
    rng = np.random.default_rng(0)
    for n in (8, 12):
        times = []
        for _ in range(5):
            start, pair, end = rng.uniform(1, 10, n), rng.uniform(1, 10, (n, n)), rng.uniform(1, 10, n)
            t0 = time.perf_counter()
            plan_order(start, pair, end)
            times.append(time.perf_counter() - t0)
        ms = 1000 * min(times)
        sec.records.append({"case": "mission-plan (Held-Karp)", "size": f"{n} targets", "ms": ms})
        if n == 8:
            sec.checks.append(Check(subject="mission-plan", goal="<= 50 ms for 8 targets",
                                    measured=ms, limit=50.0, unit="ms", passed=ms <= 50.0))
    names = ["a1", "a2", "a3", "a4", "base"]
    paths = {t: os.path.join(ctx.out_dir, f"uav-{t}.h5") for t in names + ["base1", "base2"]}
    for t, p in paths.items():
        err = controller_file(ctx, f"specs/uav/{t}.yaml", p)
        if err:
            sec.errors.append(err)
            return sec
    named = {t: artifact.load(paths[t]) for t in names}
    specs = {t: load_spec(a.spec_text) for t, a in named.items()}
    x0 = winning_starts(named["a3"], 1, seed=3)
    tr = simulate(named["a3"], specs["a3"], x0, steps=400, seed=4)
    X = tr.states[: int(tr.steps[0]) + 1, 0]
    recognize(named, specs, X[:3])  # warm
    t0 = time.perf_counter()
    recognize(named, specs, X)
    dt = time.perf_counter() - t0
    per = 1000 * dt / (len(X) * len(names))
    sec.records.append({"case": "recognize, per observation and candidate",
                        "size": f"{len(X)} obs x {len(names)} candidates", "ms": per})
    sec.checks.append(Check(subject="recognize", goal="<= 1 ms per observation per candidate",
                            measured=per, limit=1.0, unit="ms", passed=per <= 1.0))
    # the whole two-UAV scenario, as a user runs it
    r = run_child([ctx.symctl, "mission-run", "specs/mission/firefighting.yaml", "-q"])
    if r.returncode == 0:
        steps = json.loads(r.stdout.splitlines()[-1])["steps"]
        sec.records.append({"case": "mission-run (whole scenario, process)",
                            "size": f"2 UAVs x {steps} steps", "ms": 1000 * r.wall_s})
        sec.checks.append(Check(subject="scenario", goal="<= 60 s after the controllers exist",
                                measured=r.wall_s, limit=60.0, unit="s", passed=r.wall_s <= 60))
    else:
        sec.errors.append(f"mission-run: {r.stderr.strip()}")
    return sec


# benchmarks in modules of their own (bench/*.py), registered here
sys.modules.setdefault("run", sys.modules[__name__])
import ca  # noqa: E402
import dist_bench  # noqa: E402  (block-decomposed synthesis on Dask; not named distributed.py)
import scots  # noqa: E402,F401  (registers itself with ``run.benchmark``)
import solver  # noqa: E402,F401  (registers itself with ``run.benchmark``)
import startup  # noqa: E402,F401  (registers itself with ``run.benchmark``)

ca.register(sys.modules[__name__])
dist_bench.register(sys.modules[__name__])


# --------------------------------------------------------------------------- output

def render_table(columns, records):
    """Plain-text table: first column left-aligned, the others right-aligned."""
    head = [c.title for c in columns]
    rows = [[c.cell(rec) for c in columns] for rec in records if "error" not in rec]
    widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(columns))]

    def line(r):
        return "  ".join([r[0].ljust(widths[0])] + [r[i].rjust(widths[i]) for i in range(1, len(r))])

    lines = [line(head), "  ".join("-" * w for w in widths)]
    for rec in records:
        if "error" in rec:
            lines.append(f"{rec['spec'].ljust(widths[0])}  ERROR: {rec['error']}")
        else:
            lines.append(line([c.cell(rec) for c in columns]))
    return "\n".join(lines)


def render_checks(checks):
    lines = []
    for c in checks:
        m = "-" if c.measured is None else f"{c.measured:.3f} {c.unit}"
        ref = "" if c.reference is None else f"   ({c.reference_name}: {c.reference:g} {c.unit})"
        verdict = {True: "PASS", False: "FAIL", None: "n/a "}[c.passed]
        lines.append(f"  {verdict}  {c.subject}: {c.goal}: measured {m}{ref}")
    return "\n".join(lines)


def machine_info():
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):
        load = None
    return {"host": platform.node(), "platform": platform.platform(), "python": platform.python_version(),
            "cpu": cpu, "cpu_count": os.cpu_count(), "loadavg_at_start": load}


def symctl_version(exe):
    try:
        r = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
        return r.stdout.strip().split()[-1] if r.returncode == 0 and r.stdout.strip() else None
    except (OSError, subprocess.SubprocessError):
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description="symctl benchmarks (see bench/README.md)")
    ap.add_argument("--full", action="store_true",
                    help="also run the heavy specs (specs/vehicle.yaml, minutes); "
                         "same as SYMCTL_BENCH_FULL=1")
    ap.add_argument("--repeat", type=int, default=3,
                    help="measured runs per spec after the warm-up (default 3; heavy specs: 1)")
    ap.add_argument("--no-warmup", action="store_true",
                    help="skip the warm-up run that fills the numba cache")
    ap.add_argument("--only", action="append", metavar="NAME",
                    help="run only this benchmark (repeatable); see --list")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument("--json", dest="json_path", default=os.path.join(ARTIFACTS, "bench.json"),
                    help="where to write the results (default artifacts/bench.json)")
    ap.add_argument("--check", action="store_true",
                    help="exit with status 1 when a goal FAILs (default: report only)")
    ap.add_argument("--scots", metavar="DIR",
                    help="a SCOTS v0.2 checkout for the side-by-side benchmark (default: "
                         "../shared/anchors/scots-v0.2 beside the repository, or "
                         "/work/shared/anchors/scots-v0.2, when it exists)")
    args = ap.parse_args(argv)
    try:
        sys.stdout.reconfigure(line_buffering=True)  # keep stdout and stderr in order
    except AttributeError:  # pragma: no cover
        pass

    if args.list:
        for fn in BENCHMARKS:
            print(f"{fn.bench_name:14s} {(fn.__doc__ or '').strip().splitlines()[0]}")
        return 0
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    full = args.full or os.environ.get("SYMCTL_BENCH_FULL", "") not in ("", "0")
    os.makedirs(ARTIFACTS, exist_ok=True)
    exe = symctl_exe()
    ctx = Context(full=full, repeat=args.repeat, warmup=not args.no_warmup, symctl=exe,
                  scots=args.scots)
    selected = [fn for fn in BENCHMARKS if not args.only or fn.bench_name in args.only]
    unknown = set(args.only or ()) - {fn.bench_name for fn in BENCHMARKS}
    if unknown:
        ap.error(f"unknown benchmark(s): {', '.join(sorted(unknown))}")

    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    machine = machine_info()
    load, ncpu = machine["loadavg_at_start"], machine["cpu_count"] or 1
    if load and load[0] > 0.5 * ncpu:
        print(f"bench: warning: load average {load[0]:g} on {ncpu} CPUs; "
              "timings will be noisy", file=sys.stderr, flush=True)
    sections = []
    for fn in selected:
        sec = fn(ctx)
        sections.append(sec)
        print(f"\n== {sec.title}\n")
        print(render_table(sec.columns, sec.records))
        if sec.checks:
            print("\ngoals:")
            print(render_checks(sec.checks))
        if sec.notes:
            print("\nnotes:")
            for n in sec.notes:
                print(f"  {n}")
        for e in sec.errors:
            print(f"\nbench: error: {e}", file=sys.stderr)

    result = {
        "started": started,
        "symctl_version": symctl_version(exe),
        "machine": machine,
        "full": full,
        "repeat": args.repeat,
        "warmup": ctx.warmup,
        "benchmarks": {
            sec.name: {"title": sec.title, "records": sec.records,
                       "checks": [asdict(c) for c in sec.checks], "errors": sec.errors,
                       "notes": sec.notes}
            for sec in sections
        },
    }
    tmp = args.json_path + f".tmp-{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump(result, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, args.json_path)
    print(f"\nwrote {os.path.relpath(args.json_path, os.getcwd())}")

    failed_goals = [c for s in sections for c in s.checks if c.passed is False]
    errors = [e for s in sections for e in s.errors]
    if errors:
        return 1
    if failed_goals and args.check:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
