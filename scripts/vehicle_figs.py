"""Figs. 4 and 5 of the paper: the vehicle of Section IV under the obstacles
H0 (the right lane blocked: swerve) and H1 (a speed limit: slow down),
inserted into the operating controller (``make fig4``, ``make fig5``).

Both figures simulate the real ODE (``symctl.simulation``) from the start
state documented in docs/specs.md, once with the original controller and once
with the obstacle inserted by Alg. 1 (stopgap) after a few steps.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from symctl import artifact  # noqa: E402
from symctl.simulation import Injection, simulate  # noqa: E402
from symctl.spec import Box, load_spec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
INF = np.inf
H0 = Box(((20, 40), (0, 4), (-INF, INF), (0, 18)))
H1 = Box(((20, 40), (0, 8), (-INF, INF), (12, 18)))


def run(art, spec, start, inject, step, seed):
    a = copy.deepcopy(art)
    inj = [Injection(step, (inject,), "stopgap")] if inject is not None else []
    tr = simulate(a, spec, np.array([start]), steps=400, seed=seed, injections=inj)
    n = int(tr.steps[0])
    return tr.states[: n + 1, 0], tr.outcome[0], tr.injections


def road(ax):
    ax.add_patch(Rectangle((0, 0), 60, 8, facecolor="0.93", edgecolor="none", zorder=0))
    ax.axhline(4, color="0.4", lw=1.2, ls=(0, (8, 6)), zorder=1)
    for y in (2, 6):
        ax.axhline(y, color="0.75", lw=0.6, zorder=1)
    ax.add_patch(Rectangle((55, 0), 5, 4, facecolor="#a1d99b", edgecolor="#31a354", zorder=1,
                           label="target"))
    ax.set_xlim(0, 60)
    ax.set_ylim(0, 8)
    ax.set_xlabel("$x_1$ [m]")


def fig4(art, spec, start, step, seed, out):
    orig, o1, _ = run(art, spec, start, None, step, seed)
    pat, o2, inj = run(art, spec, start, H0, step, seed)
    fig, ax = plt.subplots(figsize=(11, 3.2))
    road(ax)
    ax.add_patch(Rectangle((20, 0), 20, 4, facecolor="#fc9272", edgecolor="#de2d26", hatch="//",
                           zorder=2, label="$H_0$ (inserted)"))
    ax.plot(orig[:, 0], orig[:, 1], color="0.3", lw=1.5, ls="--", label=f"original ({o1})")
    ax.plot(pat[:, 0], pat[:, 1], color="#3182bd", lw=2.2, label=f"after Alg. 1 ({o2})")
    ax.plot(pat[step, 0], pat[step, 1], "k^", ms=7, label=f"insertion at step {step}")
    ax.set_ylabel("$x_2$ [m]")
    lat = inj[0].latency_s if inj else float("nan")
    ax.set_title(f"Fig. 4: swerving around $H_0$ (start {tuple(start)}, insertion {lat:.2f} s)")
    ax.legend(loc="upper left", fontsize=8, ncol=3)
    fig.savefig(out, dpi=130, bbox_inches="tight")
    print(f"wrote {out}: original {o1}, patched {o2}, min x2 over x1 in [20,40]: "
          f"{pat[(pat[:, 0] > 20) & (pat[:, 0] < 40), 1].min() if ((pat[:, 0] > 20) & (pat[:, 0] < 40)).any() else float('nan'):.2f}")


def fig5(art, spec, start, step, seed, out):
    orig, o1, _ = run(art, spec, start, None, step, seed)
    pat, o2, inj = run(art, spec, start, H1, step, seed)
    fig, ax = plt.subplots(figsize=(9, 3.6))
    ax.add_patch(Rectangle((20, 12), 20, 6, facecolor="#fc9272", edgecolor="#de2d26", hatch="//",
                           label="$H_1$ (inserted)"))
    ax.plot(orig[:, 0], orig[:, 3], color="0.3", lw=1.5, ls="--", label=f"original ({o1})")
    ax.plot(pat[:, 0], pat[:, 3], color="#3182bd", lw=2.2, label=f"after Alg. 1 ({o2})")
    ax.axhline(12, color="#de2d26", lw=0.8)
    ax.set_xlim(0, 60)
    ax.set_ylim(0, 18)
    ax.set_xlabel("$x_1$ [m]")
    ax.set_ylabel("speed $x_4$ [m/s]")
    lat = inj[0].latency_s if inj else float("nan")
    ax.set_title(f"Fig. 5: slowing down for $H_1$ (start {tuple(start)}, insertion {lat:.2f} s)")
    ax.legend(loc="lower right", fontsize=8)
    fig.savefig(out, dpi=130, bbox_inches="tight")
    sel = (pat[:, 0] > 20) & (pat[:, 0] < 40)
    print(f"wrote {out}: original {o1} (max speed {orig[:, 3].max():.1f}), patched {o2} "
          f"(max speed in [20,40]: {pat[sel, 3].max() if sel.any() else float('nan'):.1f})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("figure", choices=["4", "5"])
    ap.add_argument("--controller", default=str(ROOT / "artifacts" / "vehicle.h5"))
    ap.add_argument("--start", default="2,2,0,10", help="start state x1,x2,x3,x4")
    ap.add_argument("--step", type=int, default=3, help="insertion step")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-o", "--output")
    args = ap.parse_args(argv)
    art = artifact.load(args.controller)
    spec = load_spec(art.spec_text)
    start = [float(v) for v in args.start.split(",")]
    out = args.output or str(ROOT / "artifacts" / f"fig{args.figure}.png")
    (fig4 if args.figure == "4" else fig5)(art, spec, start, args.step, args.seed, out)


if __name__ == "__main__":
    main()
