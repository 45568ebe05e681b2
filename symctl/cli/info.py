"""``symctl info``: what a controller file holds."""

from __future__ import annotations

import json
import os

import click
import numpy as np

from .. import artifact
from .main import EXIT_CODES, cli, handle_errors


def summarize(path, a):
    """Summary dict of an artifact (the ``--json`` output)."""
    ctrl = a.controller
    win = np.isfinite(ctrl.value)
    d = {
        "file": path,
        "spec": a.name,
        "kind": a.kind,
        "objective": a.objective,
        "format_version": f"{a.meta.get('format_major')}.{a.meta.get('format_minor')}",
        "symctl_version": a.meta.get("symctl_version"),
        "created": a.meta.get("created"),
        "spec_sha256": a.spec_sha256,
        "cells": a.n_cells,
        "inputs": a.n_inputs,
        "pairs": a.n_cells * a.n_inputs,
        "winning_cells": int(win.sum()),
        "target_cells": int((a.target & ~a.obstacle).sum()),
        "obstacle_cells": int(a.obstacle.sum()),
        "cells_with_symbol": int((ctrl.input >= 0).sum()),
        "optimal": bool(a.optimal),
        "value_semantics": a.value_semantics,
        "max_value": float(ctrl.value[win].max()) if win.any() else None,
        "file_bytes": os.path.getsize(path),
        "state_names": list(a.state_names),
        "input_names": list(a.input_names),
        "insertions": a.history,
    }
    if a.safety:
        allowed = ctrl.allowed
        n_win = int(win.sum())
        d["safe_cells"] = int((a.safe & ~a.obstacle).sum())
        d["allowed_pairs"] = int(allowed.sum())
        d["allowed_inputs_per_winning_cell"] = (
            {"mean": d["allowed_pairs"] / n_win, "min": int(allowed[win].sum(axis=1).min()),
             "max": int(allowed[win].sum(axis=1).max())} if n_win else None)
        del d["max_value"]
    if a.kind == "ode":
        g = a.grid
        d["grid"] = {
            "counts": g.counts.tolist(), "lower": g.lower.tolist(), "upper": g.upper.tolist(),
            "width": g.width.tolist(), "periodic": g.periodic.tolist(),
        }
        d["dependent_dims"] = [a.state_names[i] for i in a.abstraction.dep_dims]
    return d


@cli.command("info", epilog=EXIT_CODES)
@click.argument("file", type=click.Path(dir_okay=False, path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@handle_errors
def info_cmd(file, as_json):
    """Describe the controller FILE: spec, objective, grid, cells, inputs,
    winning cells (for a safety controller its safe cells and permissive
    input sets), format version, sizes and the obstacles inserted since
    synthesis.

    \b
    Examples:
      symctl info artifacts/demo.h5
      symctl info artifacts/demo.h5 --json | jq .winning_cells
    """
    a = artifact.load(file)
    d = summarize(file, a)
    if as_json:
        click.echo(json.dumps(d))
        return
    lines = [
        f"file            {file} ({d['file_bytes']} bytes, format {d['format_version']}, "
        f"symctl {d['symctl_version']})",
        f"spec            {d['spec']} ({d['kind']}, sha256 {d['spec_sha256'][:12]})",
        f"objective       {d['objective']}"
        + (" (stay in the safe set forever; permissive: every input that keeps the loop in "
           "the winning set)" if a.safety else ""),
    ]
    if a.kind == "ode":
        g = d["grid"]
        dims = ", ".join(
            f"{n} [{lo:g}, {hi:g}] x{c}{' periodic' if p else ''}"
            for n, lo, hi, c, p in zip(a.state_names, g["lower"], g["upper"], g["counts"],
                                       g["periodic"]))
        lines.append(f"grid            {dims}")
        lines.append(f"dynamics reads  {', '.join(d['dependent_dims']) or '(no state)'}")
    lines += [
        f"cells           {d['cells']}",
        f"inputs          {d['inputs']} ({', '.join(a.input_names)})",
        f"pairs           {d['pairs']}",
    ]
    if a.safety:
        lines.append(f"safe cells      {d['safe_cells']} (obstacles removed)")
    else:
        lines.append(f"target cells    {d['target_cells']}")
    lines += [
        f"obstacle cells  {d['obstacle_cells']}",
        f"winning cells   {d['winning_cells']} ({100.0 * d['winning_cells'] / max(1, d['cells']):.1f} %)",
    ]
    if a.safety:
        per = d["allowed_inputs_per_winning_cell"]
        lines.append(f"allowed pairs   {d['allowed_pairs']}" + (
            f" ({per['mean']:.3g} inputs per winning cell, {per['min']} to {per['max']})"
            if per else ""))
        lines.append("maximal         yes (the greatest controlled-invariant set; insertions "
                     "keep it maximal)")
    else:
        lines += [
            f"optimal         {'yes' if d['optimal'] else 'no (stopgap insertions since synthesis)'}",
            f"values          {d['value_semantics']}",
        ]
        if d["max_value"] is not None:
            lines.append(f"max value       {d['max_value']:.6g}")
    if a.history:
        lines.append(f"insertions      {len(a.history)}")
        for h in a.history:
            what = (f"boxes={h.get('boxes')}" if h.get("boxes") else
                    f"states={h.get('states')}")
            lines.append(f"  - {h.get('time', '?')} mode={h.get('mode')} {what}"
                         f" forbidden={h.get('newly_forbidden')} switched={h.get('switched')}")
    else:
        lines.append("insertions      none")
    click.echo("\n".join(lines))
