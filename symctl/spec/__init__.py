"""Specifications: the YAML description of a control problem.

Two kinds of spec exist (see ``docs/spec-format.md``):

* ``kind: ode`` -- a nonlinear ODE with disturbance on a uniform grid, which
  symctl abstracts with a growth bound;
* ``kind: finite`` -- an explicit finite transition system (states, inputs,
  successor lists), e.g. the paper's Fig. 3 example.

``load_spec`` parses and validates a spec and returns an :class:`OdeSpec` or a
:class:`FiniteSpec`.  Every mistake raises :class:`symctl.errors.SpecError`
naming the key path, the bad value and what was expected.

The loader is split by concept: :mod:`.common` (YAML, key paths, typed
fields), :mod:`.objectives` (the ``objective:`` key), :mod:`.sets` (targets,
obstacles), :mod:`.dynamics` (grid, inputs, definitions, ``f``, disturbance,
growth bound), :mod:`.ode` and :mod:`.finite` (the two kinds).
"""

from __future__ import annotations

from ..errors import ExpressionError, SpecError  # noqa: F401  (re-exported for callers)
from .common import MAX_CELLS, SPEC_FORMAT_VERSION, Ctx, read, show
from .dynamics import InputDim, StateDim
from .finite import FiniteSpec, load_finite
from .objectives import OBJECTIVES, parse_objective
from .ode import OdeSpec, load_ode
from .sets import Box, parse_boxes

__all__ = [
    "load_spec", "parse_boxes", "Box", "StateDim", "InputDim", "OdeSpec", "FiniteSpec",
    "SpecError", "ExpressionError", "OBJECTIVES", "SPEC_FORMAT_VERSION", "MAX_CELLS",
]

KINDS = ("ode", "finite")


def load_spec(path_or_text, source=None):
    """Parse and validate a spec; return :class:`OdeSpec` or :class:`FiniteSpec`.

    Parameters
    ----------
    path_or_text : str or os.PathLike
        A file path, or YAML text when it contains a newline.
    source : str, optional
        Name used in error messages (defaults to the path).

    Raises
    ------
    SpecError
        On any mistake, naming the key path, the bad value and what was expected.
    """
    text, data, source = read(path_or_text, source)
    ctx = Ctx(source)
    if data is None:
        ctx.fail("", "the spec is empty; expected a mapping of keys (name, states, ...)")
    if not isinstance(data, dict):
        ctx.fail("", f"the top level of a spec must be a mapping of keys, got {type(data).__name__} {show(data)}")
    if "symctl" in data:
        v = data["symctl"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != SPEC_FORMAT_VERSION:
            ctx.fail(
                "symctl",
                f"unsupported spec format version {show(v)}; this symctl reads version "
                f"{SPEC_FORMAT_VERSION}",
            )
    kind = data.get("kind", "ode")
    if kind not in KINDS:
        ctx.fail("kind", f"unknown kind {show(kind)}; expected one of: " + ", ".join(KINDS))
    objective = parse_objective(ctx, data)
    if kind == "ode":
        return load_ode(ctx, data, text, objective)
    return load_finite(ctx, data, text, objective)
