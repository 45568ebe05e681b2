"""State sets of a spec: targets, obstacles (and, for later objectives, safe
sets), written as boxes.

A set is a union of entries; an entry is a box, a mapping state-name ->
``[lo, hi]`` or ``'R'`` (unbounded).  States not named are unbounded.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

from .common import Ctx, show


@dataclass(frozen=True)
class Box:
    """An axis-aligned closed box in state coordinates.

    ``bounds[i] == (lo, hi)``; an unbounded dimension is ``(-inf, inf)``.
    In a periodic dimension ``lo`` may exceed the grid's upper bound or the
    interval may wrap; it is read modulo the period.
    """

    bounds: tuple

    def __post_init__(self):
        object.__setattr__(self, "bounds", tuple((float(a), float(b)) for a, b in self.bounds))


_UNBOUNDED = ("R", "all")


def target_key(data, ctx, required=True):
    """Which of ``target`` / ``targets`` a spec uses (not both)."""
    if "target" in data and "targets" in data:
        ctx.fail("targets", "give either 'target' or 'targets', not both")
    key = "targets" if "targets" in data else "target"
    if key not in data and required:
        ctx.fail("target", "missing required key 'target' in spec")
    return key


def parse_sets(ctx, raw, key, state_names, required):
    """A set: one box or a list of boxes, each a mapping state -> [lo, hi].

    Returns
    -------
    tuple of Box
    """
    if raw is None:
        if required:
            ctx.fail(key, "expected a non-empty list of boxes")
        return ()
    if isinstance(raw, dict):
        items = [(key, raw)]
    elif isinstance(raw, list):
        if not raw and required:
            ctx.fail(key, "expected a non-empty list of boxes, got []")
        items = [(f"{key}[{i}]", b) for i, b in enumerate(raw)]
    else:
        ctx.fail(key, f"expected a list of boxes (mappings state -> [lo, hi]), got {show(raw)}")
    out = []
    for p, b in items:
        ctx.mapping(b, p, "a box: a mapping state -> [lo, hi] or 'R'")
        bounds = [(-math.inf, math.inf)] * len(state_names)
        for k, v in b.items():
            kp = f"{p}.{k}"
            if k not in state_names:
                close = difflib.get_close_matches(str(k), state_names, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ";"
                ctx.fail(kp, f"unknown state {show(k)} in box{hint} states: " + ", ".join(state_names))
            if isinstance(v, str) and v.strip() in _UNBOUNDED:
                continue
            if not isinstance(v, list) or len(v) != 2:
                ctx.fail(kp, f"expected [lo, hi] (two numbers) or 'R', got {show(v)}")
            lo = ctx.number(v[0], kp, finite=False)
            hi = ctx.number(v[1], kp, finite=False)
            if lo > hi:
                ctx.fail(kp, f"empty interval: lo = {lo:g} > hi = {hi:g} in {show(v)}")
            if lo == math.inf or hi == -math.inf:
                ctx.fail(kp, f"interval {show(v)} is empty")
            bounds[state_names.index(k)] = (lo, hi)
        out.append(Box(bounds=tuple(bounds)))
    return tuple(out)


def parse_boxes(raw, state_names, key="boxes", source=None):
    """Boxes written as in a spec (a list of mappings ``state -> [lo, hi]``
    or ``'R'``, or a single mapping), e.g. from a YAML file of obstacles.

    Returns
    -------
    tuple of Box

    Raises
    ------
    SpecError
    """
    return parse_sets(Ctx(source), raw, key, list(state_names), required=True)
