"""What every part of the spec loader shares: the YAML reader (duplicate keys
are errors), key paths, and :class:`Ctx`, which turns mistakes into
:class:`~symctl.errors.SpecError` naming the key path, the bad value and what
was expected."""

from __future__ import annotations

import keyword
import math
import os

import numpy as np
import yaml

from ..errors import ExpressionError, SpecError
from ..expr import RESERVED, compile_expr, eval_constant

SPEC_FORMAT_VERSION = 1

#: Largest grid (or finite system) symctl accepts: flat cell indices are int32.
MAX_CELLS = 2**31 - 1

#: Hints for keys people commonly use by other names.
KEY_HINTS = {
    "tau": "sampling_time",
    "dt": "sampling_time",
    "period": "sampling_time",
    "defines": "define",
    "definitions": "define",
    "obstacle": "obstacles",
    "growth": "growth_bound",
    "L": "growth_bound",
    "w": "disturbance",
    "z": "measurement_error",
    "noise": "measurement_error",
    "n": "cells",
    "count": "cells",
    "step": "width",
    "min": "lower",
    "max": "upper",
    "num": "points",
    "goal": "objective",
}


def show(value, limit=60):
    """``repr`` of a value, cut to ``limit`` characters."""
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def join(path, key):
    """The key path ``path.key`` (``key`` alone at the top level)."""
    return f"{path}.{key}" if path else str(key)


class Ctx:
    """Carries the source name for errors and reads typed fields."""

    def __init__(self, source):
        self.source = source

    def fail(self, key, message):
        raise SpecError(key, message, self.source)

    # -- generic helpers ----------------------------------------------------
    def mapping(self, value, key, what="a mapping"):
        if not isinstance(value, dict):
            self.fail(key, f"expected {what}, got {show(value)}")
        return value

    def check_keys(self, mapping, path, allowed, required=(), where=None):
        where = where or (f"'{path}'" if path else "spec")
        for k in mapping:
            if k not in allowed:
                hint = ";"
                import difflib  # (only for the message: not at start-up)

                close = difflib.get_close_matches(str(k), [str(a) for a in allowed], n=1, cutoff=0.6)
                if close:
                    hint = f"; did you mean '{close[0]}'?"
                elif str(k) in KEY_HINTS and KEY_HINTS[str(k)] in allowed:
                    hint = f"; did you mean '{KEY_HINTS[str(k)]}'?"
                self.fail(
                    join(path, k),
                    f"unknown key {show(k)} in {where}{hint} expected one of: "
                    + ", ".join(allowed),
                )
        for k in required:
            if k not in mapping:
                self.fail(join(path, k), f"missing required key '{k}' in {where}")

    def number(self, value, key, *, finite=True, positive=False, nonneg=False):
        try:
            v = eval_constant(value, key, self.source)
        except ExpressionError as exc:
            if exc.message.startswith("expected"):
                raise
            raise ExpressionError(
                key, f"expected a number or a constant expression, got {show(value)}: {exc.message}",
                self.source,
            ) from None
        if finite and not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {show(value)} = {v}")
        if positive and not v > 0:
            self.fail(key, f"expected a number > 0, got {show(value)}")
        if nonneg and not v >= 0:
            self.fail(key, f"expected a number >= 0, got {show(value)}")
        return v

    def integer(self, value, key, minimum=None):
        ok = False
        if isinstance(value, bool):
            ok = False
        elif isinstance(value, (int, np.integer)):
            ok = True
        elif isinstance(value, float) and value.is_integer() and abs(value) < 2**62:
            ok = True
        if not ok:
            self.fail(key, f"expected an integer, got {show(value)}")
        v = int(value)
        if minimum is not None and v < minimum:
            self.fail(key, f"expected an integer >= {minimum}, got {show(value)}")
        return v

    def string(self, value, key, what="a string"):
        if not isinstance(value, str):
            self.fail(key, f"expected {what}, got {show(value)}")
        return value

    def identifier(self, value, key, used):
        if not isinstance(value, str) or not value.isidentifier() or keyword.iskeyword(value):
            self.fail(
                key,
                f"expected a name (letters, digits, underscore; not starting with a digit; "
                f"not a Python keyword), got {show(value)}",
            )
        if value in RESERVED:
            self.fail(
                key,
                f"name {value!r} is reserved (a function or constant of the expression "
                "language: " + ", ".join(sorted(RESERVED)) + ")",
            )
        if value in used:
            self.fail(key, f"duplicate name {value!r}; already used by {used[value]}")
        used[value] = key
        return value

    def expr(self, value, names, key):
        if value is None:
            self.fail(key, "expected an expression, got nothing (null)")
        return compile_expr(value, names, key, self.source)

    def per_state(self, raw, key, state_names, what):
        """A mapping state -> number >= 0 (missing states: 0): (d,) float64."""
        out = np.zeros(len(state_names), dtype=np.float64)
        if raw is None:
            return out
        self.mapping(raw, key, f"a mapping state -> {what} >= 0")
        for k, v in raw.items():
            if k not in state_names:
                self.fail(f"{key}.{k}", f"unknown state {show(k)}; states: " + ", ".join(state_names))
            out[state_names.index(k)] = self.number(v, f"{key}.{k}", nonneg=True)
        return out


# -- reading the text -------------------------------------------------------

#: libyaml's parser where PyYAML has it (about 8x faster on a spec), else
#: the pure-Python one; the constructor (safe tags only) is Python either way.
_SafeBase = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SafeBase):
    """A safe loader that rejects duplicate mapping keys."""


def _construct_mapping(loader, node, deep=False):
    loader.flatten_mapping(node)
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"unhashable key {show(key)}", key_node.start_mark
            ) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark,
                f"duplicate key {show(key)}", key_node.start_mark,
            )
        seen[key] = True
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping
)


def read(path_or_text, source):
    """``(text, data, source)`` of a spec file path or YAML text (one that
    contains a newline)."""
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        text = path_or_text
    elif isinstance(path_or_text, (str, os.PathLike)):
        path = os.fspath(path_or_text)
        if source is None:
            source = path
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            raise SpecError("", f"spec file not found: {path!r}", source) from None
        except IsADirectoryError:
            raise SpecError("", f"spec path is a directory, not a file: {path!r}", source) from None
        except UnicodeDecodeError as exc:
            raise SpecError("", f"spec file is not valid UTF-8 text: {exc}", source) from None
        except OSError as exc:
            raise SpecError("", f"cannot read spec file {path!r}: {exc.strerror or exc}", source) from None
    else:
        raise SpecError("", f"expected a spec file path or YAML text, got {show(path_or_text)}", source)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a safe loader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        problem = " ".join(str(problem).split())  # one line
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise SpecError("", f"invalid YAML{where}: {problem}", source) from None
    return text, data, source


def common(ctx, data):
    """``(name, description)`` of a spec."""
    name = ctx.string(data["name"], "name", "a non-empty string")
    if not name.strip():
        ctx.fail("name", "expected a non-empty string")
    desc = data.get("description", "")
    if desc is None:
        desc = ""
    desc = ctx.string(desc, "description")
    return name, desc
