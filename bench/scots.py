"""SCOTS v0.2's own examples side by side with symctl (registered into
``bench/run.py`` as the ``scots`` benchmark).

For each example -- the vehicle in a maze (a reach-avoid game), the boost
DC-DC converter (a safety game) and, with ``--full``, the aircraft landing
(reach-avoid with a measurement error) -- the C++ example is built from a
SCOTS checkout (``--scots DIR``; by default ``../shared/anchors/scots-v0.2``
beside the repository, or ``/work/shared/anchors/scots-v0.2``) with

    g++ -O3 -std=c++11 -include limits -Isrc -Iutils examples/NAME/NAME.cc

(the build is cached in ``artifacts/scots-build/`` and redone when a source
is newer), and run as a whole process in a temporary directory (each example
writes ``controller.scs`` into its working directory and exits with status 1
on success), alternately with ``symctl synthesize specs/scots/NAME.yaml``,
in the same run.  The section prints

* the winning-set check: SCOTS's count (parsed from its output) against
  symctl's (its ``--json``; targets excluded for reach-avoid, as SCOTS
  counts), the number of transitions of both, and cell by cell the winning
  set SCOTS wrote to ``controller.scs`` against symctl's controller file
  (for the safety game also every permissive input set);
* the ratios symctl / SCOTS of the wall time and of the peak RSS of the
  whole processes (``os.wait4``, as ``run_child``), medians over
  ``--repeat`` alternating pairs of runs (one pair for the aircraft), and
  the *floor ratio*: a bare interpreter importing numpy, h5py, click, yaml
  and the ahead-of-time compiled kernels (numba where they are not built:
  what every synthesis pays before computing) against SCOTS, the least
  ratio any Python process of symctl can reach on that example;
* the transitions of both (for the maze those of the non-obstacle cells:
  SCOTS computes none for the cells its ``avoid`` function marks).

No SCOTS figure is stored in the code: every number is measured in the same
run.  Without a checkout or without ``g++`` the section is skipped with a
note.  The aircraft differs from SCOTS's in two ways, both for soundness:
symctl decides the target's sink-rate condition by interval arithmetic where
SCOTS uses a hand-written bound, and it computes the growth bound where
SCOTS hard-codes one that is too small in one entry.  Its check (in a child
process: ``python bench/scots_files.py aircraft-check ...``) solves the four
combinations, compares the one with SCOTS's bound and target cells with
SCOTS's ``controller.scs`` cell by cell, and attributes every other
differing cell to the bound or to the target (docs/specs.md).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

import run as R  # bench/run.py (it registers itself under this name before importing us)
from scots_files import compare_cells, parse_stdout

#: The examples: (name, spec, objective, heavy, goals as (metric, limit)).
EXAMPLES = [
    ("vehicle", "specs/scots/vehicle.yaml", "reach-avoid", False,
     (("wall_ratio", 0.25), ("peak_ratio", 1.0))),
    ("dcdc", "specs/scots/dcdc.yaml", "safety", False, (("wall_ratio", 1.0),)),
    ("aircraft", "specs/scots/aircraft.yaml", "reach-avoid", True,
     (("wall_ratio", 0.1), ("peak_ratio", 0.1))),
]

COLUMNS = [
    R.Column("example", "example"),
    R.Column("cells", "cells", "{:,}"),
    R.Column("symctl win", "winning", "{:,}"),
    R.Column("SCOTS win", "scots_winning", "{:,}"),
    R.Column("same", "same"),
    R.Column("trans same", "transitions_same"),
    R.Column("runs", "runs"),
    R.Column("symctl s", "wall_s", "{:.2f}"),
    R.Column("SCOTS s", "scots_wall_s", "{:.2f}"),
    R.Column("wall ratio", "wall_ratio", "{:.3f}"),
    R.Column("symctl MB", "peak_mb", "{:.0f}"),
    R.Column("SCOTS MB", "scots_peak_mb", "{:.0f}"),
    R.Column("peak ratio", "peak_ratio", "{:.3f}"),
    R.Column("floor ratio", "floor_ratio", "{:.3f}"),
]

#: The start-up floor of any symctl synthesis: the interpreter importing what
#: a synthesis imports before its first computation (its ratio to SCOTS bounds
#: what the whole-process ratio can reach): with the ahead-of-time compiled
#: kernels (symctl/kernels/compiled.py) their extension module, else numba.
FLOOR_AOT = "import numpy, h5py, click, yaml, {module}"
FLOOR_JIT = "import numpy, h5py, click, yaml, numba"


def floor_code():
    """The floor's import line for this installation (:data:`FLOOR_AOT` with
    the compiled module's name when it is usable)."""
    from symctl.kernels import compiled

    mod = compiled._load()[0]
    return FLOOR_AOT.format(module=mod.__name__) if mod is not None else FLOOR_JIT


# --------------------------------------------------------------------------- the checkout

def default_scots_dir():
    """The SCOTS checkout to use without ``--scots``: beside the repository
    (``../shared/anchors/scots-v0.2``), else ``/work/shared/anchors/scots-v0.2``,
    else ``$SYMCTL_SCOTS_DIR``; None when none exists."""
    for d in (os.environ.get("SYMCTL_SCOTS_DIR"),
              os.path.join(R.ROOT, "..", "shared", "anchors", "scots-v0.2"),
              "/work/shared/anchors/scots-v0.2"):
        if d and os.path.isfile(os.path.join(d, "src", "scots.hh")):
            return os.path.abspath(d)
    return None


def _sources(scots, name):
    out = [os.path.join(scots, "examples", name, f"{name}.cc")]
    for sub in ("src", "utils"):
        d = os.path.join(scots, sub)
        out += [os.path.join(d, f) for f in sorted(os.listdir(d))]
    return out


def build(scots, name, out_dir):
    """Build SCOTS's example ``name`` (cached); returns the binary's path.

    Raises RuntimeError with the compiler's message on failure."""
    os.makedirs(out_dir, exist_ok=True)
    exe = os.path.join(out_dir, name)
    newest = max(os.path.getmtime(p) for p in _sources(scots, name))
    if os.path.exists(exe) and os.path.getmtime(exe) >= newest:
        return exe
    tmp = exe + f".tmp-{os.getpid()}"
    cmd = ["g++", "-O3", "-std=c++11", "-include", "limits", "-Isrc", "-Iutils",
           os.path.join("examples", name, f"{name}.cc"), "-o", tmp]
    r = subprocess.run(cmd, cwd=scots, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"g++ {name}.cc failed: {r.stderr.strip()[-500:]}")
    os.replace(tmp, exe)
    return exe


# --------------------------------------------------------------------------- the benchmark

def _ratio(a, b):
    return a / b if a is not None and b else None


@R.benchmark("scots")
def bench_scots(ctx) -> R.Section:
    """SCOTS v0.2's examples side by side: winning sets, wall and peak ratios"""
    sec = R.Section("scots", "SCOTS v0.2's examples side by side (whole processes, alternating "
                    "runs in this run; ratios symctl / SCOTS of the medians; winning cells "
                    "without targets for reach-avoid, as SCOTS counts)", COLUMNS, [])
    scots = getattr(ctx, "scots", None)
    if scots is not None and not os.path.isfile(os.path.join(scots, "src", "scots.hh")):
        sec.errors.append(f"--scots {scots}: not a SCOTS v0.2 checkout (no src/scots.hh)")
        return sec
    scots = scots or default_scots_dir()
    if scots is None:
        print("bench: scots: skipped: no SCOTS v0.2 checkout (give --scots DIR)",
              file=sys.stderr, flush=True)
        sec.title += " -- skipped: no SCOTS checkout (--scots DIR)"
        return sec
    if shutil.which("g++") is None:
        print("bench: scots: skipped: g++ not found", file=sys.stderr, flush=True)
        sec.title += " -- skipped: no g++"
        return sec
    from symctl.kernels import compiled

    ok, why = compiled.status()
    sec.title += ("; symctl's kernels: ahead-of-time compiled where they apply" if ok
                  else f"; symctl's kernels: numba's (the ahead-of-time ones: {why})")
    build_dir = os.path.join(ctx.out_dir, "scots-build")
    for name, spec, objective, heavy, goals in EXAMPLES:
        if heavy and not ctx.full:
            continue
        try:
            exe = build(scots, name, build_dir)
        except RuntimeError as e:
            sec.errors.append(str(e))
            continue
        # (a light example's pair takes a few seconds at most: at least 5
        # pairs, whose median moves less with this machine's noise)
        n = 1 if heavy else max(5, ctx.repeat)
        # a heavy example has no warm-up pair: the warm-up fills numba's cache
        # (the light examples and `make install` have filled it), and a
        # second aircraft pair would cost minutes of SCOTS for nothing
        warm = ctx.warmup and not heavy
        print(f"bench: scots: {name}: {'warm-up + ' if warm else ''}{n} pair(s) of runs",
              file=sys.stderr, flush=True)
        work = tempfile.mkdtemp(prefix=f"symctl-bench-scots-{name}-")
        try:
            rec = _pairs(ctx, exe, spec, objective, n, work, warm)
            if "error" in rec:
                sec.errors.append(f"{name}: {rec['error']}")
                continue
            rec["example"] = name
            if name == "aircraft":
                rec.update(_aircraft_check(work, rec))
                sec.checks.append(R.Check(
                    subject=name, goal="every cell that differs from SCOTS explained (its "
                    "growth bound, its target)", measured=None, limit=0, unit="",
                    passed=rec.get("explained")))
            sec.records.append(rec)
            sec.checks.append(R.Check(
                subject=name, goal="winning set equal to SCOTS's, cell by cell"
                + (" (with SCOTS's growth bound and target cells)" if name == "aircraft"
                   else ""),
                measured=None, limit=0, unit="", passed=rec.get("same_checked")))
            for metric, limit in goals:
                what = "whole process" if metric == "wall_ratio" else "peak RSS"
                sec.checks.append(R.Check(
                    subject=name, goal=f"{what} <= {limit:g} x SCOTS", measured=rec.get(metric),
                    limit=limit, unit="x", passed=(None if rec.get(metric) is None
                                                   else rec[metric] <= limit)))
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return sec


def _pairs(ctx, exe, spec, objective, n, work, warm):
    """Alternating runs of SCOTS and symctl (plus an unmeasured warm-up pair
    when ``warm``);
    the record of the medians and the winning-set check."""
    scots_dir = os.path.join(work, "scots")
    os.makedirs(scots_dir)
    h5 = os.path.join(work, "symctl.h5")
    argv = [ctx.symctl, "synthesize", spec, "-o", h5, "--json", "--quiet"]
    runs_s, runs_m = [], []
    out_s = out_m = None
    for i in range((1 if warm else 0) + n):
        s = R.run_child([exe], cwd=scots_dir)
        if s.returncode != 1:  # SCOTS's examples return 1 on success
            return {"error": f"SCOTS example exited with {s.returncode}: {s.stderr.strip()[-300:]}"}
        m = R.run_child(argv)
        if m.returncode != 0:
            msg = (m.stderr.strip().splitlines() or ["(no message)"])[-1]
            return {"error": f"symctl synthesize exited with {m.returncode}: {msg}"}
        out_s, out_m = s.stdout, json.loads(m.stdout)
        if warm and i == 0:
            continue
        runs_s.append(s)
        runs_m.append(m)
    win_s, trans_s = parse_stdout(out_s)
    win_m = out_m["winning_cells"] - (out_m["target_cells"] if objective != "safety" else 0)
    rec = {
        "spec": spec, "objective": objective, "runs": len(runs_m), "cells": out_m["cells"],
        "winning": win_m, "scots_winning": win_s, "transitions": out_m["transitions"],
        "scots_transitions": trans_s, "transitions_same": out_m["transitions"] == trans_s,
        "wall_s": statistics.median(r.wall_s for r in runs_m),
        "scots_wall_s": statistics.median(r.wall_s for r in runs_s),
        "peak_mb": max(r.peak_rss_mb for r in runs_m),
        "scots_peak_mb": max(r.peak_rss_mb for r in runs_s),
        "wall_s_all": [round(r.wall_s, 3) for r in runs_m],
        "scots_wall_s_all": [round(r.wall_s, 3) for r in runs_s],
    }
    rec["wall_ratio"] = _ratio(rec["wall_s"], rec["scots_wall_s"])
    rec["peak_ratio"] = _ratio(rec["peak_mb"], rec["scots_peak_mb"])
    floor = floor_code()
    rec["floor"] = floor
    rec["floor_s"] = statistics.median(R.run_child([sys.executable, "-c", floor]).wall_s
                                       for _ in range(max(3, len(runs_m))))
    rec["floor_ratio"] = _ratio(rec["floor_s"], rec["scots_wall_s"])
    scs = os.path.join(scots_dir, "controller.scs")
    cmp = compare_cells(h5, scs, objective) if os.path.exists(scs) else {}
    rec.update(cmp)
    if "transitions_outside_obstacles" in cmp:
        # SCOTS computes no transitions for the cells its avoid function marks
        rec["transitions_same"] = cmp["transitions_outside_obstacles"] == trans_s
    same = win_m == win_s and cmp.get("same_cells", False) and cmp.get("same_inputs", True)
    rec["same"] = "yes" if same else ("count" if win_m == win_s else "no")
    rec["same_checked"] = same
    return rec


def _aircraft_check(work, rec):
    """The aircraft's explanation of every differing cell, in a child process
    (bench/scots_files.py aircraft-check: SCOTS's growth bound and target
    cells, in every combination with symctl's, compared with SCOTS's
    controller.scs)."""
    h5, scs = os.path.join(work, "symctl.h5"), os.path.join(work, "scots", "controller.scs")
    out = os.path.join(work, "check.json")
    helper = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scots_files.py")
    r = R.run_child([sys.executable, helper, "aircraft-check", h5, scs, out])
    if r.returncode != 0 or not os.path.exists(out):
        return {"aircraft_check_error": r.stderr.strip()[-300:], "same_checked": False}
    with open(out) as fh:
        d = json.load(fh)
    same = (d.get("same_cells_as_scots") is True
            and d["winning_scots_l_scots_target"] == rec.get("scots_winning")
            and d["transitions_scots_l"] == rec.get("scots_transitions"))
    d["same_checked"] = same
    d["same"] = "with SCOTS's L and target" if same else "no"
    # every differing cell explained: SCOTS-only cells by SCOTS's L, symctl-only
    # cells by the sound bound or the sound target
    d["explained"] = (d["scots_only_explained_by_scots_l"] and d["sound_target_monotone"]
                      and d["symctl_only_by_bound"] + d["symctl_only_by_target"]
                      == d["symctl_only"])
    return d
