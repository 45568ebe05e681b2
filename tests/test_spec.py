"""Tests of the spec loader (symctl.spec.load_spec)."""

import math

import numpy as np
import pytest

from symctl.errors import ExpressionError, SpecError
from symctl.spec import Box, FiniteSpec, OdeSpec, load_spec

VEHICLE = """\
symctl: 1
name: vehicle3d
description: SCOTS vehicle
kind: ode
states:
  - {name: x1, lower: 0, upper: 10, width: 0.2}
  - {name: x2, lower: 0, upper: 10, width: 0.2}
  - {name: x3, lower: -3.5, upper: 3.5, width: 0.2}
inputs:
  - {name: u1, lower: -1, upper: 1, points: 7}
  - {name: u2, lower: -1, upper: 1, points: 7}
sampling_time: 0.3
integration: {substeps: 5}
define:
  alpha: atan(tan(u2)/2)
dynamics:
  x1: u1*cos(alpha + x3)/cos(alpha)
  x2: u1*sin(alpha + x3)/cos(alpha)
  x3: u1*tan(u2)
disturbance: {x3: 0.01}
growth_bound:
  x1: {x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}
  x2: {x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}
target:
  - {x1: [9, 9.5], x2: [0, 0.5]}
obstacles:
  - {x1: [1, 1.2], x2: [0, 9]}
  - {x1: [2.2, 2.4], x2: [1, 10], x3: R}
"""

FINITE = """\
symctl: 1
name: fig3
kind: finite
states: 5
inputs: [a, b]
transitions:
  0: {a: [1, 2], b: [4, 3, 3]}
  1: {a: [0]}
  2: {b: 2}
targets: [4]
obstacles: [3]
cost: {0: {b: 2.5}}
"""


def test_vehicle_loads():
    s = load_spec(VEHICLE, source="vehicle.yaml")
    assert isinstance(s, OdeSpec) and s.kind == "ode"
    assert s.name == "vehicle3d" and s.description == "SCOTS vehicle"
    assert s.source == "vehicle.yaml" and s.text == VEHICLE
    assert s.state_names == ["x1", "x2", "x3"] and s.input_names == ["u1", "u2"]
    assert [d.count for d in s.states] == [50, 50, 35]
    assert s.states[0].width == pytest.approx(0.2)
    assert not any(d.periodic for d in s.states)
    assert s.inputs[0].values == pytest.approx(tuple(np.linspace(-1, 1, 7)))
    assert s.inputs[0].values[0] == -1.0 and s.inputs[0].values[-1] == 1.0
    assert s.tau == 0.3 and s.substeps == 5
    assert s.disturbance.shape == (3,) and s.disturbance.dtype == np.float64
    assert list(s.disturbance) == [0, 0, 0.01]
    assert s.f_deps == frozenset({2})
    assert s.cost_deps == frozenset() and s.cost_constant == 1.0
    assert s.targets == (Box(((9, 9.5), (0, 0.5), (-math.inf, math.inf))),)
    assert s.obstacles[1].bounds[2] == (-math.inf, math.inf)

    x = np.array([[1.0, 2.0], [3.0, 4.0], [0.3, -0.7]])
    u = np.array([[0.5, -1.0], [0.2, 0.9]])
    fx = s.f(x, u)
    assert fx.shape == (3, 2) and fx.dtype == np.float64
    alpha = np.arctan(np.tan(u[1]) / 2)
    np.testing.assert_allclose(fx[0], u[0] * np.cos(alpha + x[2]) / np.cos(alpha))
    np.testing.assert_allclose(fx[1], u[0] * np.sin(alpha + x[2]) / np.cos(alpha))
    np.testing.assert_allclose(fx[2], u[0] * np.tan(u[1]))

    L = s.growth_bound(u)
    assert L.shape == (2, 3, 3) and L.dtype == np.float64
    expect = np.abs(u[0]) * np.sqrt(np.tan(u[1]) ** 2 / 4 + 1)
    np.testing.assert_allclose(L[:, 0, 2], expect)
    np.testing.assert_allclose(L[:, 1, 2], expect)
    assert np.count_nonzero(L) == 4

    c = s.cost(x, u)
    assert c.shape == (2,) and np.all(c == 1.0)


def test_ode_defaults_periodic_values_cost(tmp_path):
    text = """\
name: pend
states:
  - {name: th, lower: -pi, upper: pi, cells: 24, periodic: true}
  - {name: w, lower: -1e-0, upper: 1, width: "1e-1"}
inputs:
  - {name: u, values: [-1, 0, "0.5"]}
sampling_time: "1e-3"
define:
  a: u*2
  b: a + w
dynamics:
  th: w
  w: 3
growth_bound:
  th: {w: 1}
target: {th: [-0.1, 0.1], w: all}
cost: 1 + b**2
"""
    p = tmp_path / "pend.yaml"
    p.write_text(text)
    s = load_spec(p)
    assert s.source == str(p)
    assert s.states[0].periodic and s.states[0].count == 24
    assert s.states[0].lower == -math.pi and s.states[1].count == 20
    assert s.inputs[0].values == (-1.0, 0.0, 0.5)
    assert s.tau == 0.001 and s.substeps == 10
    assert s.f_deps == frozenset({1})
    assert s.cost_deps == frozenset({1}) and s.cost_constant is None
    assert s.obstacles == ()
    assert s.targets[0].bounds[1] == (-math.inf, math.inf)
    x = np.array([[0.0, 1.0], [0.5, -0.5]])
    u = np.array([[0.5, -1.0]])
    np.testing.assert_allclose(s.f(x, u), [[0.5, -0.5], [3, 3]])
    np.testing.assert_allclose(s.cost(x, u), 1 + (u[0] * 2 + x[1]) ** 2)


def test_finite_loads():
    s = load_spec(FINITE)
    assert isinstance(s, FiniteSpec) and s.kind == "finite"
    assert s.state_names == ("0", "1", "2", "3", "4") and s.input_names == ("a", "b")
    assert s.n_states == 5 and s.n_inputs == 2
    assert s.succ_ptr.dtype == np.int64 and s.succ.dtype == np.int32
    assert list(s.succ_ptr) == [0, 2, 4, 5, 5, 5, 6, 6, 6, 6, 6]
    assert list(s.succ) == [1, 2, 3, 4, 0, 2]
    assert s.cost.dtype == np.float64 and list(s.cost) == [1, 2.5] + [1] * 8
    assert list(s.targets) == [False, False, False, False, True]
    assert list(s.obstacles) == [False, False, False, True, False]


def test_finite_named_states():
    s = load_spec("""\
name: named
kind: finite
states: [start, mid, goal]
inputs: 1
transitions:
  start: {0: [mid]}
  mid: {0: [goal, 2]}
targets: [goal]
cost: 2
""")
    assert s.state_names == ("start", "mid", "goal")
    assert list(s.succ_ptr) == [0, 1, 2, 2] and list(s.succ) == [1, 2]
    assert np.all(s.cost == 2)


def test_file_not_found(tmp_path):
    with pytest.raises(SpecError, match="not found"):
        load_spec(tmp_path / "nope.yaml")


def test_unknown_key_suggests():
    with pytest.raises(SpecError) as ei:
        load_spec(VEHICLE.replace("dynamics:", "dynamic:"))
    assert ei.value.key == "dynamic"
    assert "did you mean 'dynamics'" in ei.value.message


def test_yaml_error_has_line():
    with pytest.raises(SpecError) as ei:
        load_spec("name: x\nstates: [1, 2\n")
    assert "line" in ei.value.message and "column" in ei.value.message


def sub(old, new, base=VEHICLE):
    assert old in base, old
    return base.replace(old, new, 1)


BROKEN = [
    # (yaml text, expected key)
    (sub("name: vehicle3d", "name: vehicle3d\nfoo: 1"), "foo"),
    (sub("description: SCOTS vehicle", "dynamic: 1"), "dynamic"),
    (VEHICLE.split("dynamics:")[0] + "growth_bound: {}\ntarget: [{x1: [1, 2]}]\n", "dynamics"),
    (sub("  x3: u1*tan(u2)\n", ""), "dynamics.x3"),
    (sub("  x3: u1*tan(u2)\n", "  x3: u1*tan(u2)\n  x4: 0\n"), "dynamics.x4"),
    (sub("upper: 10, width: 0.2}", "upper: 10, width: 0.3}"), "states[0].width"),
    (sub("upper: 10, width: 0.2}", "upper: 10, width: -0.2}"), "states[0].width"),
    (sub("lower: 0, upper: 10, width: 0.2}", "lower: 10, upper: 10, width: 0.2}"), "states[0].upper"),
    (sub("upper: 10, width: 0.2}", "upper: 10, width: 0.2, cells: 50}"), "states[0]"),
    (sub("  x3: u1*tan(u2)", "  x3: u1*tan(u3)"), "dynamics.x3"),
    (sub("  x3: u1*tan(u2)", "  x3: u1*__import__('os')"), "dynamics.x3"),
    (sub("{x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}", "{x3: abs(u1)*x3}"), "growth_bound.x1.x3"),
    (sub("alpha: atan(tan(u2)/2)", "alpha: atan(tan(u2)/2)\n  beta: x2*u1")
     .replace("{x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}", "{x3: beta}", 1), "growth_bound.x1.x3"),
    (sub("{x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}", "{x3: u1}"), "growth_bound.x1.x3"),
    (sub("sampling_time: 0.3", "sampling_time: 0"), "sampling_time"),
    (sub("sampling_time: 0.3", "sampling_time: fast"), "sampling_time"),
    (sub("{x1: [9, 9.5], x2: [0, 0.5]}", "{x1: [9.5, 9], x2: [0, 0.5]}"), "target[0].x1"),
    (sub("{x1: [9, 9.5], x2: [0, 0.5]}", "{x1: [9, 9.5], x9: [0, 0.5]}"), "target[0].x9"),
    (sub("{x1: [9, 9.5], x2: [0, 0.5]}", "{x1: [9, 9.5, 10]}"), "target[0].x1"),
    (sub("{x1: [1, 1.2], x2: [0, 9]}", "{x1: [1, 1.2], x2: [0, oops]}"), "obstacles[0].x2"),
    (sub("{name: x2, lower: 0", "{name: x1, lower: 0"), "states[1].name"),
    (sub("{name: u2, lower: -1, upper: 1, points: 7}", "{name: u2, values: []}"), "inputs[1].values"),
    (sub("{name: u2, lower: -1, upper: 1, points: 7}", "{name: u2}"), "inputs[1].lower"),
    (sub("{name: u2, lower: -1, upper: 1, points: 7}", "{name: x1, values: [1]}"), "inputs[1].name"),
    (sub("{name: u2, lower: -1, upper: 1, points: 7}", "{name: sin, values: [1]}"), "inputs[1].name"),
    (sub("{substeps: 5}", "{substeps: 0}"), "integration.substeps"),
    (sub("{substeps: 5}", "{substeps: 5, order: 4}"), "integration.order"),
    (VEHICLE + "cost: -1\n", "cost"),
    (VEHICLE + "cost: 0\n", "cost"),
    (VEHICLE + "cost: 1/0\n", "cost"),
    (sub("disturbance: {x3: 0.01}", "disturbance: {x3: -0.01}"), "disturbance.x3"),
    (sub("lower: -3.5", "lower: true"), "states[2].lower"),
    (sub("symctl: 1", "symctl: 2"), "symctl"),
    (sub("kind: ode", "kind: hybrid"), "kind"),
    (sub("upper: 10, width: 0.2}", "upper: 10, cells: 2.5}"), "states[0].cells"),
    (sub("alpha: atan(tan(u2)/2)", "alpha: atan(tan(u2)/gamma)\n  gamma: 2"), "define.alpha"),
    (sub("  x3: u1*tan(u2)", "  x3: u1.real"), "dynamics.x3"),
    (sub("{name: x3, lower: -3.5, upper: 3.5, width: 0.2}",
         "{name: x3, lower: -3.5, upper: 3.5, width: 0.2, periodic: 1}"), "states[2].periodic"),
    (sub("sampling_time: 0.3\n", ""), "sampling_time"),
    (sub("name: vehicle3d\n", ""), "name"),
    ("name: x\nstates: [1, 2\n", ""),
    ("- name: x\n- states: []\n", ""),
    ("name: x\nname: y\n", ""),
    (FINITE.replace("1: {a: [0]}", "1: {a: [7]}"), "transitions.1.a[0]"),
    (FINITE.replace("1: {a: [0]}", "1: {c: [0]}"), "transitions.1.c"),
    (FINITE.replace("1: {a: [0]}", "1: {a: []}"), "transitions.1.a"),
    (FINITE.replace("1: {a: [0]}", "9: {a: [0]}"), "transitions.9"),
    (FINITE.replace("targets: [4]", "targets: [4, 5]"), "targets[1]"),
    (FINITE.replace("targets: [4]", "targets: []"), "targets"),
    (FINITE.replace("obstacles: [3]", "obstacles: [x]"), "obstacles[0]"),
    (FINITE.replace("cost: {0: {b: 2.5}}", "cost: {0: {b: 0}}"), "cost.0.b"),
    (FINITE.replace("states: 5", "states: 0"), "states"),
    (FINITE.replace("states: 5", "states: [a, b, a]"), "states[2]"),
    (FINITE.replace("transitions:", "transition:"), "transition"),
]


@pytest.mark.parametrize("text,key", BROKEN, ids=[f"{i}-{k or 'top'}" for i, (_, k) in enumerate(BROKEN)])
def test_broken_specs(text, key):
    with pytest.raises(SpecError) as ei:
        load_spec(text, source="bad.yaml")
    err = ei.value
    assert err.key == key, (err.key, err.message)
    assert err.message and err.source == "bad.yaml"
    assert "bad.yaml" in str(err)


def test_error_messages_are_informative():
    with pytest.raises(ExpressionError) as ei:
        load_spec(sub("  x3: u1*tan(u2)", "  x3: u1*tan(u3)"))
    assert "'u3'" in ei.value.message and "u1" in ei.value.message
    with pytest.raises(SpecError) as ei:
        load_spec(sub("upper: 10, width: 0.2}", "upper: 10, width: 0.3}"))
    assert "cells: 33" in ei.value.message
    with pytest.raises(SpecError) as ei:
        load_spec(sub("{x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}", "{x3: abs(u1)*x3}"))
    assert "inputs only" in ei.value.message
    with pytest.raises(SpecError) as ei:
        load_spec(sub("{x3: abs(u1)*sqrt(tan(u2)**2/4 + 1)}", "{x3: u1}"))
    assert "negative" in ei.value.message and "u1=-1" in ei.value.message


def test_single_target_mapping_and_target_alias():
    s = load_spec(sub("target:\n  - {x1: [9, 9.5], x2: [0, 0.5]}", "targets: {x1: [9, 9.5]}"))
    assert len(s.targets) == 1 and s.targets[0].bounds[0] == (9, 9.5)
    with pytest.raises(SpecError) as ei:
        load_spec(sub("target:\n  - {x1: [9, 9.5], x2: [0, 0.5]}", "targets: {x1: [9, 9.5]}\ntarget: []"))
    assert ei.value.key == "targets"


def test_constant_dynamics_broadcast():
    s = load_spec(sub("  x3: u1*tan(u2)", "  x3: 2*pi"))
    x = np.zeros((3, 4))
    u = np.zeros((2, 4))
    np.testing.assert_allclose(s.f(x, u)[2], np.full(4, 2 * math.pi))
    assert s.f_deps == frozenset({2})


def _doc_examples():
    import pathlib
    import re

    doc = pathlib.Path(__file__).resolve().parent.parent / "docs" / "spec-format.md"
    blocks = re.findall(r"```yaml\n(.*?)```", doc.read_text(), re.S)
    return [b for b in blocks if b.startswith("symctl: 1")]


@pytest.mark.parametrize("text", _doc_examples())
def test_doc_examples_load(text):
    s = load_spec(text)
    assert s.name


def test_doc_vehicle_example_matches():
    (veh,) = [b for b in _doc_examples() if "vehicle3d" in b]
    s = load_spec(veh)
    assert [d.count for d in s.states] == [50, 50, 35]
    assert s.substeps == 10 and s.tau == 0.3 and s.f_deps == frozenset({2})
    (fig3,) = [b for b in _doc_examples() if "fig3" in b]
    f = load_spec(fig3)
    assert f.n_states == 6 and f.succ_ptr[2 * 2 + 1] == f.succ_ptr[2 * 2 + 2]  # (2, b) unavailable


def test_objective_defaults_to_reach_avoid():
    assert load_spec(VEHICLE).objective == "reach-avoid"
    assert load_spec(FINITE).objective == "reach-avoid"
    assert load_spec(VEHICLE.replace("kind: ode\n", "kind: ode\nobjective: reach-avoid\n")).objective \
        == "reach-avoid"


@pytest.mark.parametrize("value", ["safety-game", "reach", "3", "[reach-avoid]"])
def test_unknown_objective_names_the_allowed_values(value):
    for text in (VEHICLE.replace("kind: ode\n", f"kind: ode\nobjective: {value}\n"),
                 FINITE.replace("kind: finite\n", f"kind: finite\nobjective: {value}\n")):
        with pytest.raises(SpecError) as ei:
            load_spec(text, source="s.yaml")
        assert ei.value.key == "objective"
        assert "expected one of: reach-avoid" in str(ei.value)


def test_safety_objective_reads_safe_sets():
    text = VEHICLE.replace("kind: ode\n", "kind: ode\nobjective: safety\n")
    text = text.replace("target:", "safe:")
    s = load_spec(text)
    # the safe set is the text's one entry {x1: [9, 9.5], x2: [0, 0.5]} (the
    # former target); x3, not given, is the whole line
    assert s.objective == "safety" and s.targets == ()
    assert s.safe == (Box(((9, 9.5), (0, 0.5), (-math.inf, math.inf))),)
    fin = FINITE.replace("kind: finite\n", "kind: finite\nobjective: safety\n")
    fin = fin.replace("targets:", "safe:").replace("cost: {0: {b: 2.5}}\n", "")
    f = load_spec(fin)
    # safe: [4] of the 5 states
    assert f.objective == "safety" and not f.targets.any()
    assert f.safe.tolist() == [False, False, False, False, True]


@pytest.mark.parametrize("objective, key, needle", [
    ("safety", "target", "no target"), ("safety", "cost", "no running cost"),
    ("reach-avoid", "safe", "objective: safety"),
])
def test_keys_of_another_objective_are_explained(objective, key, needle):
    text = VEHICLE.replace("kind: ode\n", f"kind: ode\nobjective: {objective}\n")
    if objective == "safety":
        text = text.replace("target:", "safe:")
        text += {"target": "target: [{x1: [0, 1]}]\n", "cost": "cost: 1\n"}[key]
    else:
        text += "safe: [{x1: [0, 1]}]\n"
    with pytest.raises(SpecError) as ei:
        load_spec(text)
    assert ei.value.key == key and needle in str(ei.value)


#: definitions that read inputs only, states only, both, and chains of them
_AT_INPUTS = """\
symctl: 1
name: at-inputs
kind: ode
states:
  - {name: x1, lower: -2, upper: 2, cells: 4}
  - {name: x2, lower: -2, upper: 2, cells: 4}
inputs:
  - {name: u1, values: [-1, 0.5, 1]}
  - {name: u2, values: [-0.4, 0, 0.4]}
sampling_time: 0.1
define:
  a: atan(tan(u2) / 2)
  b: 1 / cos(a) + u1**2
  s: x1 * b - sin(x2)
  c: s * a + exp(-x2**2)
  k: 3 - 2
dynamics:
  x1: c * cos(a + x2) * b
  x2: u1 * tan(u2) + k * x1 - s
growth_bound: auto
target:
  - {x1: [1, 2], x2: [1, 2]}
"""


@pytest.mark.parametrize("text", [_AT_INPUTS, VEHICLE], ids=["defines", "vehicle3d"])
def test_f_at_inputs_equals_f_bit_for_bit(text):
    """``f.at_inputs(u)(x) == f(x, u)`` bit for bit (the integrator of
    ``simulate`` evaluates the input-only definitions once per period), on
    random states and inputs, with nan/inf where a definition overflows,
    and for inputs broadcast over the states."""
    spec = load_spec(text)
    rng = np.random.default_rng(7)
    d, m = len(spec.states), len(spec.inputs)
    for M in (1, 5, 200):
        x = rng.uniform(-40, 40, size=(d, M))
        u = rng.uniform(-1.6, 1.6, size=(m, M))  # tan near pi/2: huge values, inf after exp
        with np.errstate(all="ignore"):
            got = spec.f.at_inputs(u)(x)
        ref = spec.f(x, u)
        assert got.shape == ref.shape == (d, M)
        assert np.array_equal(got, ref, equal_nan=True)
        # one input column for all states
        with np.errstate(all="ignore"):
            got1 = spec.f.at_inputs(u[:, :1])(x)
        assert np.array_equal(got1, spec.f(x, u[:, :1]), equal_nan=True)
