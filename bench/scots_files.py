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
* :func:`scots_aircraft_target`, :data:`AIRCRAFT_SCOTS_L`,
  :func:`aircraft_check`: SCOTS's hand-written aircraft target and growth
  bound, and the cells in which symctl's aircraft and SCOTS's differ.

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


#: SCOTS's hard-coded growth bound of the aircraft (its ``radius_post``;
#: ``L[i][2] = 0``), in symctl's spec syntax: what ``aircraft_scots_l`` puts in
#: place of ``growth_bound: auto``.  It is not a valid bound (docs/specs.md).
AIRCRAFT_SCOTS_L = """growth_bound:
  v: {v: -0.00191867*(2.7 + 3.08*c**2), gam: 9.81}
  gam: {v: 0.002933 + 0.004802*a, gam: 0.003623}
  h: {v: 0.07483, gam: 83.22}
"""


def aircraft_scots_l(text):
    """The aircraft spec's text with SCOTS's hand-written L for its growth
    bound: str."""
    if "growth_bound: auto\n" not in text:
        raise ValueError("the aircraft spec has no 'growth_bound: auto' line to replace")
    return text.replace("growth_bound: auto\n", AIRCRAFT_SCOTS_L)


def _winning_ids(scs, grid):
    import numpy as np

    sc = read_scots_controller(scs)
    ids = np.fromiter(sc["inputs"].keys(), dtype=np.int64, count=len(sc["inputs"]))
    out = np.zeros(grid.size, dtype=bool)
    out[scots_to_flat(ids, [int(n) for n in grid.counts])] = True
    return out


def aircraft_check(h5, scs=None):
    """Every cell in which symctl's aircraft controller (``h5``: the shipped
    spec, its sound growth bound and interval-arithmetic target) and SCOTS's
    winning set differ, explained by the two differences of the problems.

    Four winning sets (targets not counted, as SCOTS counts):

    * ``W1``: SCOTS's hand-written L and SCOTS's target cells -- SCOTS's own
      problem; equal to SCOTS's ``controller.scs`` cell by cell (when given);
    * ``W2``: SCOTS's L and symctl's target;
    * ``W3``: symctl's (the file): the sound bound and symctl's target;
    * ``W4``: the sound bound and SCOTS's target cells.

    symctl's target contains SCOTS's (a larger target wins at least the same
    cells on the same abstraction), so ``W4 ⊆ W3 ∪ T``; a cell won by SCOTS
    and not by symctl is in ``W1 \\ W4``: won only with SCOTS's L.  A cell won
    by symctl and not by SCOTS is won with the sound bound and SCOTS's target
    (``W4 \\ W1``: where the sound L is smaller than SCOTS's) or only through
    symctl's extra target cells (``W3 \\ W4``).  Returns a dict of counts."""
    import numpy as np

    from symctl import artifact
    from symctl.solver import BoxArrays, solve
    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    a = artifact.load(h5)
    grid = a.grid
    T_s = scots_aircraft_target(grid)
    T_m = a.target

    def won(art, target):
        c = solve(BoxArrays.from_abstraction(art.abstraction), target, art.obstacle)
        return np.isfinite(c.value) & ~target

    W3 = np.isfinite(a.controller.value) & ~T_m
    W4 = won(a, T_s)
    del a
    b, rep = synthesize(load_spec(aircraft_scots_l(artifact.load(h5).spec_text)))
    W1 = won(b, T_s)
    W2 = np.isfinite(b.controller.value) & ~b.target
    del b
    scots_only = W1 & ~W3 & ~T_m
    mine_only = W3 & ~W1 & ~T_s
    out = {
        "targets_symctl": int(T_m.sum()), "targets_scots": int(T_s.sum()),
        "targets_symctl_only": int((T_m & ~T_s).sum()),
        "targets_scots_only": int((T_s & ~T_m).sum()),
        "transitions_scots_l": rep.transitions,
        "winning_scots_l_scots_target": int(W1.sum()),
        "winning_scots_l_symctl_target": int(W2.sum()),
        "winning_symctl": int(W3.sum()),
        "winning_sound_scots_target": int(W4.sum()),
        "scots_only": int(scots_only.sum()),
        "scots_only_explained_by_scots_l": bool(not (scots_only & ~(W1 & ~W4)).any()),
        "symctl_only": int(mine_only.sum()),
        "symctl_only_by_bound": int((mine_only & W4).sum()),
        "symctl_only_by_target": int((mine_only & ~W4).sum()),
        "sound_target_monotone": bool(not (W4 & ~(W3 | T_m)).any()),
    }
    if scs is not None:
        out["same_cells_as_scots"] = bool(np.array_equal(W1, _winning_ids(scs, grid)))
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
