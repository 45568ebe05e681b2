"""Values as users write them, shared by the command line and the Python API:
boxes (``'x1=20:40,x2=0:4'``, ``'20:40,0:4,R,0:18'``, a mapping ``state ->
[lo, hi]`` as in a spec, or one ``(lo, hi)`` per state), states
(``'0.6,0.6,0'``), obstacle injections (``'3:x1=20:40'``) and observation
tables (CSV with a header naming the states).

Every mistake raises :class:`~symctl.errors.InputError` with a one-line
message that names the option (``--box``, ``--from``, ...) or, from the API,
the argument (``box``, ``x0``, ...).  Nothing here imports numba or h5py.
"""

from __future__ import annotations

import csv
import io
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import yaml

from .errors import InputError, SpecError
from .expr import eval_constant
from .spec import Box, parse_boxes

_UNBOUNDED = {"R", "r", "*", "all", ":"}


def _number(text, what):
    try:
        return eval_constant(text.strip(), what)
    except SpecError:
        raise InputError(f"{what}: {text.strip()!r} is not a number") from None


def parse_box(text, state_names, option="--box"):
    """A :class:`~symctl.spec.Box` from ``'x1=20:40,x2=0:4'`` (named: states
    not named are unbounded) or ``'20:40,0:4,R,0:18'`` (one ``LO:HI`` per
    state, ``R`` for unbounded).

    Parameters
    ----------
    text : str
    state_names : sequence of str
    option : str
        How error messages name the value (``--box`` on the command line).
    """
    items = [t for t in text.split(",")]
    if not text.strip() or any(not t.strip() for t in items):
        raise InputError(f"{option} {text!r}: empty item; expected NAME=LO:HI,... or LO:HI,...")
    named = ["=" in t for t in items]
    if any(named) and not all(named):
        raise InputError(f"{option} {text!r}: mix of NAME=LO:HI and positional items")
    bounds = [(-math.inf, math.inf)] * len(state_names)
    if all(named):
        seen = set()
        for t in items:
            name, _, rng = t.partition("=")
            name = name.strip()
            if name not in state_names:
                raise InputError(f"{option} {text!r}: unknown state {name!r}; states: "
                                 + ", ".join(state_names))
            if name in seen:
                raise InputError(f"{option} {text!r}: state {name!r} given twice")
            seen.add(name)
            bounds[list(state_names).index(name)] = _interval(rng, f"{option} {name}")
    else:
        if len(items) != len(state_names):
            raise InputError(f"{option} {text!r} has {len(items)} intervals, the controller has "
                             f"{len(state_names)} states ({', '.join(state_names)})")
        bounds = [_interval(t, f"{option} {n}") for t, n in zip(items, state_names)]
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


@dataclass(frozen=True)
class BoxText:
    """A box as typed on the command line (:func:`parse_box`), with the
    option that error messages name."""

    text: str
    option: str = "--box"


def _is_pair(v):
    return (not isinstance(v, (str, bytes, Mapping)) and hasattr(v, "__len__") and len(v) == 2
            and all(x is None or isinstance(x, numbers.Real) for x in v))


def _listify(v):
    """A mapping's values as the spec reader wants them (lists, not tuples or arrays)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return list(v)
    return v


def to_box(obj, state_names, what="box"):
    """One box from any of the API's forms.

    Parameters
    ----------
    obj : Box, str, mapping or sequence of (lo, hi)
        A :class:`~symctl.spec.Box`; a string as ``--box`` takes it; a
        mapping ``state -> [lo, hi]`` or ``'R'`` as a spec's ``obstacles``
        (states not named are unbounded); or one ``(lo, hi)`` per state
        (``None`` or an infinite bound: unbounded on that side).
    state_names : sequence of str
    what : str
        How error messages name the value.
    """
    names = list(state_names)
    if isinstance(obj, BoxText):
        return parse_box(obj.text, names, obj.option)
    if isinstance(obj, Box):
        if len(obj.bounds) != len(names):
            raise InputError(f"{what} has {len(obj.bounds)} dimensions, the controller has "
                             f"{len(names)} states ({', '.join(names)})")
        return obj
    if isinstance(obj, str):
        return parse_box(obj, names, what)
    if isinstance(obj, Mapping):
        try:
            (box,) = parse_boxes({k: _listify(v) for k, v in obj.items()}, names, key=what)
        except SpecError as e:
            raise InputError(str(e)) from None
        return box
    if hasattr(obj, "__len__") and all(_is_pair(v) for v in obj):
        if len(obj) != len(names):
            raise InputError(f"{what} has {len(obj)} intervals, the controller has {len(names)} "
                             f"states ({', '.join(names)})")
        bounds = []
        for n, (lo, hi) in zip(names, obj):
            lo = -math.inf if lo is None else float(lo)
            hi = math.inf if hi is None else float(hi)
            if not lo <= hi:
                raise InputError(f"{what} {n}: empty interval ({lo:g} > {hi:g})")
            bounds.append((lo, hi))
        return Box(bounds=tuple(bounds))
    raise InputError(f"{what}: expected a string such as 'x1=3:3.4,x2=3:3.4', a mapping "
                     f"state -> [lo, hi], or one (lo, hi) per state; got {obj!r}")


def to_boxes(obj, state_names, what="boxes"):
    """A tuple of boxes from one box (any form of :func:`to_box`) or a
    sequence of them."""
    if obj is None:
        return ()
    if isinstance(obj, (Box, BoxText, str, Mapping)) or (
            hasattr(obj, "__len__") and len(obj) and all(_is_pair(v) for v in obj)):
        return (to_box(obj, state_names, what),)
    try:
        items = list(obj)
    except TypeError:
        raise InputError(f"{what}: expected a box or a list of boxes, got {obj!r}") from None
    return tuple(to_box(b, state_names, f"{what}[{i}]" if len(items) > 1 else what)
                 for i, b in enumerate(items))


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
        return parse_boxes(raw, state_names, key="boxes", source=str(path))
    except SpecError as e:
        raise InputError(str(e)) from None


def parse_state(text, names, option="--from"):
    """A state from ``'x1,x2,...'`` (commas or spaces): (d,) float64."""
    parts = [p for p in text.replace(",", " ").split()]
    if len(parts) != len(names):
        raise InputError(f"{option} {text!r} has {len(parts)} coordinates, the controller has "
                         f"{len(names)} ({', '.join(names)})")
    try:
        x = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{option} {text!r}: coordinates must be numbers") from None
    if not all(math.isfinite(v) for v in x):
        raise InputError(f"{option} {text!r}: coordinates must be finite")
    return np.array(x)


def to_state(obj, names, what="x"):
    """A state from a string (:func:`parse_state`) or an array_like (d,):
    (d,) float64."""
    if isinstance(obj, str):
        return parse_state(obj, names, what)
    try:
        x = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected {len(names)} numbers ({', '.join(names)}), got "
                         f"{obj!r}") from None
    if x.shape != (len(names),):
        raise InputError(f"{what} has shape {x.shape}, the controller has {len(names)} states "
                         f"({', '.join(names)})")
    if not np.all(np.isfinite(x)):
        raise InputError(f"{what}: coordinates must be finite, got {x.tolist()}")
    return x


def split_inject(text, option="--inject"):
    """``'STEP:BOX'`` -> (step, box text)."""
    step, sep, box = text.partition(":")
    if not sep or not step.strip().isdigit():
        raise InputError(f"{option} {text!r}: expected STEP:BOX, e.g. 120:x1=20:40,x2=0:4")
    return int(step), box


def one_run(values, column, source, what, why):
    """Refuse the CSV of ``symctl simulate --runs N`` with several runs (the
    values of its ``run`` column, at 0-based ``column``) where one
    trajectory is meant; the message shows a filter that keeps the first."""
    runs = sorted({v.strip() for v in values}, key=lambda v: (len(v), v))
    if len(runs) > 1:
        raise InputError(
            f"{source}: {len(runs)} runs in {what} (column run: "
            f"{', '.join(runs[:3])}{', ...' if len(runs) > 3 else ''}): {why}; keep one, "
            f"e.g. awk -F, 'NR == 1 || ${column + 1} == {runs[0]}'")


def read_observations(text, names, source):
    """Rows of a CSV with a header naming the state columns (and optionally
    ``t``); empty fields or NaN are gaps.

    Returns
    -------
    (times, observations) : (ndarray (T,) float64 or None, ndarray (T, d) float64)
    """
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{source}: no observations (empty input)")
    head = [h.strip() for h in rows[0]]
    missing = [n for n in names if n not in head]
    if missing:
        raise InputError(f"{source}: missing column(s) {', '.join(missing)}; the header is "
                         f"{','.join(head)!r}, expected t,{','.join(names)}")
    idx = [head.index(n) for n in names]
    ti = head.index("t") if "t" in head else None
    if "run" in head and "run" not in names:
        ri = head.index("run")
        one_run([r[ri] for r in rows[1:] if ri < len(r)], ri, source,
                "the observations", "one agent's trajectory is one run")
    obs, times = [], []
    for k, r in enumerate(rows[1:], start=2):
        vals = []
        for n, j in zip(names, idx):
            cell = r[j].strip() if j < len(r) else ""
            if cell == "" or cell.lower() == "nan":
                vals.append(math.nan)
                continue
            try:
                vals.append(float(cell))
            except ValueError:
                raise InputError(f"{source}: line {k}, column {n}: {cell!r} is not a "
                                 "number") from None
        obs.append(vals)
        if ti is not None:
            cell = r[ti].strip() if ti < len(r) else ""
            try:
                times.append(float(cell) if cell else math.nan)
            except ValueError:
                raise InputError(f"{source}: line {k}, column t: {cell!r} is not a "
                                 "number") from None
    if not obs:
        raise InputError(f"{source}: no observations (only a header)")
    return (np.array(times) if ti is not None else None), np.array(obs, dtype=np.float64)


def read_text(path):
    """A text file's content; InputError (one line) when unreadable."""
    try:
        with open(path) as f:
            return f.read()
    except OSError as e:
        raise InputError(f"{path}: {e.strerror or e}") from None
