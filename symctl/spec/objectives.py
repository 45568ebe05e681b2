"""The ``objective:`` key: which game the controller solves.

``reach-avoid`` (the default)
    reach the target set while avoiding the obstacles, with the least
    worst-case cost (keys ``target``/``targets``, ``obstacles``, ``cost``).
``safety``
    stay in the safe set forever (the maximal controlled-invariant subset of
    ``safe`` minus the obstacles, with every input that keeps the loop in it;
    keys ``safe``, ``obstacles``; no cost).

Objectives are listed in :data:`OBJECTIVES`; each names the keys it reads in
:data:`KEYS` (the loaders accept those keys, and only those, for it; a key of
another objective is reported with a message saying which objective reads
it), and parses its sets in :mod:`.ode` / :mod:`.finite` with
:func:`symctl.spec.sets.parse_sets`.
"""

from __future__ import annotations

from .common import show

#: Accepted values of ``objective:``, the default first.
OBJECTIVES = ("reach-avoid", "safety")

DEFAULT = OBJECTIVES[0]

#: Keys each objective reads (its sets, and the running cost of
#: reach-avoid); the loaders accept exactly these of :data:`OBJECTIVE_KEYS`
#: for the spec's objective.
KEYS = {"reach-avoid": ("target", "targets", "obstacles", "cost"),
        "safety": ("safe", "obstacles")}

#: Every objective-dependent key of any objective.
OBJECTIVE_KEYS = frozenset(k for keys in KEYS.values() for k in keys)

_WHY = {
    ("safety", "target"): "a safety objective has no target: give the set to stay in as 'safe'",
    ("safety", "targets"): "a safety objective has no target: give the set to stay in as 'safe'",
    ("safety", "cost"): "a safety objective has no running cost (the loop stays in the safe "
                        "set forever); remove 'cost', or use objective: reach-avoid",
    ("reach-avoid", "safe"): "'safe' is the set of objective: safety; a reach-avoid spec "
                             "gives 'target' (and 'obstacles')",
}


def allowed_keys(keys, objective):
    """``keys`` (a kind's top-level keys, in order) without the
    objective-dependent keys that ``objective`` does not read."""
    return tuple(k for k in keys if k not in OBJECTIVE_KEYS or k in KEYS[objective])


def check_objective_keys(ctx, data, objective):
    """Fail on a key that another objective reads (``target`` in a safety
    spec, ``safe`` in a reach-avoid one), saying what to do."""
    for k in data:
        if k in OBJECTIVE_KEYS and k not in KEYS[objective]:
            why = _WHY.get((objective, k)) or f"'{k}' is not read by objective {objective}"
            ctx.fail(str(k), f"{why} (objective: {objective})")


def parse_objective(ctx, data):
    """The objective of a spec (``data["objective"]``, default
    ``reach-avoid``): one of :data:`OBJECTIVES`.

    Raises
    ------
    SpecError
        For any other value, naming the allowed ones.
    """
    raw = data.get("objective", DEFAULT)
    if not isinstance(raw, str) or raw.strip() not in OBJECTIVES:
        ctx.fail("objective", f"unknown objective {show(raw)}; expected one of: "
                 + ", ".join(OBJECTIVES) + f" (default {DEFAULT})")
    return raw.strip()
