"""Smoke runs of the real ``symctl`` command line (the installed console script).

Every test here starts ``symctl`` as a subprocess, exactly as a user would, and
checks the documented conventions (docs/cli.md):

* exit codes: 0 success, 2 bad input (spec, options, input files), 3 an output
  could not be written;
* stdout holds only the requested output (one JSON object with ``--json``);
  progress bars and log lines go to stderr, and ``--quiet`` silences them;
* every user mistake is reported as ONE line on stderr, ``symctl: error: ...``,
  naming the key path of the bad spec entry, with no traceback, and no
  output file (nor a ``.tmp-`` leftover) is created.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error

from symctl import artifact

pytestmark = pytest.mark.cli

#: The console script installed beside the interpreter running the tests.
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")

if not os.access(SYMCTL, os.X_OK):  # pragma: no cover - environment problem
    pytest.skip(f"symctl console script not found at {SYMCTL} (run `make install`)",
                allow_module_level=True)

#: Generous: the first run in a fresh checkout compiles the numba kernels.
TIMEOUT = 600

# A 2-D ODE: 16 x 16 = 256 cells, 3 x 3 inputs; x reads y, so the factored
# abstraction has 16 classes.
TINY_ODE = """\
symctl: 1
name: tiny2d
description: a 2-D test plant with a wall
kind: ode
states:
  - {name: x, lower: 0, upper: 4, width: 0.25}
  - {name: y, lower: 0, upper: 4, cells: 16}
inputs:
  - {name: ux, values: [-1, 0, 1]}
  - {name: uy, lower: -1, upper: 1, points: 3}
sampling_time: 0.25
integration: {substeps: 4}
define:
  s: 0.1*sin(y)
dynamics:
  x: ux + s
  y: uy
disturbance: {x: 0.01}
growth_bound:
  x: {y: 0.1}
target:
  - {x: [3, 4], y: [3, 4]}
obstacles:
  - {x: [1.5, 2], y: [0, 2.5]}
cost: "1"
"""

# The finite example of docs/spec-format.md.
TINY_FINITE = """\
symctl: 1
name: fig3
description: a small nondeterministic transition system
kind: finite
states: 6
inputs: [a, b]
transitions:
  0: {a: [1, 2], b: [3]}
  1: {a: [4], b: [1, 5]}
  2: {a: [4, 1]}
  3: {a: [3], b: [2]}
targets: [4]
obstacles: [5]
cost: {0: {b: 3}}
"""

SYNTH_KEYS = {"cells", "inputs", "pairs", "transitions", "winning_cells", "seconds"}


def symctl(*args, cwd=None, timeout=TIMEOUT, env=None):
    """Run the console script; return the CompletedProcess (text mode)."""
    e = dict(os.environ)
    e.pop("SYMCTL_DEBUG", None)  # tracebacks would break the one-line checks
    e.setdefault("COLUMNS", "100")
    if env:
        e.update(env)
    return subprocess.run([SYMCTL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=e)




def tmp_leftovers(directory):
    return [n for n in os.listdir(directory) if ".tmp-" in n]


def write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def ode_run(tmp_path_factory):
    """One synthesis of TINY_ODE with --json: (spec path, output, process)."""
    d = tmp_path_factory.mktemp("ode")
    spec = write(d / "tiny2d.yaml", TINY_ODE)
    out = d / "tiny2d.h5"
    r = symctl("synthesize", spec, "-o", out, "--json")
    return spec, out, r


@pytest.fixture(scope="module")
def finite_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("finite")
    spec = write(d / "fig3.yaml", TINY_FINITE)
    out = d / "fig3.h5"
    r = symctl("synthesize", spec, "-o", out, "--json", "--quiet")
    return spec, out, r


# ---------------------------------------------------------------- smoke runs

def test_synthesize_ode_json(ode_run):
    spec, out, r = ode_run
    assert r.returncode == 0, r.stderr
    # stdout holds exactly one JSON object, nothing else
    assert r.stdout.count("\n") == 1 and r.stdout.endswith("\n"), r.stdout
    d = json.loads(r.stdout)
    assert SYNTH_KEYS <= set(d), d
    assert d["cells"] == 256
    assert d["inputs"] == 9
    assert d["pairs"] == 256 * 9
    assert 0 < d["transitions"]
    assert 0 < d["winning_cells"] <= d["cells"]
    assert d["spec"] == "tiny2d"
    for phase in ("abstraction", "solve", "write", "process"):
        assert d["seconds"][phase] >= 0, d["seconds"]
    assert out.is_file()
    assert tmp_leftovers(out.parent) == []


def test_synthesize_logs_go_to_stderr(ode_run):
    """Without --quiet the summary line goes to stderr, never to stdout."""
    _, out, r = ode_run
    assert r.returncode == 0
    assert "tiny2d" in r.stderr and str(out) in r.stderr, r.stderr
    assert "symctl:" not in r.stdout
    json.loads(r.stdout)


def test_info_json_matches_synthesize(ode_run):
    _, out, r = ode_run
    syn = json.loads(r.stdout)
    ri = symctl("info", out, "--json")
    assert ri.returncode == 0, ri.stderr
    assert ri.stderr == ""
    info = json.loads(ri.stdout)
    for k in ("cells", "inputs", "pairs", "winning_cells", "target_cells", "obstacle_cells"):
        assert info[k] == syn[k], (k, info[k], syn[k])
    assert info["kind"] == "ode"
    assert info["spec"] == "tiny2d"
    assert info["format_version"].startswith("1.")
    assert info["state_names"] == ["x", "y"]
    assert info["grid"]["counts"] == [16, 16]
    assert info["dependent_dims"] == ["y"]
    assert info["insertions"] == []


def test_info_text(ode_run):
    _, out, _ = ode_run
    r = symctl("info", out)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert "winning cells" in r.stdout and "256" in r.stdout


def test_synthesize_quiet_is_silent(tmp_path):
    spec = write(tmp_path / "tiny2d.yaml", TINY_ODE)
    out = tmp_path / "q.h5"
    r = symctl("synthesize", spec, "-o", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert r.stdout == ""
    assert out.is_file()
    r = symctl("synthesize", spec, "-o", out, "-q", "--json")
    assert r.returncode == 0
    assert r.stderr == ""
    assert SYNTH_KEYS <= set(json.loads(r.stdout))


def test_synthesize_finite(finite_run):
    _, out, r = finite_run
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    d = json.loads(r.stdout)
    assert SYNTH_KEYS <= set(d)
    assert d["cells"] == 6 and d["inputs"] == 2 and d["pairs"] == 12
    # successors: 0a:2 0b:1 1a:1 1b:2 2a:2 3a:1 3b:1
    assert d["transitions"] == 10
    # winning: 0, 1, 2, 3 and the target 4
    assert d["winning_cells"] == 5
    ri = symctl("info", out, "--json")
    assert ri.returncode == 0, ri.stderr
    info = json.loads(ri.stdout)
    for k in ("cells", "inputs", "winning_cells"):
        assert info[k] == d[k]
    assert info["kind"] == "finite"


def test_finite_controller_values(finite_run):
    """The documented optimal values of the Fig. 3 example, read with h5py."""
    _, out, r = finite_run
    assert r.returncode == 0
    with h5py.File(out, "r") as f:
        value = f["controller/value"][()]
        inp = f["controller/input"][()]
    np.testing.assert_allclose(value[:5], [3, 1, 2, 3, 0])
    assert np.isinf(value[5])
    assert inp.tolist() == [0, 0, 0, 1, -2, -1]


def test_overwrite_is_atomic_and_clean(tmp_path):
    spec = write(tmp_path / "fig3.yaml", TINY_FINITE)
    out = tmp_path / "fig3.h5"
    for _ in range(2):
        r = symctl("synthesize", spec, "-o", out, "-q")
        assert r.returncode == 0, r.stderr
    assert tmp_leftovers(tmp_path) == []
    assert {"fig3.h5", "fig3.yaml"} <= set(os.listdir(tmp_path))
    assert symctl("info", out, "--json").returncode == 0


def test_output_into_missing_directory(tmp_path):
    spec = write(tmp_path / "fig3.yaml", TINY_FINITE)
    out = tmp_path / "no" / "such" / "dir" / "x.h5"
    r = symctl("synthesize", spec, "-o", out, "--json")
    assert_one_line_error(r, 2, "does not exist")
    assert not out.parent.exists()
    assert [n for n in os.listdir(tmp_path) if not n.endswith(".lock")] == ["fig3.yaml"]


def test_output_not_writable(tmp_path):
    """An output that cannot be created: exit 3, one line, nothing left behind."""
    spec = write(tmp_path / "fig3.yaml", TINY_FINITE)
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        out = ro / "x.h5"
    elif os.path.isdir("/proc/self"):
        out = "/proc/x.h5"  # even root cannot create files there
        ro = None
    else:  # pragma: no cover
        pytest.skip("no unwritable directory available as root")
    try:
        r = symctl("synthesize", spec, "-o", out, "-q")
        assert_one_line_error(r, 3, "cannot write")
        assert not os.path.exists(out)
    finally:
        if ro is not None:
            ro.chmod(0o755)


def test_output_is_a_directory(tmp_path):
    spec = write(tmp_path / "fig3.yaml", TINY_FINITE)
    r = symctl("synthesize", spec, "-o", tmp_path)
    assert_one_line_error(r, 2, "directory")


def test_output_required(tmp_path):
    spec = write(tmp_path / "fig3.yaml", TINY_FINITE)
    r = symctl("synthesize", spec)
    assert r.returncode == 2
    assert "--output" in r.stderr or "-o" in r.stderr
    assert [n for n in os.listdir(tmp_path) if not n.endswith(".lock")] == ["fig3.yaml"]


# ---------------------------------------------------------------- help

@pytest.mark.parametrize("args", [[], ["synthesize"], ["info"]], ids=["group", "synthesize", "info"])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help(args, flag):
    r = symctl(*args, flag)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "Exit codes" in out
    for code in ("0  success", "2  bad input", "3  an output", "4  internal error"):
        assert code in out, (code, out)
    assert "Example" in out or "Typical session" in out
    assert "symctl synthesize" in out or "symctl info" in out
    if args:
        assert f"symctl {args[0]}" in out


def test_group_lists_subcommands():
    r = symctl("--help")
    assert r.returncode == 0
    for sub in ("synthesize", "info", "verify", "insert-obstacle", "simulate", "recognize",
                "mission-plan", "mission-run"):
        assert f"\n  {sub} " in r.stdout, sub


def test_version():
    r = symctl("--version")
    assert r.returncode == 0
    assert r.stdout.startswith("symctl")


def test_unknown_subcommand():
    r = symctl("synthesise")
    assert_one_line_error(r, 2, "synthesise")


# ---------------------------------------------------------------- broken specs

def _mutate(base, old, new):
    assert old in base, old
    return base.replace(old, new, 1)


def _ode(old, new):
    return _mutate(TINY_ODE, old, new)


def _fin(old, new):
    return _mutate(TINY_FINITE, old, new)


#: (id, YAML text with exactly one mistake, substrings the one-line message must hold)
BROKEN = [
    ("unknown-top-key", TINY_ODE + "sampling: 3\n", ["sampling:", "unknown key"]),
    ("unknown-key-in-state",
     _ode("{name: x, lower: 0, upper: 4, width: 0.25}", "{name: x, lower: 0, upper: 4, widht: 0.25}"),
     ["states[0].widht", "did you mean 'width'"]),
    ("missing-key", _ode("sampling_time: 0.25\n", ""), ["sampling_time", "missing"]),
    ("missing-dynamics-of-a-state", _ode("  y: uy\n", ""), ["dynamics.y"]),
    ("bad-number", _ode("sampling_time: 0.25", "sampling_time: 0.2.5"), ["sampling_time"]),
    ("nan", _ode("sampling_time: 0.25", "sampling_time: .nan"), ["sampling_time"]),
    ("boolean-not-number", _ode("sampling_time: 0.25", "sampling_time: true"),
     ["sampling_time", "boolean"]),
    ("boolean-input-value", _ode("values: [-1, 0, 1]", "values: [-1, no, 1]"),
     ["inputs[0].values[1]", "boolean"]),
    ("non-integer-points", _ode("points: 3", "points: 2.5"), ["inputs[1].points", "integer"]),
    ("negative-sampling-time", _ode("sampling_time: 0.25", "sampling_time: -0.25"),
     ["sampling_time", "> 0"]),
    ("unknown-name-in-expression", _ode("x: ux + s", "x: ux + s + z"), ["dynamics.x", "z"]),
    ("forbidden-call", _ode("y: uy", "y: __import__('os').system('touch PWNED')"),
     ["dynamics.y"]),
    ("attribute-access", _ode("y: uy", "y: uy.real"), ["dynamics.y"]),
    ("definition-uses-later", _ode("  s: 0.1*sin(y)\n", "  s: 0.1*sin(y) + t\n  t: 1\n"),
     ["define.s"]),
    ("width-not-dividing", _ode("width: 0.25", "width: 0.3"), ["states[0].width", "divide"]),
    ("both-width-and-cells", _ode("cells: 16}", "cells: 16, width: 0.25}"), ["states[1]"]),
    ("lower-above-upper-state", _ode("lower: 0, upper: 4, cells: 16", "lower: 4, upper: 0, cells: 16"),
     ["states[1].upper"]),
    ("periodic-not-bool", _ode("cells: 16}", "cells: 16, periodic: 1}"), ["states[1].periodic"]),
    ("box-lo-above-hi", _ode("{x: [3, 4], y: [3, 4]}", "{x: [4, 3], y: [3, 4]}"),
     ["target[0].x", "empty interval"]),
    ("box-unknown-state", _ode("{x: [1.5, 2], y: [0, 2.5]}", "{x: [1.5, 2], z: [0, 2.5]}"),
     ["obstacles[0].z"]),
    ("box-not-a-pair", _ode("{x: [1.5, 2], y: [0, 2.5]}", "{x: [1.5, 2], y: [0, 1, 2.5]}"),
     ["obstacles[0].y"]),
    ("growth-bound-depends-on-state", _ode("x: {y: 0.1}", "x: {y: 0.1*abs(x)}"),
     ["growth_bound.x.y", "depends on state"]),
    ("growth-bound-via-definition", _ode("x: {y: 0.1}", "x: {y: s}"), ["growth_bound.x.y"]),
    ("growth-bound-negative-offdiag", _ode("x: {y: 0.1}", "x: {y: -0.1}"),
     ["growth_bound.x.y", "negative"]),
    ("growth-bound-not-finite", _ode("x: {y: 0.1}", "x: {y: 1/ux}"), ["growth_bound.x.y"]),
    ("growth-bound-unknown-state", _ode("x: {y: 0.1}", "x: {w: 0.1}"), ["growth_bound.x.w"]),
    ("duplicate-state-names", _ode("{name: y, lower: 0", "{name: x, lower: 0"),
     ["states[1].name", "duplicate"]),
    ("state-named-like-function", _ode("{name: y, lower: 0", "{name: sin, lower: 0"),
     ["states[1].name", "reserved"]),
    ("negative-disturbance", _ode("disturbance: {x: 0.01}", "disturbance: {x: -0.01}"),
     ["disturbance.x"]),
    ("cost-zero", _ode('cost: "1"', 'cost: "0"'), ["cost", "> 0"]),
    ("cost-negative", _ode('cost: "1"', "cost: -2"), ["cost", "> 0"]),
    ("wrong-spec-version", _ode("symctl: 1", "symctl: 2"), ["symctl:", "version"]),
    ("unknown-kind", _ode("kind: ode", "kind: hybrid"), ["kind", "hybrid"]),
    ("duplicate-yaml-key", TINY_ODE + "name: again\n", ["duplicate key", "line"]),
    ("yaml-syntax-error", _ode("  - {name: x, lower: 0, upper: 4, width: 0.25}",
                               "  - {name: x, lower: 0, upper: 4, width: 0.25"),
     ["invalid YAML", "line"]),
    ("top-level-list", "- name: a\n- name: b\n", ["top level"]),
    ("empty-file", "", ["empty"]),
    ("only-a-comment", "# nothing here\n", ["empty"]),
    ("finite-successor-out-of-range", _fin("2: {a: [4, 1]}", "2: {a: [4, 9]}"),
     ["transitions.2.a[1]", "unknown state"]),
    ("finite-unknown-input", _fin("3: {a: [3], b: [2]}", "3: {a: [3], c: [2]}"),
     ["transitions.3.c", "unknown input"]),
    ("finite-empty-successors", _fin("3: {a: [3], b: [2]}", "3: {a: [], b: [2]}"),
     ["transitions.3.a", "empty"]),
    ("finite-cost-zero", _fin("cost: {0: {b: 3}}", "cost: {0: {b: 0}}"), ["cost.0.b", "> 0"]),
    ("finite-unknown-target", _fin("targets: [4]", "targets: [6]"), ["targets[0]"]),
    ("finite-duplicate-state-name", _fin("states: 6", "states: [p, q, p, r, s, t]"),
     ["states[2]", "duplicate"]),
    ("finite-states-boolean", _fin("states: 6", "states: true"), ["states"]),
]


@pytest.mark.parametrize("text,needles", [(t, n) for _, t, n in BROKEN],
                         ids=[i for i, _, _ in BROKEN])
def test_broken_spec(tmp_path, text, needles):
    spec = write(tmp_path / "broken.yaml", text)
    out = tmp_path / "out.h5"
    r = symctl("synthesize", spec, "-o", out, "--json", cwd=tmp_path)
    assert_one_line_error(r, 2, "broken.yaml", *needles)
    assert not out.exists()
    assert tmp_leftovers(tmp_path) == []
    # nothing else was created (an empty writer lock file would be harmless)
    assert [n for n in os.listdir(tmp_path) if not n.endswith(".lock")] == ["broken.yaml"]


def test_broken_spec_count():
    assert len(BROKEN) >= 15
    assert len({i for i, _, _ in BROKEN}) == len(BROKEN)


@pytest.mark.parametrize("char", ["\x00", "\x07"], ids=["nul", "bell"])
def test_control_character_in_spec(tmp_path, char):
    spec = write(tmp_path / "ctl.yaml", TINY_FINITE.replace("a small", f"a{char}small"))
    out = tmp_path / "out.h5"
    r = symctl("synthesize", spec, "-o", out, "-q")
    assert_one_line_error(r, 2, "ctl.yaml", "invalid YAML")
    assert not out.exists()


@pytest.mark.parametrize("cells", ["1000000000000000", "100000000000000000000"],
                         ids=["1e15", "1e20"])
def test_absurd_grid_size_is_a_spec_error(tmp_path, cells):
    # far beyond any address space, so the allocation fails at once everywhere
    spec = write(tmp_path / "huge.yaml", _ode("cells: 16}", f"cells: {cells}}}"))
    out = tmp_path / "out.h5"
    r = symctl("synthesize", spec, "-o", out, "-q", timeout=120)
    assert_one_line_error(r, 2, "huge.yaml", "states[1].cells")
    assert not out.exists()


def test_spec_file_not_found(tmp_path):
    out = tmp_path / "out.h5"
    r = symctl("synthesize", tmp_path / "nope.yaml", "-o", out)
    assert_one_line_error(r, 2, "nope.yaml", "not found")
    assert not out.exists()


def test_spec_is_a_directory(tmp_path):
    out = tmp_path / "out.h5"
    r = symctl("synthesize", tmp_path, "-o", out)
    assert_one_line_error(r, 2, "directory")
    assert not out.exists()


def test_spec_not_utf8(tmp_path):
    spec = tmp_path / "latin1.yaml"
    spec.write_bytes(TINY_FINITE.replace("a small", "\xe9t\xe9").encode("latin-1"))
    out = tmp_path / "out.h5"
    r = symctl("synthesize", spec, "-o", out)
    assert_one_line_error(r, 2, "latin1.yaml", "UTF-8")
    assert not out.exists()


def test_state_dependent_cost_not_positive(tmp_path):
    """A state-dependent cost is checked by the abstraction: still one line, exit 2."""
    spec = write(tmp_path / "c.yaml", _ode('cost: "1"', 'cost: "x - 2"'))
    out = tmp_path / "out.h5"
    # -q: the abstraction has started, its progress bar would be on stderr too
    r = symctl("synthesize", spec, "-o", out, "-q")
    assert_one_line_error(r, 2, "cost", "positive")
    assert not out.exists()
    assert tmp_leftovers(tmp_path) == []


def test_state_dependent_cost_message_shows_plain_number(tmp_path):
    spec = write(tmp_path / "c.yaml", _ode('cost: "1"', 'cost: "x - 2"'))
    r = symctl("synthesize", spec, "-o", tmp_path / "out.h5", "-q")
    assert r.returncode == 2
    assert "np.float64" not in r.stderr, r.stderr


# ---------------------------------------------------------------- bad controller files

@pytest.fixture
def good_artifact(finite_run, tmp_path):
    """A private copy of a valid controller file."""
    _, out, r = finite_run
    assert r.returncode == 0
    dst = tmp_path / "good.h5"
    dst.write_bytes(out.read_bytes())
    return dst


def test_info_missing_file(tmp_path):
    r = symctl("info", tmp_path / "missing.h5")
    assert_one_line_error(r, 2, "missing.h5", "no such file")


def test_info_text_file(tmp_path):
    p = write(tmp_path / "notes.h5", "this is not HDF5\n" * 10)
    r = symctl("info", p)
    assert_one_line_error(r, 2, "notes.h5", "not an HDF5 file")


def test_info_empty_file(tmp_path):
    p = tmp_path / "empty.h5"
    p.write_bytes(b"")
    r = symctl("info", p, "--json")
    assert_one_line_error(r, 2, "empty.h5")


def test_info_foreign_hdf5(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("data", data=np.arange(10))
    r = symctl("info", p)
    assert_one_line_error(r, 2, "foreign.h5", "not a symctl controller file")


def test_info_newer_major_version(good_artifact):
    with h5py.File(good_artifact, "r+") as f:
        f.attrs["format_major"] = 2
    r = symctl("info", good_artifact, "--json")
    assert_one_line_error(r, 2, "good.h5", "newer", "upgrade")


def test_info_newer_minor_version_is_read(good_artifact):
    """Minor versions only add optional content: a reader of 1.0 reads 1.7."""
    with h5py.File(good_artifact, "r+") as f:
        f.attrs["format_minor"] = 7
        f.create_group("future_extension").attrs["note"] = "ignored by 1.0 readers"
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    r = symctl("info", good_artifact, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["format_version"] == "1.7"


def test_info_damaged_file(good_artifact):
    with h5py.File(good_artifact, "r+") as f:
        del f["controller/value"]
    r = symctl("info", good_artifact)
    assert_one_line_error(r, 2, "good.h5", "damaged", "/controller/value")


def test_info_truncated_file(good_artifact):
    data = good_artifact.read_bytes()
    good_artifact.write_bytes(data[: len(data) // 2])
    r = symctl("info", good_artifact)
    assert_one_line_error(r, 2, "good.h5")


def test_info_directory(tmp_path):
    r = symctl("info", tmp_path)
    assert_one_line_error(r, 2, "directory")


@pytest.mark.slow
def test_ctrl_c_stops_a_long_synthesis_at_once(tmp_path):
    # the 4-D vehicle solves for about 20 s in one compiled kernel; Ctrl-C
    # inside it ends the command at once (the kernel runs in a thread and is
    # asked to stop), exit 130, one line, and the old output untouched
    from conftest import interrupt_run

    out = tmp_path / "v.h5"
    out.write_bytes(b"the old controller")
    rc, err, took, left = interrupt_run(
        [SYMCTL, "synthesize", "specs/vehicle.yaml", "-o", str(out), "-q"], busy_cpu=1.5)
    assert rc == 130 and err == "symctl: interrupted\n", err
    assert took < 5.0  # (it was the rest of the solve, about 15 s, before)
    assert out.read_bytes() == b"the old controller"
    assert [p.name for p in tmp_path.iterdir()] == ["v.h5"]
    assert not left


@pytest.mark.cli
def test_a_stiff_spec_synthesizes_without_warnings(tmp_path):
    """A stiff linear plant over a long sampling period: its growth bound's
    shifted exponential overflows the doubles (e^1000) although the bound
    itself is about 0.05.  It used to end in an internal error (exit 4) after
    numpy's overflow warnings; now the abstraction is built and the pairs
    whose integration blows up fail, as any non-finite successor does."""
    spec = tmp_path / "stiff.yaml"
    spec.write_text("""\
symctl: 1
name: stiff
states:
  - {name: x, lower: 0, upper: 1, cells: 10}
  - {name: y, lower: 0, upper: 1, cells: 10}
inputs: [{name: u, values: [0, 1]}]
sampling_time: 10
dynamics: {x: -100*x + 100*y, y: 100*x - 100*y + u}
growth_bound: auto
target: [{x: [0.8, 1], y: [0.8, 1]}]
""")
    r = symctl("synthesize", str(spec), "-o", str(tmp_path / "s.h5"), "--json", "-q")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert json.loads(r.stdout)["cells"] == 100


@pytest.mark.cli
def test_pairs_outside_the_rk4_regime_are_counted_and_named(tmp_path):
    """A kinked plant in one large RK4 step: the pairs whose error estimate
    is outside its regime fail; the summary counts them, and the log says
    what to do."""
    from test_abstraction import SATURATED

    spec = tmp_path / "sat.yaml"
    spec.write_text(SATURATED)
    r = symctl("synthesize", str(spec), "-o", str(tmp_path / "s.h5"), "--json")
    assert r.returncode == 0, r.stderr
    n = json.loads(r.stdout)["rk4_unreliable_pairs"]
    assert n > 0
    warn = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and f"{n} (cell, input) pairs fail" in warn[0]
    assert "integration.substeps" in warn[0]
    smooth = SATURATED.replace("substeps: 1", "substeps: 10")
    spec.write_text(smooth.replace("-0.5*x + clip(3*x, -1, 1)", "-0.5*x"))
    r = symctl("synthesize", str(spec), "-o", str(tmp_path / "s.h5"), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["rk4_unreliable_pairs"] == 0
    assert "warning" not in r.stderr
