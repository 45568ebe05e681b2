"""State sets of a spec: targets, obstacles (and, for later objectives, safe
sets).

A set is a union of entries; an entry is a box, a mapping state-name ->
``[lo, hi]`` or ``'R'`` (unbounded), optionally with a condition ``where:``
in the expression language (``where: x1*sin(x2) >= -0.91``): the entry is
then the set of points of the box that satisfy the condition.  States not
named are unbounded.  How entries become cells (inner approximation for
targets and safe sets, outer for obstacles, by interval arithmetic) is
:mod:`symctl.sets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from ..expr import Predicate, compile_predicate, substitute
from .common import Ctx, show

#: The key of a set entry that holds its condition.
WHERE = "where"


@dataclass(frozen=True)
class Box:
    """An axis-aligned closed box in state coordinates, optionally cut by a
    condition.

    ``bounds[i] == (lo, hi)``; an unbounded dimension is ``(-inf, inf)``.
    In a periodic dimension ``lo`` may exceed the grid's upper bound or the
    interval may wrap; it is read modulo the period.  ``where`` (a
    :class:`~symctl.expr.Predicate` over state names, definitions inlined)
    restricts the box to the points that satisfy it; ``None``: the whole box.
    """

    bounds: tuple
    where: Optional[Predicate] = None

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


def _where(ctx, raw, key, model):
    """The condition of a set entry (a string, or a list of strings that must
    all hold), over states and definitions of states only."""
    if model is None:
        ctx.fail(key, "a condition ('where:') is allowed in the sets of a spec only; give boxes here")
    if isinstance(raw, list):
        if not raw or not all(isinstance(r, str) for r in raw):
            ctx.fail(key, f"expected a condition or a list of conditions (strings), got {show(raw)}")
        text = " and ".join(f"({r})" for r in raw)
    elif isinstance(raw, str):
        text = raw
    else:
        ctx.fail(key, f"expected a condition such as 'x1*sin(x2) >= -0.91', got {show(raw)}")
    pred = compile_predicate(text, model.all_names, key, ctx.source)
    inputs = sorted(n for n in pred.names
                    if n in model.input_names or (n not in model.sidx and model.def_uses_input(n)))
    if inputs:
        ctx.fail(key, f"the condition {show(raw)} uses {', '.join(inputs)}, which depends on an input; "
                 "a set is a set of states: use states and definitions of states only")
    tree = substitute(pred.tree, model.inlined_trees())
    return Predicate(text, frozenset(tree.names()), tree)


def parse_sets(ctx, raw, key, state_names, required, model=None):
    """A set: one entry or a list of entries, each a mapping state -> [lo, hi]
    with an optional ``where:`` condition (only where ``model`` is given).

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
        where = None
        for k, v in b.items():
            kp = f"{p}.{k}"
            if k == WHERE and k not in state_names:
                where = _where(ctx, v, kp, model)
                continue
            if k not in state_names:
                import difflib  # (only for the message: not at start-up)

                close = difflib.get_close_matches(str(k), state_names, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ";"
                extra = ", or 'where: CONDITION'" if model is not None else ""
                ctx.fail(kp, f"unknown state {show(k)} in box{hint} states: " + ", ".join(state_names)
                         + extra)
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
        out.append(Box(bounds=tuple(bounds), where=where))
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
