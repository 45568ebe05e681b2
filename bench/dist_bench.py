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
* on the reach-avoid problems of ``--full`` cut once along one dimension,
  the *pipeline model* of the cut (:func:`pipeline_model`, a note under the
  table): from the controller's values, how much of the blocks' work any
  schedule that respects the direction of the values must do one block
  after the other, at the heuristic's cut and at the best cut along the
  same dimension, and the wall-time ratio that the best cut would give
  with this run's fixed costs; and, for a chain of 2, 4, 8 and 16 pieces
  along that dimension with a worker each (:func:`chain_projection`), the
  speed-up that the value dependencies alone allow;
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


def pipeline_model(path, dim, at, upstream_high):
    """The pipeline model of cuts along one dimension of a solved grid.

    Work is counted as the cells a solve finalizes (finite values, targets
    aside: those start final), each at its value.  With two blocks, the
    cells below index ``k`` along ``dim`` and the others, and the values
    flowing from the *upstream* block to the other (the other waits for it,
    as the rounds' waits measured), the other block can process its cells of
    value ``v`` only once the upstream block has passed ``v``; so the two
    blocks' time is at least ``max_v [W_up(<= v) + W_down(>= v)]`` (and at
    least each block's total).  Returns, as fractions of all the work:
    ``{"at": (k, T), "best": (k, T), "balanced": (k, T)}`` for the cut at
    index ``at``, the cut that minimizes ``T``, and the cut that splits the
    work most evenly.
    """
    import numpy as np

    import symctl

    c = symctl.open_controller(path)
    V = np.asarray(c.as_grid(c.value))
    d = list(c.state_names).index(dim)
    live = np.isfinite(V) & (V > 0)
    idx = np.broadcast_to(np.arange(V.shape[d]).reshape([-1 if i == d else 1
                                                          for i in range(V.ndim)]), V.shape)
    v, k = V[live], idx[live]
    order = np.argsort(v, kind="stable")
    v, k = v[order], k[order]
    tot = max(v.size, 1)
    out = {}
    best = bal = None
    for cut in range(1, V.shape[d]):
        up = (k >= cut) if upstream_high else (k < cut)
        cu = np.cumsum(up)                       # upstream work of value <= v_i
        down = ~up
        cd = down.sum() - np.concatenate([[0], np.cumsum(down)[:-1]])  # downstream >= v_i
        T = float(max(np.max(cu + cd), up.sum(), down.sum())) / tot
        split = abs(up.sum() - down.sum())
        if best is None or T < best[1]:
            best = (cut, T)
        if bal is None or split < bal[2]:
            bal = (cut, T, split)
        if cut == at:
            out["at"] = (cut, T)
    out["best"], out["balanced"] = best, bal[:2]
    out["chain"] = chain_projection(k, v, V.shape[d], upstream_high)
    return out


def chain_projection(k, v, n, upstream_high, blocks=(2, 4, 8, 16), levels=4000):
    """The pipeline model for ``B`` pieces along the dimension, each block on
    a worker of its own and waiting for its upstream neighbour (a chain, as
    the rounds' waits form along the vehicle's speeds): with the values in
    ``levels`` quantile bins, block ``i`` finishes bin ``l`` at
    ``C[i, l] = max(C[i, l - 1], C[i + 1, l]) + w[i, l]`` (``i + 1`` its
    upstream neighbour), and the blocks take ``max_i C[i, last]`` of the
    work (no round costs, no halo work, no late pops: a bound on what the
    value dependencies allow).  ``k``, ``v``: the dimension's index and the
    value of each cell a solve finalizes, sorted by value.  Returns
    ``{B: (equal pieces' T, speed-up bound, balanced pieces' T, bound)}``.
    """
    import numpy as np

    if v.size == 0:
        return {}
    edges = np.unique(np.quantile(v, np.linspace(0.0, 1.0, levels + 1)))
    lev = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, max(edges.size - 2, 0))
    nl = max(edges.size - 1, 1)
    cum = np.cumsum(np.bincount(k, minlength=n)) / v.size

    def time(bounds):
        B = len(bounds) - 1
        blk = np.searchsorted(np.asarray(bounds[1:-1]), k, side="right")
        if not upstream_high:
            blk = B - 1 - blk          # (block B - 1 is the upstream end of the chain)
        w = np.zeros((B, nl))
        np.add.at(w, (blk, lev), 1.0)
        C = np.zeros(B)
        for l in range(nl):
            prev = 0.0
            for i in range(B - 1, -1, -1):
                C[i] = max(C[i], prev) + w[i, l]
                prev = C[i]
        return float(C.max()) / v.size

    out = {}
    for B in blocks:
        if B > n:
            continue
        eq = [int(round(n * j / B)) for j in range(B + 1)]
        bal = sorted({0, n, *(int(np.searchsorted(cum, j / B)) + 1 for j in range(1, B))})
        te, tb = time(eq), time(bal)
        out[B] = (te, 1.0 / te, tb, 1.0 / tb)
    return out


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

    def _pipeline_note(ctx, name, base_r, r, d):
        """The pipeline model (:func:`pipeline_model`) of a 2-block cut
        along one dimension of a reach-avoid run (the file it wrote equals
        the in-process controller), as a line of text, or None."""
        dist = d.get("distributed") or {}
        cut, waits = dist.get("cut", ""), dist.get("waits")
        if d.get("objective") == "safety" or dist.get("blocks") != 2 or "," in cut or not waits:
            return None
        dim = cut.split(":")[0]
        if [list(w) for w in waits] == [[1], []]:
            high = True    # the block of the higher indices is upstream
        elif [list(w) for w in waits] == [[], [0]]:
            high = False
        else:
            return None    # no wait, or both ways: no pipeline to model
        import numpy as np

        plan_at = cut.split("@")[1].split("/")[0] if "@" in cut else None
        n = None
        try:
            import symctl

            c = symctl.open_controller(os.path.join(ctx.out_dir, "bench-distributed.h5"))
            n = c.as_grid(c.value).shape[list(c.state_names).index(dim)]
        except Exception as e:  # pragma: no cover - reported, not fatal
            return f"{name}: pipeline model not computed ({e})"
        at = int(plan_at) if plan_at else int(round(n / 2))  # (blocks._even_bounds)
        m = pipeline_model(os.path.join(ctx.out_dir, "bench-distributed.h5"), dim, at, high)
        work = dist.get("work", {})
        cpu = float(np.sum(work.get("block_cpu_seconds") or [0.0]))
        fixed = r.wall_s - float(work.get("rounds_seconds", 0.0))
        best_k, best_t = m["best"]
        proj = (best_t * cpu + fixed) / base_r.wall_s
        return (f"{name}: pipeline model along {dim} (the {'upper' if high else 'lower'} block "
                f"upstream, as the waits measured): the blocks' time >= {m['at'][1]:.2f} of their "
                f"work at the heuristic's cut (index {m['at'][0]}), {best_t:.2f} at the best cut "
                f"(index {best_k}), {m['balanced'][1]:.2f} at the balanced one (index "
                f"{m['balanced'][0]}); the best cut with this run's block CPU ({cpu:.1f} s) and "
                f"fixed costs ({fixed:.1f} s) projects to {proj:.2f}x in-process; a chain of "
                f"B blocks along {dim}, one worker each, no round costs: speed-up <= "
                + ", ".join(f"{B}: {c[1]:.2f} (balanced {c[3]:.2f})"
                            for B, c in m["chain"].items()))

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
                note = _pipeline_note(ctx, name, base_r, r, d)
                if note:
                    sec.notes.append(note)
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
