"""Figs. 7 and 8 of the paper from a run of the two-UAV scenario
(``make fig7``, ``make fig8``): ``symctl mission-run SCENARIO -o DIR`` writes
the event log and the trajectories this script draws.

Fig. 7: timeline of the runtime-assurance interventions per UAV (plan
recognition monitoring, mission planning, collision avoidance).  Fig. 8: six
3-D scenes of the mission: areas, pads, obstacles, flown trajectories (UAV1
red, UAV2 blue), the teammates' predicted (virtual) trajectories and the
collision-avoidance trajectory computed when H_dyn appears.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
COLORS = {"UAV1": "#d7301f", "UAV2": "#2171b5"}


def load(run_dir):
    d = Path(run_dir)
    events = [json.loads(x) for x in (d / "events.jsonl").read_text().splitlines() if x]
    flown = {p.stem[len("flown-"):]: np.loadtxt(p, delimiter=",", skiprows=1)
             for p in sorted(d.glob("flown-*.csv"))}
    predicted = json.loads((d / "predicted.json").read_text())
    summary = json.loads((d / "summary.json").read_text())
    return events, flown, predicted, summary


def fig7(events, summary, out):
    uavs = ["UAV1", "UAV2"]
    lanes = [(u, c) for u in uavs for c in ("PR", "MP", "CA")]
    fig, ax = plt.subplots(figsize=(11, 3.6))
    T = summary["steps"]
    for k, (u, comp) in enumerate(lanes):
        y = len(lanes) - k
        evs = [e for e in events if e["uav"] == u and e["component"] == comp]
        if comp == "PR":
            starts = [e["step"] for e in evs if e["event"] == "start recognition"]
            infer = [e["step"] for e in evs if e["event"] == "inferred"]
            bars = []
            for s in starts:
                nxt = [t for t in infer if t >= s]
                end = nxt[0] + 1 if nxt else s + 1
                bars.append((s, max(1, end - s)))
            ax.broken_barh(bars, (y - 0.3, 0.6), color=COLORS[u], alpha=0.7)
        else:
            for e in evs:
                ax.plot(e["step"], y, "v" if comp == "MP" else "X", color=COLORS[u], ms=8)
                if e["event"] == "skip":
                    ax.annotate(f"skip {e['target']}", (e["step"], y), xytext=(0, 7),
                                textcoords="offset points", fontsize=7, ha="center")
    for u in uavs:
        for e in events:
            if e["uav"] == u and e["event"] in ("take off", "landed"):
                ax.axvline(e["step"], color=COLORS[u], lw=0.6, ls=":")
    ax.set_yticks(range(1, len(lanes) + 1))
    ax.set_yticklabels([f"{'U1' if u == 'UAV1' else 'U2'} {c}" for u, c in reversed(lanes)])
    ax.set_xlim(0, T)
    ax.set_xlabel("time step")
    ax.set_title("Fig. 7: runtime-assurance interventions (PR: plan recognition monitoring, "
                 "MP: mission planning, CA: collision avoidance)")
    fig.savefig(out, dpi=130, bbox_inches="tight")
    print(f"wrote {out}")


def box_faces(lo, hi):
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [[v[i] for i in f] for f in idx]


def draw_box(ax, b, color, alpha):
    lo = [b[k][0] for k in ("x", "y", "z")]
    hi = [b[k][1] for k in ("x", "y", "z")]
    ax.add_collection3d(Poly3DCollection(box_faces(lo, hi), facecolor=color, alpha=alpha,
                                         edgecolor="0.3", linewidths=0.3))


def fig8(scenario, events, flown, predicted, summary, out):
    spec_dir = ROOT / "specs" / "uav"
    areas, obstacles = [], []
    # the release areas and the hover boxes above the pads (each UAV's base)
    for t in ("a1", "a2", "a3", "a4", "base1", "base2"):
        sp = yaml.safe_load((spec_dir / f"{t}.yaml").read_text())
        tg = sp["target"]
        areas.append(tg[0] if isinstance(tg, list) else tg)
        obstacles = sp.get("obstacles", [])
    dyn = scenario.get("dynamic_obstacle")
    pads = {u["name"]: u["start"] for u in scenario.get("uavs", [])}
    ca = [e for e in events if e["component"] == "CA" and e.get("trajectory")]
    T = summary["steps"]
    marks = sorted({e["step"] for e in events if e["component"] in ("PR", "CA", "MP")})
    picks = np.linspace(0, len(marks) - 1, 6).astype(int) if marks else []
    steps = [marks[i] for i in picks] if marks else list(np.linspace(1, T, 6).astype(int))
    fig = plt.figure(figsize=(15, 9.5))
    for k, s in enumerate(steps):
        ax = fig.add_subplot(2, 3, k + 1, projection="3d")
        for b in areas:
            draw_box(ax, b, "#74c476", 0.35)
        for b in obstacles:
            draw_box(ax, b, "#bdbdbd", 0.35)
        if dyn and s >= dyn["step"]:
            draw_box(ax, dyn["box"], "#e34a33", 0.5)
        for u, X in flown.items():
            Y = X[: s + 1]
            ax.plot(Y[:, 0], Y[:, 1], Y[:, 2], color=COLORS[u], lw=1.8, label=u)
            ax.scatter(*Y[-1], color=COLORS[u], s=18)
        for u, pad in pads.items():
            ax.scatter(*pad, marker="s", color=COLORS.get(u, "k"), s=14)
        for e in ca:
            if e["step"] <= s:
                # the collision-avoidance trajectory computed at the insertion
                P = np.asarray(e["trajectory"])
                ax.plot(P[:, 0], P[:, 1], P[:, 2], color="k", ls="--", lw=0.9)
                ax.scatter(*P[0], marker="^", color="k", s=30)
        for p in predicted:
            if p["step"] <= s and p["step"] >= s - 40:
                for name, path in p["paths"].items():
                    P = np.asarray(path)
                    ax.plot(P[:, 0], P[:, 1], P[:, 2], ls=":", lw=0.8,
                            color=COLORS[p["of"]], alpha=0.6)
        ax.set_xlim(-0.2, 1.8)
        ax.set_ylim(-0.2, 1.8)
        ax.set_zlim(-0.2, 1.8)
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
        ax.set_zlabel("z [m]", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(f"({'abcdef'[k]}) step {s}", fontsize=10)
        if k == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Fig. 8: mission scenes (green: release areas and the hover boxes above the "
                 "pads (squares), grey: hill and fires, red box: H_dyn; dotted: predicted "
                 "trajectories of the teammate; black dashed from the triangle: the "
                 "collision-avoidance trajectory)", fontsize=10)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    print(f"wrote {out}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("figure", choices=["7", "8"])
    ap.add_argument("--run", default=str(ROOT / "artifacts" / "mission"))
    ap.add_argument("--scenario", default=str(ROOT / "specs" / "mission" / "firefighting.yaml"))
    ap.add_argument("-o", "--output")
    args = ap.parse_args(argv)
    events, flown, predicted, summary = load(args.run)
    out = args.output or str(ROOT / "artifacts" / f"fig{args.figure}.png")
    if args.figure == "7":
        fig7(events, summary, out)
    else:
        scenario = yaml.safe_load(Path(args.scenario).read_text())
        fig8(scenario, events, flown, predicted, summary, out)


if __name__ == "__main__":
    main()
