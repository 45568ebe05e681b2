"""Boxes and states as users write them (symctl.userinput): every form of a
box names the same bounds; errors name the option or the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import prop_settings
from symctl.errors import InputError
from symctl.spec import Box
from symctl.userinput import (BoxText, parse_box, parse_state, read_observations, split_inject,
                              to_box, to_boxes, to_state)

NAMES = ["x1", "x2", "speed", "z"]


@st.composite
def boxes(draw):
    """A random box over the first d names: per state unbounded or [lo, hi]
    with numbers that print and parse exactly (repr)."""
    d = draw(st.integers(1, len(NAMES)))
    fin = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
    bounds = []
    for _ in range(d):
        if draw(st.booleans()):
            bounds.append(None)
        else:
            a, b = sorted((draw(fin), draw(fin)))
            bounds.append((a, b))
    return NAMES[:d], bounds


@pytest.mark.property
@prop_settings(200)
@given(boxes())
def test_every_form_of_a_box_names_the_same_bounds(case):
    names, bounds = case
    want = tuple((-math.inf, math.inf) if b is None else (float(b[0]), float(b[1])) for b in bounds)
    named = ",".join(f"{n}={b[0]!r}:{b[1]!r}" for n, b in zip(names, bounds) if b is not None)
    positional = ",".join("R" if b is None else f"{b[0]!r}:{b[1]!r}" for b in bounds)
    mapping = {n: (list(b) if b is not None else "R") for n, b in zip(names, bounds)}
    pairs = [b if b is not None else (None, None) for b in bounds]
    forms = [positional, mapping, pairs, BoxText(positional), Box(bounds=want)]
    if named:
        forms.append(named)
    for f in forms:
        assert to_box(f, names).bounds == want, f
        assert to_boxes(f, names) == (Box(bounds=want),)
    assert parse_box(positional, names).bounds == want
    # several boxes
    assert to_boxes([positional, mapping], names) == (Box(bounds=want),) * 2


def test_box_errors_name_the_option_or_the_argument():
    with pytest.raises(InputError, match=r"^--box 'q=1:2': unknown state 'q'"):
        parse_box("q=1:2", NAMES)
    with pytest.raises(InputError, match=r"^box 'q=1:2': unknown state 'q'"):
        to_box("q=1:2", NAMES)
    with pytest.raises(InputError, match=r"^--box x1: empty interval"):
        to_box(BoxText("x1=2:1"), NAMES)
    with pytest.raises(InputError, match="mix of NAME=LO:HI and positional"):
        to_box("x1=1:2,R,R,R", NAMES)
    with pytest.raises(InputError, match="has 2 intervals, the controller has 4"):
        to_box([(0, 1), (0, 1)], NAMES)
    with pytest.raises(InputError, match="empty interval"):
        to_box([(1, 0), (0, 1), (0, 1), (0, 1)], NAMES)
    with pytest.raises(InputError, match="unknown state 'w'"):
        to_box({"w": [0, 1]}, NAMES)
    with pytest.raises(InputError, match="expected a string"):
        to_box(3.5, NAMES)
    with pytest.raises(InputError, match=r"^--inject '5x': expected STEP:BOX"):
        split_inject("5x")
    assert split_inject("12:x1=0:1") == (12, "x1=0:1")


def test_states():
    assert parse_state("1, 2 3,4", NAMES).tolist() == [1, 2, 3, 4]
    assert to_state([1, 2, 3, 4], NAMES).dtype == np.float64
    with pytest.raises(InputError, match=r"^--from '1,2' has 2 coordinates"):
        parse_state("1,2", NAMES)
    with pytest.raises(InputError, match=r"^x has shape \(2,\)"):
        to_state([1, 2], NAMES)
    with pytest.raises(InputError, match="finite"):
        to_state([1, 2, np.nan, 4], NAMES)
    with pytest.raises(InputError, match="finite"):
        parse_state("1,2,inf,4", NAMES)


def test_observations_with_gaps():
    t, obs = read_observations("t,x1,x2,speed,z\n0,1,2,3,4\n0.5,,,,\n1,1,nan,3,4\n", NAMES, "o")
    assert t.tolist() == [0, 0.5, 1]
    assert obs.shape == (3, 4) and np.isnan(obs[1]).all() and np.isnan(obs[2, 1])
    assert read_observations("z,speed,x2,x1\n4,3,2,1\n", NAMES, "o")[1].tolist() == [[1, 2, 3, 4]]
    with pytest.raises(InputError, match="o: missing column"):
        read_observations("t,x1\n0,1\n", NAMES, "o")
    with pytest.raises(InputError, match="line 2, column x2"):
        read_observations("x1,x2,speed,z\n1,a,3,4\n", NAMES, "o")
    # the CSV of simulate --runs: one run is one agent's observations
    runs = "run,t,x1,x2,speed,z\n0,0,1,2,3,4\n0,1,1,2,3,5\n3,0,5,6,7,8\n"
    with pytest.raises(InputError, match=r"2 runs .*awk -F, 'NR == 1 \|\| \$1 == 0'"):
        read_observations(runs, NAMES, "o")
    one = "\n".join(runs.splitlines()[:3]) + "\n"
    assert read_observations(one, NAMES, "o")[1].tolist() == [[1, 2, 3, 4], [1, 2, 3, 5]]
