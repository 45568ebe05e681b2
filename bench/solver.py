#!/usr/bin/env python3
"""Solver benchmark: the box solver against the old kernel, in the same run.

Registered with ``bench/run.py`` as ``solver`` (``--only solver``).  For each
spec it runs two child processes, one per engine of
:func:`symctl.solver.solve` (``auto``: the box solver of
``symctl/kernels/boxsolve.py``; ``legacy``: the generic kernel of
``symctl/kernels/dijkstra.py``).  Each child builds the abstraction and the
sets, then times ``solve`` alone (wall and CPU time), and writes the
controller; the parent compares the two controllers (values bit for bit,
inputs) and reports nanoseconds per transition and the ratio of the two
solve times.  See bench/README.md.

The child mode is also usable by hand::

    .venv/bin/python bench/solver.py --child specs/bench/aircraft-box.yaml auto out.npz
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

#: (spec, heavy): heavy specs run only with --full.
SOLVER_SPECS = [
    ("specs/scots/vehicle.yaml", False),
    ("specs/tiny/vehicle-reduced.yaml", False),
    ("specs/bench/aircraft-box.yaml", True),
    ("specs/vehicle.yaml", True),
]

#: ns per transition of the box solver on the heavy specs (issue 14).
GOAL_NS = 10.0


def child_main(argv):
    """``--child SPEC ENGINE OUT``: synthesize SPEC's controller with ENGINE,
    write it to OUT (.npz) and print the sizes and times as JSON."""
    spec_path, engine, out = argv
    import numpy as np

    from symctl.abstraction import build_abstraction
    from symctl.solver import BoxArrays, CsrArrays, solve
    from symctl.spec import load_spec
    from symctl.synthesis import count_transitions

    spec = load_spec(spec_path)
    if spec.kind == "finite":
        arr = CsrArrays.from_spec(spec)
        target, obstacle = spec.targets.astype(bool), spec.obstacles.astype(bool)
        transitions, nu = int(arr.succ.shape[0]), arr.n_inputs
    else:
        ab = build_abstraction(spec)
        g = ab.grid
        target = g.union_mask(spec.targets, inner=True)
        obstacle = g.union_mask(spec.obstacles, inner=False)
        arr = BoxArrays.from_abstraction(ab)
        transitions, nu = count_transitions(ab), ab.n_inputs
    c0, w0 = time.process_time(), time.perf_counter()
    ctrl = solve(arr, target, obstacle, engine=engine)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    np.savez(out, value=ctrl.value, input=ctrl.input)
    print(json.dumps({"cells": int(target.shape[0]), "inputs": int(nu),
                      "transitions": int(transitions),
                      "winning_cells": int(np.isfinite(ctrl.value).sum()),
                      "solve_s": wall, "solve_cpu_s": cpu}))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        sys.exit(child_main(sys.argv[2:]))
    sys.exit("usage: bench/solver.py --child SPEC ENGINE OUT.npz (or run bench/run.py --only solver)")

from run import ROOT, Check, Column, Context, Section, benchmark, run_child  # noqa: E402

SOLVER_COLUMNS = [
    Column("spec", "spec"),
    Column("cells", "cells", "{:,}"),
    Column("inputs", "inputs", "{:,}"),
    Column("transitions", "transitions", "{:,}"),
    Column("winning", "winning_cells", "{:,}"),
    Column("new s", "new_solve_s", "{:.2f}"),
    Column("old s", "old_solve_s", "{:.2f}"),
    Column("new ns/tr", "new_ns_per_transition", "{:.2f}"),
    Column("old ns/tr", "old_ns_per_transition", "{:.2f}"),
    Column("ratio", "ratio", "{:.2f}"),
    Column("new cpu s", "new_cpu_s", "{:.2f}"),
    Column("old cpu s", "old_cpu_s", "{:.2f}"),
    Column("new MB", "new_peak_mb", "{:.0f}"),
    Column("old MB", "old_peak_mb", "{:.0f}"),
    Column("same", "identical"),
]


def _solve_child(path, engine, out):
    r = run_child([sys.executable, os.path.join(ROOT, "bench", "solver.py"), "--child", path,
                   engine, out])
    if r.returncode != 0:
        msg = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(f"{path} ({engine}): exit {r.returncode}: {msg}")
    return json.loads(r.stdout), r.peak_rss_mb


@benchmark("solver")
def bench_solver(ctx: Context) -> Section:
    """The box solver against the old kernel: ns per transition, ratio, identical controllers."""
    import numpy as np

    sec = Section("solver", "solver: box solver (new) against the old kernel, same run (solve "
                  "only; ns/tr: solve wall time per transition; ratio: old s / new s; same: "
                  "values bit for bit and inputs)", SOLVER_COLUMNS, [])
    specs = [p for p, heavy in SOLVER_SPECS if (ctx.full or not heavy)
             and os.path.isfile(os.path.join(ROOT, p))]
    with tempfile.TemporaryDirectory() as tmp:
        if ctx.warmup:  # fill the numba cache: compilation is not measured
            for engine in ("auto", "legacy"):
                _solve_child("specs/tiny/vehicle-small.yaml", engine, os.path.join(tmp, "w.npz"))
        for path in specs:
            name = os.path.splitext(os.path.basename(path))[0]
            print(f"bench: solver: {path}: new, then old", file=sys.stderr, flush=True)
            try:
                new, new_mb = _solve_child(path, "auto", os.path.join(tmp, "new.npz"))
                old, old_mb = _solve_child(path, "legacy", os.path.join(tmp, "old.npz"))
            except RuntimeError as e:
                sec.errors.append(str(e))
                sec.records.append({"spec": name, "path": path, "error": str(e)})
                continue
            a, b = np.load(os.path.join(tmp, "new.npz")), np.load(os.path.join(tmp, "old.npz"))
            same = bool(np.array_equal(a["value"], b["value"])
                        and np.array_equal(a["input"], b["input"]))
            tr = new["transitions"]
            rec = {"spec": name, "path": path, "cells": new["cells"], "inputs": new["inputs"],
                   "transitions": tr, "winning_cells": new["winning_cells"],
                   "new_solve_s": new["solve_s"], "old_solve_s": old["solve_s"],
                   "new_cpu_s": new["solve_cpu_s"], "old_cpu_s": old["solve_cpu_s"],
                   "new_ns_per_transition": new["solve_s"] / tr * 1e9 if tr else None,
                   "old_ns_per_transition": old["solve_s"] / tr * 1e9 if tr else None,
                   "ratio": old["solve_s"] / new["solve_s"] if new["solve_s"] > 0 else None,
                   "cpu_ratio": (old["solve_cpu_s"] / new["solve_cpu_s"]
                                 if new["solve_cpu_s"] > 0 else None),
                   "new_peak_mb": new_mb, "old_peak_mb": old_mb,
                   "identical": "yes" if same else "NO"}
            sec.records.append(rec)
            sec.checks.append(Check(subject=name, goal="same values (bit for bit) and inputs as "
                                    "the old solver", measured=1.0 if same else 0.0, limit=1.0,
                                    unit="", passed=same))
            if dict(SOLVER_SPECS).get(path):
                ns = rec["new_ns_per_transition"]
                sec.checks.append(Check(subject=name, goal=f"solve <= {GOAL_NS:g} ns per "
                                        "transition", measured=ns, limit=GOAL_NS, unit="ns",
                                        reference=rec["old_ns_per_transition"],
                                        reference_name="old solver, same run",
                                        passed=ns is not None and ns <= GOAL_NS))
    return sec
