"""Benchmark ``ca``: the collision-avoidance latency of the two-UAV scenario.

The paper times the reaction to H_dyn at t208 (the trajectory from UAV1's
position to its target, with H_dyn inserted): 0.276 s.  This runs ``symctl
mission-run specs/mission/firefighting.yaml`` as a user does, in fresh
processes (each loads and warms its kernels before step 0), and reads the CA
event of each run: per controller the insertion and the whole reaction
(insertion + new trajectory to the controller's target), and the total over
UAV1's five controllers.  Registered by ``bench/run.py`` (``--only ca``).
"""

from __future__ import annotations

import json
import os
import statistics

SCENARIO = "specs/mission/firefighting.yaml"
CONTROLLERS = ["a1", "a2", "a3", "a4", "base1", "base2"]
RUNS = 7
PAPER_S = 0.276


def register(run):
    """Register the benchmark with ``bench/run.py``'s decorator (``run`` is
    that module)."""
    benchmark, Section, Column, Check = run.benchmark, run.Section, run.Column, run.Check
    run_child, controller_file = run.run_child, run.controller_file
    columns = [Column("what", "case"), Column("median ms", "median_ms", "{:.2f}"),
               Column("min ms", "min_ms", "{:.2f}"), Column("max ms", "max_ms", "{:.2f}"),
               Column("runs", "runs"), Column("paper ms", "paper_ms", "{:.0f}"),
               Column("/ paper", "ratio", "{:.3f}")]

    @benchmark("ca")
    def bench_ca(ctx) -> Section:
        """collision avoidance at t208 in the two-UAV scenario (median of 7 runs)"""
        sec = Section("ca", f"mission-run: CA reaction to H_dyn at t208, {RUNS} processes "
                      "(insertion + new trajectory, after the warm-up)", columns, [])
        for t in CONTROLLERS:
            err = controller_file(ctx, f"specs/uav/{t}.yaml", os.path.join(ctx.out_dir,
                                                                            f"uav-{t}.h5"))
            if err:
                sec.errors.append(err)
                return sec
        cas, warm = [], []
        for _ in range(RUNS):
            r = run_child([ctx.symctl, "mission-run", SCENARIO])
            if r.returncode != 0:
                sec.errors.append(f"mission-run: {r.stderr.strip()}")
                return sec
            lines = [json.loads(x) for x in r.stdout.splitlines() if x.strip()]
            ca = [e for e in lines if e.get("component") == "CA"]
            final = lines[-1]
            # the paper's situation first: H_dyn at t208 into UAV1's
            # controllers while it returns to its base, and a mission that ends
            # with every fire served and both UAVs on their pads
            if len(ca) != 1 or ca[0]["step"] != 208 or ca[0]["uav"] != "UAV1" \
                    or not ca[0]["target"].startswith("base") or not final.get("all_served") \
                    or not all(final.get("on_own_pad", {}).values()):
                sec.errors.append("mission-run did not reproduce the scenario (CA at t208 "
                                  f"for UAV1 on its way to base, all served, both landed): "
                                  f"{ca} {final}")
                return sec
            cas.append(ca[0])
            warm.append(sum(e["total_s"] for e in lines if e.get("event") == "warm-up"
                            and e["uav"] == "UAV1"))

        def row(case, xs, paper=None):
            ms = [1000 * x for x in xs]
            med = statistics.median(ms)
            rec = {"case": case, "median_ms": med, "min_ms": min(ms), "max_ms": max(ms),
                   "runs": len(ms), "all_ms": ms}
            if paper is not None:
                rec.update(paper_ms=1000 * paper, ratio=med / (1000 * paper))
            sec.records.append(rec)
            return med

        names = list(cas[0]["latency_s"])
        worst = 0.0
        for n in names:
            worst = max(worst, row(f"reaction {n} (insertion + trajectory)",
                                   [c["latency_s"][n] for c in cas], PAPER_S))
        for n in names:
            row(f"insertion {n}", [c["insertion_s"][n] for c in cas])
        total = row(f"reaction, all {len(names)} controllers (total_s)",
                    [c["total_s"] for c in cas], PAPER_S)
        row(f"insertion, all {len(names)} controllers", [c["insertion_total_s"] for c in cas])
        row("warm-up before step 0 (UAV1: kernels + arrays)", warm)
        sec.checks.append(Check(subject="CA per controller", goal="<= 50 ms (median, worst "
                                "controller)", measured=worst, limit=50.0, unit="ms",
                                reference=1000 * PAPER_S, reference_name="paper, one controller",
                                passed=worst <= 50.0))
        sec.checks.append(Check(subject="CA total", goal=f"<= 100 ms for the {len(names)} "
                                "controllers (median)", measured=total, limit=100.0, unit="ms",
                                reference=1000 * PAPER_S, reference_name="paper, one controller",
                                passed=total <= 100.0))
        return sec

    return bench_ca
