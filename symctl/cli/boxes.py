"""Parsing boxes given on the command line (``--box``) or in a YAML file."""

from __future__ import annotations

import math

import yaml

from ..errors import InputError, SpecError
from ..expr import eval_constant
from ..spec import Box, parse_boxes

_UNBOUNDED = {"R", "r", "*", "all", ":"}

BOX_HELP = ("A box in state coordinates: NAME=LO:HI items separated by commas "
            "(unnamed states are unbounded, e.g. 'x1=20:40,x2=0:4'), or one LO:HI "
            "per state in order, 'R' for unbounded (e.g. '20:40,0:4,R,0:18'). "
            "Repeat for several boxes.")


def _number(text, what):
    try:
        return eval_constant(text.strip(), what)
    except SpecError:
        raise InputError(f"{what}: {text.strip()!r} is not a number") from None


def parse_box(text, state_names):
    """``Box`` from ``'x1=20:40,x2=0:4'`` or ``'20:40,0:4,R,0:18'``."""
    items = [t for t in text.split(",")]
    if not text.strip() or any(not t.strip() for t in items):
        raise InputError(f"--box {text!r}: empty item; expected NAME=LO:HI,... or LO:HI,...")
    named = ["=" in t for t in items]
    if any(named) and not all(named):
        raise InputError(f"--box {text!r}: mix of NAME=LO:HI and positional items")
    bounds = [(-math.inf, math.inf)] * len(state_names)
    if all(named):
        seen = set()
        for t in items:
            name, _, rng = t.partition("=")
            name = name.strip()
            if name not in state_names:
                raise InputError(f"--box {text!r}: unknown state {name!r}; states: "
                                 + ", ".join(state_names))
            if name in seen:
                raise InputError(f"--box {text!r}: state {name!r} given twice")
            seen.add(name)
            bounds[state_names.index(name)] = _interval(rng, f"--box {name}")
    else:
        if len(items) != len(state_names):
            raise InputError(f"--box {text!r} has {len(items)} intervals, the controller has "
                             f"{len(state_names)} states ({', '.join(state_names)})")
        bounds = [_interval(t, f"--box {n}") for t, n in zip(items, state_names)]
    return Box(bounds=tuple(bounds))


def _interval(text, what):
    t = text.strip()
    if t in _UNBOUNDED:
        return (-math.inf, math.inf)
    lo, sep, hi = t.partition(":")
    if not sep:
        raise InputError(f"{what}: {t!r} is not an interval LO:HI (or R for unbounded)")
    a, b = _number(lo, what), _number(hi, what)
    if a > b:
        raise InputError(f"{what}: empty interval {t!r} (lower bound {a:g} > upper bound {b:g})")
    return (a, b)


def read_yaml(path):
    """A YAML file's content; InputError (one line) when unreadable or invalid."""
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except OSError as e:
        raise InputError(f"{path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML ({' '.join(str(e).split())})") from None


def load_box_file(path, state_names):
    """Boxes from a YAML file: a list of mappings ``state: [lo, hi]`` (as in
    a spec's ``obstacles``), or a mapping with key ``boxes``."""
    raw = read_yaml(path)
    if isinstance(raw, dict) and set(raw) == {"boxes"}:
        raw = raw["boxes"]
    try:
        return parse_boxes(raw, state_names, key="boxes", source=path)
    except SpecError as e:
        raise InputError(str(e)) from None
