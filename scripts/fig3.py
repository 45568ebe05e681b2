"""Fig. 3 of the paper: the Example III.1 transition system before and after
inserting the obstacle state 6 with Alg. 1 (``make fig3``).

Solid arrows: input 0; dashed arrows: input 1; thick arrows: the controller's
transitions; green: targets; red: forbidden states (new obstacle, or declared
forbidden by the algorithm); grey: states without a control symbol.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from symctl.insertion import insert, obstacle_cells  # noqa: E402
from symctl.spec import load_spec  # noqa: E402
from symctl.synthesis import synthesize  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def layout(values):
    """Columns by optimal value, rows in index order."""
    pos = {}
    cols = {}
    for x, v in enumerate(values):
        c = int(v) if np.isfinite(v) else int(np.nanmax(values[np.isfinite(values)])) + 1
        cols.setdefault(c, []).append(x)
    for c, xs in cols.items():
        for r, x in enumerate(xs):
            pos[x] = (c * 2.2, -(r - (len(xs) - 1) / 2) * 1.3)
    return pos


def draw(ax, spec, inp, forbidden, pos, title):
    nu = spec.n_inputs
    for x in range(spec.n_states):
        for u in range(nu):
            p = x * nu + u
            for y in spec.succ[spec.succ_ptr[p]:spec.succ_ptr[p + 1]]:
                chosen = inp[x] == u
                (x0, y0), (x1, y1) = pos[x], pos[int(y)]
                rad = 0.25 if u else -0.15
                ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                            arrowprops=dict(arrowstyle="-|>", lw=2.6 if chosen else 0.7,
                                            color="black" if chosen else "0.65",
                                            linestyle="--" if u else "-",
                                            shrinkA=13, shrinkB=13,
                                            connectionstyle=f"arc3,rad={rad}"))
    for x, (px, py) in pos.items():
        if forbidden[x]:
            face = "#e34a33"
        elif spec.targets[x]:
            face = "#74c476"
        elif inp[x] < 0:
            face = "0.8"
        else:
            face = "white"
        ax.add_patch(plt.Circle((px, py), 0.42, facecolor=face, edgecolor="black", zorder=3))
        ax.text(px, py, str(x), ha="center", va="center", fontsize=11, zorder=4)
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.autoscale_view()
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    ax.set_xlim(min(xs) - 1, max(xs) + 1)
    ax.set_ylim(min(ys) - 1, max(ys) + 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--spec", default=str(ROOT / "specs" / "fig3.yaml"))
    ap.add_argument("-o", "--output", default=str(ROOT / "artifacts" / "fig3.png"))
    ap.add_argument("--state", default="6", help="state to insert as the new obstacle")
    args = ap.parse_args(argv)
    spec = load_spec(args.spec)
    art, _ = synthesize(spec)
    before = art.controller.copy()
    forb0 = art.obstacle.copy()
    pos = layout(before.value)
    insert(art, obstacle_cells(art, states=[args.state]), "stopgap")
    forb1 = art.obstacle | ((before.input != -1) & (art.controller.input == -1))
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.5))
    draw(axes[0], spec, before.input, forb0, pos, "original controller $\\mu$")
    draw(axes[1], spec, art.controller.input, forb1, pos,
         f"after Alg. 1 with $H_{{new}} = \\{{{args.state}\\}}$")
    fig.text(0.5, 0.02, "solid: input 0, dashed: input 1, thick: controller; green: target, "
             "red: forbidden, grey: no symbol", ha="center")
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110, bbox_inches="tight")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
