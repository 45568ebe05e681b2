"""``symctl info``: what a controller file holds."""

from __future__ import annotations

import json

import click

from .. import api
from .main import EXIT_CODES, cli, handle_errors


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
    c = api.open_controller(file)
    d = c.info()
    safety = d["objective"] == "safety"
    if as_json:
        click.echo(json.dumps(d))
        return
    lines = [
        f"file            {file} ({d['file_bytes']} bytes, format {d['format_version']}, "
        f"symctl {d['symctl_version']})",
        f"spec            {d['spec']} ({d['kind']}, sha256 {d['spec_sha256'][:12]})",
        f"objective       {d['objective']}"
        + (" (stay in the safe set forever; permissive: every input that keeps the loop in "
           "the winning set)" if safety else ""),
    ]
    if d["kind"] == "ode":
        g = d["grid"]
        dims = ", ".join(
            f"{n} [{lo:g}, {hi:g}] x{c}{' periodic' if p else ''}"
            for n, lo, hi, c, p in zip(d["state_names"], g["lower"], g["upper"], g["counts"],
                                       g["periodic"]))
        lines.append(f"grid            {dims}")
        lines.append(f"dynamics reads  {', '.join(d['dependent_dims']) or '(no state)'}")
    lines += [
        f"cells           {d['cells']}",
        f"inputs          {d['inputs']} ({', '.join(d['input_names'])})",
        f"pairs           {d['pairs']}",
    ]
    if safety:
        lines.append(f"safe cells      {d['safe_cells']} (obstacles removed)")
    else:
        lines.append(f"target cells    {d['target_cells']}")
    lines += [
        f"obstacle cells  {d['obstacle_cells']}",
        f"winning cells   {d['winning_cells']} ({100.0 * d['winning_cells'] / max(1, d['cells']):.1f} %)",
    ]
    if safety:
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
    if d["insertions"]:
        lines.append(f"insertions      {len(d['insertions'])}")
        for h in d["insertions"]:
            what = (f"boxes={h.get('boxes')}" if h.get("boxes") else
                    f"states={h.get('states')}")
            lines.append(f"  - {h.get('time', '?')} mode={h.get('mode')} {what}"
                         f" forbidden={h.get('newly_forbidden')} switched={h.get('switched')}")
    else:
        lines.append("insertions      none")
    click.echo("\n".join(lines))
