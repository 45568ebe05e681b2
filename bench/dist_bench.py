"""Benchmark ``distributed``: block-decomposed synthesis on a local Dask
cluster against the in-process solve, in the same run.

(Not named ``distributed.py``: ``bench/`` is the first entry of ``sys.path``
when ``bench/run.py`` runs, and a module of that name would shadow the
``distributed`` package.)

Registered by ``bench/run.py`` through :func:`register`.  Per spec:

* the in-process baseline, ``symctl synthesize SPEC`` (whole process wall
  time and peak RSS);
* ``symctl synthesize SPEC --workers 2`` (one block per worker, the cut of
  the heuristic): whole process wall time, peak RSS (``os.wait4`` of the
  command: the largest of the client and its worker processes), the
  client's and every worker's own peak RSS (from the JSON summary), rounds,
  boundary cells, bytes exchanged, work;
* on the 4-D vehicle also ``--cut x4=12.33`` (a cut by hand that splits
  the blocks' work about evenly; no goal);
* on the reduced vehicle and on SCOTS's DC-DC converter (a safety game;
  its winning domain, SCOTS's 593,089 cells, checked in every row), a table
  for 1, 2, 4 and 8 blocks on 2 workers.

Goals (issue 10): the 4-D vehicle with 2 workers at <= 0.65x the in-process
wall time, and each worker's peak RSS <= (1/B + 15 %) of the in-process
peak; the aircraft likewise when its spec exists.
"""

from __future__ import annotations

import json
import os


#: SCOTS v0.2's winning domain of its DC-DC example (solve_invariance_game).
DCDC_WINNING = 593089

#: A cut by hand that splits the blocks' work about evenly (measured: CPU
#: 10.1 s and 10.4 s at x4 = 12.33, speed row 37; the winning cells' median
#: row is 35): an extra row of the table, without a goal, for what a
#: balanced cut gives in the same run as the heuristic's.
BALANCED = {"vehicle": "x4=12.33"}


def register(run):
    """Register the benchmark with ``bench/run.py``'s decorator (``run`` is
    that module)."""
    Column, Section, Check = run.Column, run.Section, run.Check

    columns = [
        Column("spec", "spec"), Column("how", "how"), Column("blocks", "blocks"),
        Column("cut", "cut"), Column("rounds", "rounds"),
        Column("boundary", "boundary_cells", "{:,}"), Column("MB sent", "mb_exchanged", "{:.1f}"),
        Column("work", "work_ratio", "{:.2f}"), Column("wall s", "wall_s", "{:.2f}"),
        Column("ratio", "wall_ratio", "{:.2f}"), Column("peak MB", "peak_rss_mb", "{:.0f}"),
        Column("client MB", "client_peak_mb", "{:.0f}"), Column("worker MB", "worker_peak_mb", "{:.0f}"),
    ]

    def synth(ctx, path, *args):
        out = os.path.join(ctx.out_dir, "bench-distributed.h5")
        r = run.run_child([ctx.symctl, "synthesize", path, "-o", out, "--json", "-q", *args])
        if r.returncode != 0:
            raise RuntimeError((r.stderr.strip().splitlines() or ["?"])[-1])
        return r, json.loads(r.stdout.splitlines()[-1])

    def record(name, how, r, d, base):
        dist = d.get("distributed") or {}
        rec = {"spec": name, "how": how, "blocks": dist.get("blocks", 1),
               "cut": dist.get("cut", "-"), "rounds": dist.get("rounds", 1),
               "boundary_cells": dist.get("boundary_cells", 0),
               "mb_exchanged": dist.get("bytes_exchanged", 0) / 1e6,
               "work_ratio": dist.get("work_per_transition"),
               "wall_s": r.wall_s, "peak_rss_mb": r.peak_rss_mb,
               "worker_peak_mb": max(d["worker_peak_rss_mb"]) if d.get("worker_peak_rss_mb")
               else None, "client_peak_mb": d.get("client_peak_rss_mb"), "summary": d}
        if base is not None:
            rec["wall_ratio"] = r.wall_s / base.wall_s
        return rec

    @run.benchmark("distributed")
    def bench_distributed(ctx) -> Section:
        """block-decomposed synthesis on 2 local Dask workers vs. the in-process solve"""
        sec = Section("distributed", "symctl synthesize --workers 2 against the in-process "
                      "solve, same run (work = work units per transition: predecessor entries of the finalized cells plus what the late path looks at)", columns, [])
        try:
            import distributed  # noqa: F401
        except ImportError:
            sec.errors.append("dask.distributed is not installed (pip install "
                              "'symctl[distributed]')")
            return sec
        # SCOTS's DC-DC converter: a safety game (its winning domain first)
        cases = [("specs/tiny/vehicle-reduced.yaml", False), ("specs/scots/dcdc.yaml", False)]
        for p in ("specs/vehicle.yaml", "specs/scots/aircraft.yaml", "specs/bench/aircraft-box.yaml"):
            if os.path.exists(os.path.join(run.ROOT, p)):
                cases.append((p, True))
        for path, heavy in cases:
            if heavy and not ctx.full:
                continue
            name = os.path.splitext(os.path.basename(path))[0]
            try:
                if ctx.warmup:
                    synth(ctx, path, "--workers", "2")
                base_r, base_d = synth(ctx, path)
                sec.records.append(record(name, "in-process", base_r, base_d, None))
                r, d = synth(ctx, path, "--workers", "2")
                rec = record(name, "2 workers", r, d, base_r)
                sec.records.append(rec)
                B = rec["blocks"]
                if name in BALANCED:
                    r2, d2 = synth(ctx, path, "--workers", "2", "--cut", BALANCED[name])
                    sec.records.append(record(name, "2 workers", r2, d2, base_r))
                if heavy:
                    sec.checks.append(Check(subject=name, goal="2 workers: wall <= 0.65x in-process",
                                            measured=rec["wall_ratio"], limit=0.65, unit="x",
                                            passed=rec["wall_ratio"] <= 0.65))
                if rec["worker_peak_mb"] and base_r.peak_rss_mb:
                    lim = (1.0 / B + 0.15) * base_r.peak_rss_mb
                    sec.checks.append(Check(
                        subject=name, goal=f"worker peak RSS <= (1/{B} + 15 %) of in-process",
                        measured=rec["worker_peak_mb"], limit=lim, unit="MB",
                        passed=rec["worker_peak_mb"] <= lim))
                if not heavy:
                    for nb in (1, 4, 8):
                        r2, d2 = synth(ctx, path, "--workers", "2", "--blocks", str(nb))
                        sec.records.append(record(name, "2 workers", r2, d2, base_r))
                if name == "dcdc":
                    got = [x["summary"]["winning_cells"] for x in sec.records
                           if x["spec"] == name]
                    sec.checks.append(Check(
                        subject=name, goal="winning domain = SCOTS's 593,089 cells (in-process "
                        "and every block count)", measured=min(got), limit=593089, unit="cells",
                        passed=all(g == DCDC_WINNING for g in got)))
            except RuntimeError as e:
                sec.errors.append(f"{path}: {e}")
        return sec

    return bench_distributed
