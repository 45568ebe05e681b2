"""SCOTS v0.2's files and decisions, read and restated for comparisons with
symctl (used by ``bench/scots.py`` and the tests; imports nothing of the
benchmark harness).

* :func:`parse_stdout`: the counts an example prints;
* :func:`read_scots_controller`: a ``controller.scs`` (grids, winning
  domain, valid inputs);
* :func:`scots_to_flat`: SCOTS's state ids (first dimension fastest) as
  symctl's flat cell indices (last dimension fastest);
* :func:`compare_cells`: a symctl controller file against a
  ``controller.scs``, cell by cell;
* :func:`scots_aircraft_target`, :func:`aircraft_check`: SCOTS's
  hand-written aircraft target and symctl's abstraction solved with it.

``python bench/scots_files.py aircraft-check SYMCTL.h5 [controller.scs]
OUT.json`` runs :func:`aircraft_check` (the benchmark runs it in a child
process: it loads and solves the 8-million-cell controller).
"""

from __future__ import annotations

import json
import math
import re
import sys


def parse_stdout(text):
    """SCOTS's printed winning-domain size and number of transitions."""
    win = re.search(r"Winning domain size:\s*(\d+)", text)
    tr = re.search(r"Number of transitions:\s*(\d+)", text)
    return (int(win.group(1)) if win else None), (int(tr.group(1)) if tr else None)


def _block(lines, start, tag):
    """The lines of the ``#VECTOR:tag`` block after ``start``: list of float."""
    i = lines.index(f"#VECTOR:{tag}", start)
    n = int(lines[i + 1].split(":")[1])
    return [float(v) for v in lines[i + 2:i + 2 + n]], i + 2 + n


def read_scots_controller(path):
    """A SCOTS v0.2 ``controller.scs``: the state and input grids and the
    winning domain.

    Returns
    -------
    dict with ``state``/``input`` (each ``{"eta", "lower_left", "upper_right",
    "counts"}``, SCOTS's grid points), ``n_states``, and ``inputs``: dict
    SCOTS state id -> list of SCOTS input ids (the winning states only:
    for a reachability game one input each, targets excluded; for an
    invariance game every valid input).
    """
    with open(path) as fh:
        text = fh.read()
    head, sep, data = text.partition("#MATRIX:DATA\n")
    if not sep:
        raise ValueError(f"{path}: no winning domain (#MATRIX:DATA)")
    lines = head.splitlines()
    grids = []
    pos = 0
    for _ in range(2):
        i = lines.index("#TYPE:UNIFORMGRID", pos)
        eta, j = _block(lines, i, "ETA")
        ll, j = _block(lines, j, "LOWER_LEFT")
        ur, j = _block(lines, j, "UPPER_RIGHT")
        counts = [int(round((u - lo) / e)) + 1 for e, lo, u in zip(eta, ll, ur)]
        grids.append({"eta": eta, "lower_left": ll, "upper_right": ur, "counts": counts})
        pos = j
    first, _, body = data.partition("\n")
    n_states = int(first.split(":")[1].split()[0])
    inputs = {}
    for ln in body.split("\n"):
        if not ln or ln.startswith("#"):
            break
        parts = ln.split()
        inputs[int(parts[0])] = [int(p) for p in parts[1:]]
    return {"state": grids[0], "input": grids[1], "n_states": n_states, "inputs": inputs}


def scots_to_flat(ids, counts):
    """SCOTS's state ids (first dimension fastest) as symctl's flat cell
    indices (row-major, last dimension fastest): ndarray int64."""
    import numpy as np

    ids = np.asarray(ids, dtype=np.int64)
    idx = []
    for n in counts:
        idx.append(ids % n)
        ids = ids // n
    return np.ravel_multi_index(idx, counts).astype(np.int64)


def transitions_outside_obstacles(art):
    """The transitions of the pairs of non-obstacle cells (SCOTS's vehicle
    example computes none for the cells its ``avoid`` marks): int."""
    import numpy as np

    ab = art.abstraction
    g = ab.grid
    cells = np.flatnonzero(~art.obstacle)
    j = np.array(np.unravel_index(cells, tuple(g.counts)))
    k = (j * ab.cls_stride[:, None]).sum(axis=0)
    total = 0
    for u in range(ab.n_inputs):
        lo = j + ab.off_lo[k, u].T.astype(np.int64)
        ex = ab.ext[k, u].T.astype(np.int64)
        n = g.counts[:, None]
        fail = ~ab.valid[k, u] | np.any(~g.periodic[:, None] & ((lo < 0) | (lo + ex > n)), axis=0)
        total += int(np.prod(ex, axis=0)[~fail].sum())
    return total


def compare_cells(h5, scs, objective):
    """Cell-by-cell comparison of symctl's controller file with SCOTS's
    ``controller.scs``: dict with ``same_cells`` (the winning sets agree;
    targets excluded for reach-avoid, as SCOTS writes them), the number of
    cells won only by one side, and for safety ``same_inputs`` (every
    permissive input set agrees)."""
    import numpy as np

    from symctl import artifact

    a = artifact.load(h5)
    sc = read_scots_controller(scs)
    counts = [int(c) for c in a.grid.counts]
    if sc["state"]["counts"] != counts:
        return {"same_cells": False, "note": f"grids differ: SCOTS {sc['state']['counts']}, "
                                             f"symctl {counts}"}
    ids = np.fromiter(sc["inputs"].keys(), dtype=np.int64, count=len(sc["inputs"]))
    theirs = np.zeros(a.n_cells, dtype=bool)
    theirs[scots_to_flat(ids, counts)] = True
    mine = np.isfinite(a.controller.value) & ~a.target
    out = {"same_cells": bool(np.array_equal(mine, theirs)),
           "symctl_only": int((mine & ~theirs).sum()), "scots_only": int((theirs & ~mine).sum())}
    if a.obstacle.any():
        out["transitions_outside_obstacles"] = transitions_outside_obstacles(a)
    if objective == "safety":
        icounts = sc["input"]["counts"]
        nu = a.n_inputs
        allowed = np.zeros((a.n_cells, nu), dtype=bool)
        flat = scots_to_flat(ids, counts)
        for f, i in zip(flat, ids):
            js = sc["inputs"][int(i)]
            if js:
                allowed[f, scots_to_flat(js, icounts)] = True
        out["same_inputs"] = bool(np.array_equal(allowed, a.controller.allowed))
    return out


def scots_aircraft_target(grid):
    """SCOTS's aircraft target, as its example decides it (the cell box
    inflated by z inside the target box, and its hand-written bound of the
    sink rate at the cell centre, with SCOTS's cell centres ``first + i *
    eta``): (N,) bool over symctl's flat cells of the same grid."""
    import numpy as np

    eta = [25.0 / 362, 3 * math.pi / 180 / 66, 56.0 / 334]
    first = [840 * eta[0], -66 * eta[1], 0.0]
    z = [0.0125, 0.0025 / 180 * math.pi, 0.05]
    t_lb, t_ub = [63, -3 * math.pi / 180, 0], [75, 0, 2.5]
    n = [int(c) for c in grid.counts]
    out = np.zeros(grid.size, dtype=bool)
    for i0 in range(n[0]):
        x0 = first[0] + i0 * eta[0]
        if not (t_lb[0] <= x0 - eta[0] / 2.0 - z[0] and x0 + eta[0] / 2.0 + z[0] <= t_ub[0]):
            continue
        for i1 in range(n[1]):
            x1 = first[1] + i1 * eta[1]
            if not (t_lb[1] <= x1 - eta[1] / 2.0 - z[1] and x1 + eta[1] / 2.0 + z[1] <= t_ub[1]):
                continue
            c_ub0 = x0 + eta[0] / 2.0 + z[0]
            if not -0.91 <= (x0 * math.sin(x1) - eta[0] / 2.0 - z[0] - c_ub0 * (eta[1] / 2.0 - z[1])):
                continue
            for i2 in range(n[2]):
                x2 = first[2] + i2 * eta[2]
                if t_lb[2] <= x2 - eta[2] / 2.0 - z[2] and x2 + eta[2] / 2.0 + z[2] <= t_ub[2]:
                    out[(i0 * n[1] + i1) * n[2] + i2] = True
    return out


def aircraft_check(h5, scs=None):
    """symctl's aircraft controller against SCOTS's target decision: the
    target cells where they differ, the winning set when symctl's abstraction
    is solved with SCOTS's target cells (compared with SCOTS's
    ``controller.scs`` cell by cell when given), and the cells won only
    through symctl's extra target cells.  Returns a dict."""
    import numpy as np

    from symctl import artifact
    from symctl.solver import BoxArrays, solve

    a = artifact.load(h5)
    theirs_t = scots_aircraft_target(a.grid)
    mine_t = a.target
    c = solve(BoxArrays.from_abstraction(a.abstraction), theirs_t, a.obstacle)
    win_t = np.isfinite(c.value)
    win_m = np.isfinite(a.controller.value)
    out = {
        "targets_symctl": int(mine_t.sum()), "targets_scots": int(theirs_t.sum()),
        "targets_symctl_only": int((mine_t & ~theirs_t).sum()),
        "targets_scots_only": int((theirs_t & ~mine_t).sum()),
        "winning_with_scots_target": int((win_t & ~theirs_t).sum()),
        "winning_symctl": int((win_m & ~mine_t).sum()),
        # every cell won with SCOTS's target is won (or a target) with symctl's
        "scots_target_win_within_symctl": bool(not (win_t & ~win_m).any()),
        "won_only_with_symctl_target": int((win_m & ~win_t).sum()),
    }
    if scs is not None:
        sc = read_scots_controller(scs)
        ids = np.fromiter(sc["inputs"].keys(), dtype=np.int64, count=len(sc["inputs"]))
        theirs = np.zeros(a.n_cells, dtype=bool)
        theirs[scots_to_flat(ids, [int(n) for n in a.grid.counts])] = True
        out["same_cells_with_scots_target"] = bool(np.array_equal(win_t & ~theirs_t, theirs))
    return out


def main(argv):
    """``python bench/scots_files.py aircraft-check H5 [SCS] OUT.json``."""
    if len(argv) >= 3 and argv[0] == "aircraft-check":
        h5, rest = argv[1], argv[2:]
        scs, out = (rest[0], rest[1]) if len(rest) == 2 else (None, rest[0])
        d = aircraft_check(h5, scs)
        with open(out, "w") as fh:
            json.dump(d, fh, indent=2)
        print(json.dumps(d))
        return 0
    print("usage: python bench/scots_files.py aircraft-check SYMCTL.h5 [SCOTS-controller.scs] OUT.json",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
