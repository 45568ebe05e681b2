"""The ``objective:`` key: which game the controller solves.

Only ``reach-avoid`` (the default) exists so far: reach the target set while
avoiding the obstacles, with the least worst-case cost.  Objectives are
listed in :data:`OBJECTIVES`; a new one (e.g. ``safety``: stay in a safe set
forever) adds its name there, the keys it needs to :data:`KEYS`, and its
parsing to :func:`parse_objective`'s callers.
"""

from __future__ import annotations

from .common import show

#: Accepted values of ``objective:``, the default first.
OBJECTIVES = ("reach-avoid",)

DEFAULT = OBJECTIVES[0]

#: Set keys each objective reads (``target``/``targets`` and ``obstacles``).
KEYS = {"reach-avoid": ("target", "targets", "obstacles")}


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
