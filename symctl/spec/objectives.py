"""The ``objective:`` key: which game the controller solves.

Only ``reach-avoid`` (the default) exists so far: reach the target set while
avoiding the obstacles, with the least worst-case cost.  Objectives are
listed in :data:`OBJECTIVES`; a new one (e.g. ``safety``: stay in a safe set
forever) adds its name there and the set keys it reads to :data:`KEYS` (the
loaders then accept those keys, and only those, for it), and parses its sets
in :mod:`.ode` / :mod:`.finite` with :func:`symctl.spec.sets.parse_sets`.
"""

from __future__ import annotations

from .common import show

#: Accepted values of ``objective:``, the default first.
OBJECTIVES = ("reach-avoid",)

DEFAULT = OBJECTIVES[0]

#: Set keys each objective reads (``target``/``targets`` and ``obstacles``);
#: the loaders accept exactly these set keys for the spec's objective.
KEYS = {"reach-avoid": ("target", "targets", "obstacles")}

#: Every set key of any objective.
SET_KEYS = frozenset(k for keys in KEYS.values() for k in keys)


def allowed_keys(keys, objective):
    """``keys`` (a kind's top-level keys, in order) without the set keys that
    ``objective`` does not read."""
    return tuple(k for k in keys if k not in SET_KEYS or k in KEYS[objective])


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
