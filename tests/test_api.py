"""The public Python API (``symctl.__all__``, :mod:`symctl.api`).

* the list of public names is fixed here: a change to it is deliberate;
* ``import symctl`` and the reading functions stay cheap (no numpy, numba,
  h5py or dask where the command line does without them);
* every public function gives what the command line gives on the same input:
  the same ``--json`` reports (timings aside), the same controller files
  (dataset by dataset, byte for byte, and every attribute but the times),
  the same CSV bytes, the same JSON lines;
* the arrays and look-ups against oracles written from the documented grid
  conventions (row-major cells, half-open cells, ``-1`` outside).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

import symctl
from symctl.errors import ArtifactError, InputError, SpecError

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "specs" / "tiny"
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")

PUBLIC = [
    "ArtifactError", "ArtifactWriteError", "ClusterError", "Controller", "ExpressionError",
    "InputError", "MissionRun", "OutputError", "Recognition", "Report", "Simulation",
    "SpecError", "SymctlError", "SynthesisError", "insert_obstacle", "load_spec",
    "open_controller", "plan_mission", "recognize", "run_mission", "simulate", "synthesize",
    "synthesize_files", "verify",
]


def cli(*args, stdin=None, ok=(0,)):
    """Run the installed console script; returns the CompletedProcess."""
    env = dict(os.environ)
    env.pop("SYMCTL_DEBUG", None)
    r = subprocess.run([SYMCTL, *map(str, args)], capture_output=True, text=True, input=stdin,
                       timeout=600, env=env)
    assert r.returncode in ok, (args, r.returncode, r.stderr)
    return r


def cli_json(*args, ok=(0,)):
    return json.loads(cli(*args, ok=ok).stdout)


#: Root attributes that record when (and how fast) a file was written.
TIME_ATTRS = {"created", "modified", "attrs_sha256", "synthesis_seconds"}


def _untimed_history(text):
    return [{k: v for k, v in h.items() if k not in ("time", "seconds")}
            for h in json.loads(text)]


def file_content(path):
    """Every dataset of a controller file (dtype, shape, raw bytes) and every
    attribute but the times (history entries without their time and
    seconds)."""
    data, attrs = {}, {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                a = np.asarray(obj[()])
                data[name] = (a.dtype.str, a.shape, a.tobytes())
            for k, v in obj.attrs.items():
                if k == "insertions":
                    v = _untimed_history(v)
                attrs[(name, k)] = v
        visit("/", f)
        f.visititems(visit)
    for key in [k for k in attrs if k[0] == "/" and k[1] in TIME_ATTRS]:
        del attrs[key]
    return data, attrs


def same_file(a, b):
    da, aa = file_content(a)
    db, ab = file_content(b)
    assert sorted(da) == sorted(db)
    for k in da:
        assert da[k] == db[k], f"dataset /{k} differs"
    assert aa == ab


def untimed(d, drop=()):
    """A report without its timings (``seconds``: only the phases; keys in
    ``drop`` removed; ``latency_ms`` and ``*_s`` keys removed everywhere)."""
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            if k in drop or k == "latency_ms" or (isinstance(k, str) and k.endswith("_s")):
                continue
            out[k] = sorted(v) if k == "seconds" else untimed(v)
        return out
    if isinstance(d, list):
        return [untimed(v) for v in d]
    return d


# ---------------------------------------------------------------- specs and controllers
UAV_TARGETS = {
    "A": {"px": [1.2, 1.8], "py": [1.2, 1.8], "pz": [1.2, 1.8]},
    "B": {"px": [1.2, 1.8], "py": [-0.2, 0.4], "pz": [0.6, 1.2]},
    "base": {"px": [-0.2, 0.2], "py": [-0.2, 0.2], "pz": [-0.2, 0.2]},
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Controller files written by the command line: uav-small (and two
    variants with other targets, on the same grid), Fig. 3 (finite),
    dcdc-small (safety), noisy-corridor (measurement error)."""
    d = tmp_path_factory.mktemp("api")
    out = {}
    base = yaml.safe_load((TINY / "uav-small.yaml").read_text())
    for name, tgt in UAV_TARGETS.items():
        spec = dict(base, name=f"uav-{name}", target=[tgt])
        p = d / f"uav-{name}.yaml"
        p.write_text(yaml.safe_dump(spec, sort_keys=False))
        out[f"spec-{name}"] = p
    for key, spec in [("uav", out["spec-base"]), ("A", out["spec-A"]), ("B", out["spec-B"]),
                      ("fig3", ROOT / "specs" / "fig3.yaml"), ("dcdc", TINY / "dcdc-small.yaml"),
                      ("noisy", TINY / "noisy-corridor.yaml")]:
        h5 = d / f"{key}.h5"
        cli("synthesize", spec, "-o", h5, "-q")
        out[key] = h5
    out["dir"] = d
    return out


def copy_of(p, tmp_path, name):
    q = tmp_path / name
    shutil.copy(p, q)
    return q


def winning_point(c, k=0):
    """The centre of the ``k``-th cell with an input (not a target)."""
    cells = np.flatnonzero(c.input >= 0)
    return c.cell_centers([cells[k]])[0]


# ---------------------------------------------------------------- the public names
def test_public_names_are_exactly_these():
    assert sorted(symctl.__all__) == PUBLIC
    assert len(set(symctl.__all__)) == len(symctl.__all__)


def test_every_public_name_resolves_and_is_documented():
    for name in symctl.__all__:
        obj = getattr(symctl, name)
        assert obj.__doc__ and obj.__doc__.strip(), name
        assert name in dir(symctl)
    assert symctl.__version__
    with pytest.raises(AttributeError):
        symctl.no_such_name  # noqa: B018
    # submodules stay reachable as modules (and are not public names)
    from symctl import artifact

    assert artifact.__name__ == "symctl.artifact" and "artifact" not in symctl.__all__


def test_public_names_do_not_clash_with_internal_classes():
    """``symctl.Controller`` is the only class of that name in the package;
    the solver's result is ``symctl.solver.Policy``."""
    import symctl.safety
    import symctl.solver

    assert not hasattr(symctl.solver, "Controller")
    assert not hasattr(symctl.safety, "SafetyController")
    assert symctl.Controller.__module__ == "symctl.api"


PROBE = """\
import json, sys
{code}
print("@@" + json.dumps(sorted(sys.modules)))
"""


def loaded_after(code):
    r = subprocess.run([sys.executable, "-c", PROBE.format(code=code)], capture_output=True,
                       text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    mods = json.loads(r.stdout.rsplit("@@", 1)[1])
    return {m.split(".")[0] for m in mods}, set(mods)


def test_import_symctl_is_cheap():
    tops, _ = loaded_after("import symctl")
    assert not tops & {"numpy", "numba", "h5py", "dask", "distributed", "yaml", "click"}, tops


@pytest.mark.parametrize("code", [
    "import symctl; symctl.Controller; symctl.load_spec('specs/tiny/demo.yaml')",
    "import symctl; c = symctl.open_controller(P); c.info(); c.value_at(c.cell_centers([0])[0]); c.input_at(c.cell_centers([0])[0])",
    "import symctl; symctl.verify(P)",
    "import symctl; c = symctl.open_controller(P); "
    "symctl.simulate(c, c.cell_centers([int((c.input >= 0).argmax())])[0], steps=5)",
    "import symctl; symctl.plan_mission({'a': P, 'b': P}, "
    "symctl.open_controller(P).cell_centers([0])[0], ['a'])",
], ids=["load_spec", "open-info-lookups", "verify", "simulate", "plan_mission"])
def test_reading_functions_do_not_load_numba(files, code):
    tops, mods = loaded_after(f"P = {str(files['uav'])!r}\n{code}")
    assert "numba" not in tops and "dask" not in tops, sorted(m for m in mods if "numba" in m)[:5]
    assert not [m for m in mods if m.startswith("symctl.kernels.") or m == "symctl.rowsets"]


def test_report_is_a_json_ready_dict_with_attribute_access():
    r = symctl.Report({"ok": True, "seconds": {"total": 1.5}})
    assert r.ok is True and r["seconds"]["total"] == 1.5
    assert json.loads(r.to_json()) == json.loads(json.dumps(r)) == dict(r)
    with pytest.raises(AttributeError, match="ok, seconds"):
        r.missing  # noqa: B018


# ---------------------------------------------------------------- load_spec
BROKEN = [
    ("states[0].width", "width: 0.2", "width: 0"),
    ("dynamics", "dynamics:", "dynamic:"),
    ("sampling_time", "sampling_time: 0.3", "sampling_time: -1"),
]


@pytest.mark.parametrize("key,old,new", BROKEN, ids=[b[0] for b in BROKEN])
def test_load_spec_errors_are_the_command_line_messages(tmp_path, key, old, new):
    text = (TINY / "demo.yaml").read_text()
    assert old in text
    p = tmp_path / "broken.yaml"
    p.write_text(text.replace(old, new, 1))
    r = cli("synthesize", p, "-o", tmp_path / "x.h5", ok=(2,))
    with pytest.raises(SpecError) as e:
        symctl.load_spec(p)
    assert r.stderr.strip() == f"symctl: error: {e.value}"
    with pytest.raises(SpecError) as e2:
        symctl.synthesize(p)
    assert str(e2.value) == str(e.value)


def test_load_spec_from_text_and_mapping_give_the_same_controller():
    text = (TINY / "uav-small.yaml").read_text()
    a = symctl.load_spec(text)
    b = symctl.load_spec(yaml.safe_load(text))
    assert (a.name, a.kind, a.objective, a.state_names, a.input_names) == (
        b.name, b.kind, b.objective, b.state_names, b.input_names)
    ca, cb = symctl.synthesize(a), symctl.synthesize(b)
    assert np.array_equal(ca.value, cb.value) and np.array_equal(ca.input, cb.input)
    # numpy numbers and tuples in the mapping, as a notebook builds it
    d = yaml.safe_load(text)
    d["sampling_time"] = np.float64(d["sampling_time"])
    d["target"] = [{k: tuple(np.array(v)) for k, v in d["target"][0].items()}]
    cc = symctl.synthesize(d)
    assert np.array_equal(ca.value, cc.value) and np.array_equal(ca.input, cc.input)
    with pytest.raises(SpecError, match="my-spec: cannot be written as YAML|my-spec: the spec"):
        symctl.load_spec({"name": object()}, source="my-spec")


# ---------------------------------------------------------------- synthesize, info, save
@pytest.mark.cli
@pytest.mark.parametrize("spec", ["tiny/uav-small.yaml", "fig3.yaml", "tiny/dcdc-small.yaml"],
                         ids=["ode", "finite", "safety"])
def test_synthesize_equals_the_command_line(tmp_path, spec):
    path = ROOT / "specs" / spec
    a, b = tmp_path / "cli.h5", tmp_path / "api.h5"
    rep_cli = cli_json("synthesize", path, "-o", a, "--json", "-q")
    c = symctl.synthesize(path, b)
    rep_api = c.synthesis_report
    assert rep_cli.pop("output") == str(a) and rep_api["output"] == str(b)
    assert untimed(rep_cli) == untimed(dict(rep_api), drop=("output",))
    assert set(rep_api["seconds"]) == {"abstraction", "solve", "total", "write", "process"} | (
        {"sets"} if c.kind == "ode" else set())
    same_file(a, b)
    # info: of the file, and of the controller in memory that wrote it
    info_cli = cli_json("info", b, "--json")
    assert info_cli == dict(symctl.open_controller(b).info()) == dict(c.info())
    assert c.path == str(b)


def test_synthesize_without_a_file(files):
    c = symctl.synthesize(files["spec-base"])
    assert c.path is None and c.synthesis_report["output"] is None
    assert "write" not in c.synthesis_report["seconds"]
    on_disk = symctl.open_controller(files["uav"])
    assert np.array_equal(c.value, on_disk.value) and np.array_equal(c.input, on_disk.input)
    info = c.info()
    assert info["file"] is None and info["file_bytes"] is None
    want = dict(on_disk.info())
    for k in ("file", "file_bytes", "created"):
        info.pop(k), want.pop(k)
    assert info == want


def test_synthesize_output_directory_must_exist(tmp_path):
    r = cli("synthesize", TINY / "uav-small.yaml", "-o", tmp_path / "no" / "x.h5", ok=(2,))
    with pytest.raises(InputError) as e:
        symctl.synthesize(TINY / "uav-small.yaml", tmp_path / "no" / "x.h5")
    assert r.stderr.strip() == f"symctl: error: {e.value}"


@pytest.mark.parametrize("key", ["uav", "fig3", "dcdc", "noisy"])
def test_open_and_save_rewrites_the_same_controller(files, tmp_path, key):
    c = symctl.open_controller(files[key])
    out = c.save(tmp_path / "copy.h5")
    assert out == str(tmp_path / "copy.h5") == c.path
    same_file(files[key], out)


def test_open_controller_errors(tmp_path):
    (tmp_path / "text.h5").write_text("not a controller\n")
    for p, needle in [(tmp_path / "missing.h5", "no such file"),
                      (tmp_path / "text.h5", "not an HDF5 file")]:
        r = cli("info", p, ok=(2,))
        with pytest.raises(ArtifactError, match=needle) as e:
            symctl.open_controller(p)
        assert r.stderr.strip() == f"symctl: error: {e.value}"


# ---------------------------------------------------------------- insert_obstacle
INSERTS = [
    ("uav", ["--box", "px=0.3:0.5,py=0.3:0.5,pz=0.3:0.5"],
     dict(boxes="px=0.3:0.5,py=0.3:0.5,pz=0.3:0.5")),
    ("uav", ["--box", "0.3:0.5,0.3:0.5,R", "--box", "px=1:1.2", "--mode", "optimal"],
     dict(boxes=["0.3:0.5,0.3:0.5,R", "px=1:1.2"], mode="optimal")),
    ("uav", ["--box", "px=0.3:0.5,py=0.3:0.5", "--evaluate"],
     dict(boxes="px=0.3:0.5,py=0.3:0.5", evaluate=True)),
    ("uav", ["--box", "px=0.3:0.5", "--dry-run"], dict(boxes="px=0.3:0.5", dry_run=True)),
    ("fig3", ["--state", "6"], dict(states=["6"])),
    ("dcdc", ["--box", "x1=1.4:1.42,x2=5.7:5.72"], dict(boxes="x1=1.4:1.42,x2=5.7:5.72")),
]


@pytest.mark.cli
@pytest.mark.parametrize("key,args,kw", INSERTS,
                         ids=["stopgap", "optimal", "evaluate", "dry-run", "finite", "safety"])
def test_insert_obstacle_equals_the_command_line(files, tmp_path, key, args, kw):
    a, b, m = (copy_of(files[key], tmp_path, n) for n in ("cli.h5", "api.h5", "method.h5"))
    rep_cli = cli_json("insert-obstacle", a, *args, "--json", "-q")
    rep_api = symctl.insert_obstacle(b, **kw)
    assert rep_cli.pop("file") == str(a) and rep_api["file"] == str(b)
    assert untimed(rep_cli) == untimed(dict(rep_api), drop=("file",))
    same_file(a, b)
    if kw.get("dry_run"):
        same_file(a, files[key])
        return
    # the method on a controller in memory, then saved: the same file
    c = symctl.open_controller(m)
    rep_m = c.insert_obstacle(**kw)
    c.save()
    same_file(a, m)
    # (the file's phases -- load, write, process_total -- are the function's)
    want = untimed(rep_cli, drop=("file", "dry_run"))
    want["seconds"] = [k for k in want["seconds"] if k not in ("load", "write", "process_total")]
    assert want == untimed(dict(rep_m))
    assert _untimed_history(json.dumps(c.history)) == _untimed_history(
        json.dumps(symctl.open_controller(a).history))


@pytest.mark.cli
def test_insert_obstacle_boxes_file_equals_the_command_line(files, tmp_path):
    boxes = tmp_path / "boxes.yaml"
    boxes.write_text("- {px: [0.3, 0.5], py: [0.3, 0.5]}\n- {pz: [1.4, 1.5]}\n")
    a, b = copy_of(files["uav"], tmp_path, "a.h5"), copy_of(files["uav"], tmp_path, "b.h5")
    rep_cli = cli_json("insert-obstacle", a, "--boxes", boxes, "--json", "-q")
    rep_api = symctl.insert_obstacle(b, boxes_file=boxes)
    assert untimed(rep_cli, drop=("file",)) == untimed(dict(rep_api), drop=("file",))
    same_file(a, b)


def test_box_forms_give_the_same_insertion(files):
    """A string, a mapping and one (lo, hi) per state name the same box."""
    forms = ["px=0.3:0.5,py=0.3:0.5", "0.3:0.5,0.3:0.5,R",
             {"px": [0.3, 0.5], "py": (0.3, 0.5)}, {"px": np.array([0.3, 0.5]), "py": [0.3, 0.5],
                                                    "pz": "R"},
             [(0.3, 0.5), (0.3, 0.5), (None, None)], [(0.3, 0.5), (0.3, 0.5), (-np.inf, np.inf)]]
    results = []
    for f in forms:
        c = symctl.open_controller(files["uav"])
        rep = c.insert_obstacle(f)
        results.append((c.obstacle.copy(), c.value.copy(), c.input.copy(), c.history[0]["boxes"],
                        rep["newly_forbidden"]))
    for r in results[1:]:
        assert all(np.array_equal(x, y) for x, y in zip(r[:3], results[0][:3]))
        assert r[3:] == results[0][3:]


def test_insert_obstacle_errors(files, tmp_path):
    c = symctl.open_controller(files["uav"])
    with pytest.raises(InputError, match="no obstacle given"):
        c.insert_obstacle()
    with pytest.raises(InputError, match=r"box 'qx=1:2': unknown state 'qx'"):
        c.insert_obstacle("qx=1:2")
    with pytest.raises(InputError, match="has 2 intervals, the controller has 3"):
        c.insert_obstacle([(0, 1), (0, 1)])
    with pytest.raises(InputError, match="lies outside the domain"):
        c.insert_obstacle("px=5:6")
    with pytest.raises(InputError, match="unknown mode"):
        c.insert_obstacle("px=0:1", mode="fast")
    with pytest.raises(InputError, match="finite systems"):
        c.insert_obstacle(states=["3"])
    with pytest.raises(InputError, match="no obstacle given"):
        symctl.insert_obstacle(copy_of(files["uav"], tmp_path, "x.h5"))
    assert c.history == [] and np.array_equal(c.value, symctl.open_controller(files["uav"]).value)


def test_arrays_handed_out_are_read_only_and_survive_an_insertion(files):
    c = symctl.open_controller(files["uav"])
    V, U, H = c.value, c.input, c.obstacle
    V0, U0, H0 = V.copy(), U.copy(), H.copy()
    for a in (V, U, H, c.winning, c.target, c.inputs, c.lower, c.counts):
        with pytest.raises(ValueError):
            a[0] = a[0]
    rep = c.insert_obstacle("px=0.3:0.9,py=0.3:0.9")
    assert rep["lost_symbol"] > 0
    assert np.array_equal(V, V0) and np.array_equal(U, U0) and np.array_equal(H, H0)
    assert not np.array_equal(c.input, U0) and c.obstacle.sum() > H0.sum()
    # a copy is independent, and has no file to overwrite
    d = c.copy()
    assert d.path is None
    d.insert_obstacle("px=1.3:1.5,py=0.3:0.5")
    assert len(d.history) == 2 and len(c.history) == 1
    with pytest.raises(InputError, match="no path"):
        d.save()


# ---------------------------------------------------------------- verify
@pytest.mark.cli
@pytest.mark.parametrize("key", ["uav", "fig3", "dcdc"])
def test_verify_equals_the_command_line(files, key):
    rep_cli = cli_json("verify", files[key], "--json", "-q")
    assert rep_cli["ok"]
    assert rep_cli == dict(symctl.verify(files[key]))
    c = symctl.open_controller(files[key])
    assert dict(c.verify()) == rep_cli


@pytest.mark.cli
def test_verify_finds_the_same_violations(files, tmp_path):
    """A controller whose input is changed by hand: the same violations
    from both, exit 1 from the command line."""
    c = symctl.open_controller(files["uav"])
    win = np.flatnonzero(c.input >= 0)
    bad = c.copy()
    inp = bad._art.controller.input  # (a test reaches inside on purpose)
    inp[win[:40]] = (inp[win[:40]] + 1) % bad.n_inputs
    p = bad.save(tmp_path / "bad.h5")
    rep_cli = cli_json("verify", p, "--json", "-q", ok=(1,))
    rep_api = symctl.verify(p)
    assert not rep_api.ok and rep_api.violation_count > 0
    assert rep_cli == dict(rep_api)


# ---------------------------------------------------------------- simulate
def _x(c, k=0):
    return ",".join(repr(float(v)) for v in winning_point(c, k))


@pytest.mark.cli
@pytest.mark.parametrize("key,args,kw", [
    ("uav", ["--seed", "1"], dict(seed=1)),
    ("uav", ["--seed", "2", "--disturbance", "worst-corner", "--inject",
             "3:px=0.3:0.5,py=0.3:0.5"],
     dict(seed=2, disturbance="worst-corner", inject=[(3, "px=0.3:0.5,py=0.3:0.5")])),
    ("dcdc", ["--seed", "3", "--steps", "40"], dict(seed=3, steps=40)),
    ("noisy", ["--seed", "4", "--measurement-noise", "worst-corner"],
     dict(seed=4, measurement_noise="worst-corner")),
], ids=["reach-avoid", "inject", "safety", "measurement"])
def test_simulate_one_run_equals_the_command_line(files, tmp_path, key, args, kw):
    c = symctl.open_controller(files[key])
    x = winning_point(c, 7)
    csv_cli = tmp_path / "cli.csv"
    rep_cli = cli_json("simulate", files[key], "--from", ",".join(map(repr, x.tolist())), *args,
                       "-o", csv_cli, "--json")
    sim = symctl.simulate(files[key], x, **kw)
    assert untimed(rep_cli) == untimed(dict(sim.report))
    assert csv_cli.read_text() == sim.to_csv()
    # the same from the Controller (the string form of x0 too), which stays as it was
    V, H = c.value.copy(), c.obstacle.copy()
    sim2 = c.simulate(",".join(map(repr, x.tolist())), **kw)
    assert sim2.to_csv() == sim.to_csv()
    assert np.array_equal(c.value, V) and np.array_equal(c.obstacle, H) and c.history == []
    # and the CSV on stdout
    out = cli("simulate", files[key], "--from", ",".join(map(repr, x.tolist())), *args).stdout
    assert out == sim.to_csv()


@pytest.mark.cli
@pytest.mark.parametrize("key,args,kw", [
    ("uav", ["--runs", "40", "--seed", "5"], dict(runs=40, seed=5)),
    ("uav", ["--runs", "30", "--seed", "6", "--inject", "2:px=0.3:0.5", "--inject-mode",
             "optimal", "--inject", "4:pz=1.4:1.6"],
     dict(runs=30, seed=6, inject={2: "px=0.3:0.5", 4: {"pz": [1.4, 1.6]}},
          inject_mode="optimal")),
    ("dcdc", ["--runs", "25", "--seed", "7", "--steps", "30"], dict(runs=25, seed=7, steps=30)),
], ids=["monte-carlo", "inject", "safety"])
def test_simulate_monte_carlo_equals_the_command_line(files, tmp_path, key, args, kw):
    csv_cli = tmp_path / "cli.csv"
    rep_cli = cli_json("simulate", files[key], *args, "-o", csv_cli, "--json")
    sim = symctl.simulate(symctl.open_controller(files[key]), **kw)
    assert untimed(rep_cli) == untimed(dict(sim.report))
    if "inject" in kw:
        assert set(sim.report["warm_up_s"]) == {"kernels", "controller", "total"}
    csv_api = tmp_path / "api.csv"
    sim.to_csv(csv_api)
    assert csv_cli.read_bytes() == csv_api.read_bytes()
    assert sim.runs == kw["runs"] and sim.outcome.shape == (kw["runs"],)


@pytest.mark.cli
def test_simulate_persist_equals_the_command_line(files, tmp_path):
    a, b = copy_of(files["uav"], tmp_path, "a.h5"), copy_of(files["uav"], tmp_path, "b.h5")
    c = symctl.open_controller(a)
    x = ",".join(map(repr, winning_point(c, 3).tolist()))
    rep_cli = cli_json("simulate", a, "--from", x, "--seed", "1", "--inject",
                       "2:px=0.3:0.5,py=0.3:0.5", "--persist", "--json")
    sim = symctl.simulate(b, x, seed=1, inject=["2:px=0.3:0.5,py=0.3:0.5"], persist=True)
    assert untimed(rep_cli) == untimed(dict(sim.report))
    same_file(a, b)
    assert len(symctl.open_controller(b).history) == 1


def test_simulate_arrays_against_the_report(files):
    c = symctl.open_controller(files["uav"])
    sim = symctl.simulate(c, runs=20, seed=9)
    T1, M, d = sim.states.shape
    assert sim.inputs.shape == (T1 - 1, M, len(c.input_names)) and sim.cells.shape == (T1, M)
    assert np.allclose(sim.t, np.arange(T1) * c.spec.tau)
    reached = sim.outcome == "target"
    assert int(reached.sum()) == sim.report["reached"]
    for r in range(M):
        tr = sim.trajectory(r)
        assert tr.shape == (sim.steps[r] + 1, d) and np.all(np.isfinite(tr))
        # each recorded cell is the cell of the recorded state
        assert np.array_equal(sim.cells[: sim.steps[r] + 1, r], c.cell_of(tr))
        # every applied input is the controller's input at the state (no measurement error)
        u = sim.inputs[: sim.steps[r], r]
        assert np.array_equal(u, c.input_at(tr[:-1]))
    # the guarantee: a run that reaches the target costs at most V of its first cell
    assert np.all(sim.cost[reached] <= sim.bound[reached] + 1e-9)


def test_simulate_errors(files):
    c = symctl.open_controller(files["uav"])
    with pytest.raises(InputError, match="exactly one of x0"):
        symctl.simulate(c)
    with pytest.raises(InputError, match="exactly one of x0"):
        symctl.simulate(c, [0, 0, 0], runs=3)
    with pytest.raises(InputError, match="x0 has shape"):
        symctl.simulate(c, [0.0, 0.0])
    with pytest.raises(InputError, match="not winning"):
        symctl.simulate(c, c.cell_centers([int(np.flatnonzero(c.input == -1)[0])])[0])
    with pytest.raises(InputError, match="finite system"):
        symctl.simulate(files["fig3"], runs=2)
    with pytest.raises(InputError, match="persist"):
        symctl.synthesize(files["spec-base"]).simulate(runs=2, persist=True,
                                                       inject=[(1, "px=0.3:0.5")])
    with pytest.raises(InputError, match="step must be an integer"):
        c.simulate(runs=2, inject=[(-1, "px=0.3:0.5")])
    with pytest.raises(InputError, match="runs must be"):
        c.simulate(runs=0)


# ---------------------------------------------------------------- recognize, plan_mission
@pytest.fixture(scope="module")
def flight(files, tmp_path_factory):
    """The CSV of a flight towards A, every third row blanked out (gaps)."""
    cA = symctl.open_controller(files["A"])
    x = np.array([0.0, 0.0, 0.0])
    sim = cA.simulate(x, seed=1, steps=25)
    lines = sim.to_csv().splitlines()
    rows = [lines[0]]
    for i, ln in enumerate(lines[1:], start=1):
        parts = ln.split(",")
        if i % 3 == 0:
            parts[2:5] = ["", "", ""]  # px, py, pz
        rows.append(",".join(parts))
    p = tmp_path_factory.mktemp("flight") / "flight.csv"
    p.write_text("\n".join(rows) + "\n")
    return p


@pytest.mark.cli
@pytest.mark.parametrize("extra,kw", [([], {}), (["--kappa", "0.3", "--beta", "2"],
                                                 dict(kappa=0.3, beta=2.0))],
                         ids=["defaults", "kappa-beta"])
def test_recognize_equals_the_command_line(files, flight, extra, kw):
    cands = {n: files[n if n != "base" else "uav"] for n in ("A", "B", "base")}
    args = [a for n, p in cands.items() for a in ("--candidate", f"{n}={p}")]
    lines = [json.loads(ln) for ln in cli("recognize", flight, *args, *extra).stdout.splitlines()]
    res = symctl.recognize(cands, flight, **kw)
    assert lines[:-1] == res.steps and lines[-1] == dict(res.report)
    assert res.report["final"] is True and res.inferred == "A"
    # from stdin, and from arrays (the same rows and times)
    lines2 = [json.loads(ln) for ln in cli("recognize", "-", *args, *extra,
                                           stdin=flight.read_text()).stdout.splitlines()]
    assert lines2 == lines
    from symctl.userinput import read_observations

    t, obs = read_observations(flight.read_text(), ["px", "py", "pz"], "x")
    res2 = symctl.recognize({n: symctl.open_controller(p) for n, p in cands.items()}, obs,
                            times=t, **kw)
    assert res2.steps == res.steps
    # the arrays follow the rows
    K = len(res.names)
    assert res.posterior.shape == (len(res.steps), K) and res.names == ("A", "B", "base")
    assert np.array_equal(res.observed, ~np.isnan(obs).any(axis=1))
    for i, s in enumerate(res.steps):
        for k, n in enumerate(res.names):
            assert res.posterior[i, k] == s["posterior"].get(n, 0.0)
            assert res.consistent[i, k] == (n in s["consistent"])


def test_recognize_errors(files):
    cands = {"A": files["A"], "B": files["B"]}
    for kw, needle in [(dict(kappa=0), "kappa must be"), (dict(beta=-1), "beta must be"),
                       (dict(horizon=0), "horizon must be")]:
        with pytest.raises(InputError, match=needle):
            symctl.recognize(cands, np.zeros((3, 3)), **kw)
    with pytest.raises(InputError, match=r"expected an array \(T, 3\)"):
        symctl.recognize(cands, np.zeros((3, 2)))
    with pytest.raises(InputError, match="safety controller"):
        symctl.recognize({"A": files["A"], "S": files["dcdc"]}, np.zeros((3, 3)))
    with pytest.raises(InputError, match="missing column"):
        symctl.recognize(cands, "t,px,py\n0,0,0\n")


@pytest.mark.cli
@pytest.mark.parametrize("position,remaining,end", [
    ("0,0,0", "A,B", "base"), ("1.5,1.5,1.5", "B,A", None), ("0.5,0.5,0.5", "", "base"),
    ("1.3,1.3,0.5", "A", None),
])
def test_plan_mission_equals_the_command_line(files, position, remaining, end):
    ctrls = {"A": files["A"], "B": files["B"], "base": files["uav"]}
    args = [a for n, p in ctrls.items() for a in ("--controller", f"{n}={p}")]
    args += ["--position", position, "--remaining", remaining] + (["--end", end] if end else [])
    rep_cli = cli_json("mission-plan", *args, "--json")
    rep_api = symctl.plan_mission(ctrls, position, remaining, end)
    assert rep_cli == dict(rep_api)
    # the same from arrays and lists
    x = np.array([float(v) for v in position.split(",")])
    names = [r for r in remaining.split(",") if r]
    assert dict(symctl.plan_mission({n: symctl.open_controller(p) for n, p in ctrls.items()},
                                    x, names, end)) == rep_cli
    # its cost adds up the legs, each a value look-up
    assert rep_api.cost == pytest.approx(sum(leg["cost"] for leg in rep_api.legs))
    if rep_api.legs:
        first = rep_api.legs[0]
        assert first["cost"] == symctl.open_controller(ctrls[first["to"]]).value_at(x)


def test_plan_mission_errors(files):
    ctrls = {"A": files["A"], "B": files["B"]}
    with pytest.raises(InputError, match="unknown target 'C'"):
        symctl.plan_mission(ctrls, [0, 0, 0], ["C"])
    with pytest.raises(InputError, match="outside the domain"):
        symctl.plan_mission(ctrls, [9, 9, 9], ["A"])
    with pytest.raises(InputError, match="position has shape"):
        symctl.plan_mission(ctrls, [0, 0], ["A"])
    with pytest.raises(InputError, match="mapping name"):
        symctl.plan_mission([files["A"]], [0, 0, 0], ["A"])


# ---------------------------------------------------------------- arrays and look-ups
def _oracle_cell(c, x):
    """Row-major flat index of the half-open cell holding ``x`` (the upper
    face belongs to the last cell), -1 outside: from the grid's definition."""
    j = np.floor((np.asarray(x) - c.lower) / c.width).astype(np.int64)
    j = np.where(np.asarray(x) == c.upper, c.counts - 1, j)
    if np.any(j < 0) or np.any(j >= c.counts):
        return -1
    flat = 0
    for i in range(len(j)):
        flat = flat * int(c.counts[i]) + int(j[i])
    return flat


@pytest.mark.parametrize("key", ["uav", "dcdc", "noisy"])
def test_lookups_against_the_grid_definition(files, key):
    c = symctl.open_controller(files[key])
    rng = np.random.default_rng(0)
    span = c.upper - c.lower
    X = c.lower - 0.1 * span + rng.random((400, len(c.state_names))) * 1.2 * span
    cells = c.cell_of(X)
    for x, cell in zip(X, cells):
        want = _oracle_cell(c, x)
        assert cell == want == c.cell_of(x)
        u = c.input[want] if want >= 0 else -1
        assert c.symbol_at(x) == u
        assert c.value_at(x) == (c.value[want] if want >= 0 else np.inf)
        ux = c.input_at(x)
        if u >= 0:
            assert np.array_equal(ux, c.inputs[u])
        else:
            assert np.all(np.isnan(ux))
        if c.objective == "safety":
            assert np.array_equal(c.allowed_at(x), c.allowed[want] if want >= 0 else
                                  np.zeros(c.n_inputs, bool))
            # the input applied is the first allowed one
            assert u == (int(np.argmax(c.allowed[want])) if want >= 0 and c.allowed[want].any()
                         else -1)
    assert np.array_equal(c.value_at(X), [c.value_at(x) for x in X])
    assert c.input_at(X).shape == (len(X), c.inputs.shape[1])


def test_grid_helpers_against_the_grid_definition(files):
    c = symctl.open_controller(files["uav"])
    G = c.as_grid(np.arange(c.n_cells))
    assert G.shape == c.shape == tuple(c.counts)
    rng = np.random.default_rng(1)
    for _ in range(50):
        j = tuple(int(rng.integers(0, n)) for n in c.counts)
        flat = (j[0] * c.counts[1] + j[1]) * c.counts[2] + j[2]
        assert G[j] == flat
        centre = c.cell_centers([flat])[0]
        assert np.allclose(centre, c.lower + (np.array(j) + 0.5) * c.width)
        assert np.allclose(centre, [c.axes[i][j[i]] for i in range(3)])
        assert c.cell_of(centre) == flat
        assert [c.axis_index(n, centre[i]) for i, n in enumerate(c.state_names)] == list(j)
    assert c.cell_centers().shape == (c.n_cells, 3)
    assert c.winning.sum() == c.info()["winning_cells"]
    assert c.as_grid(c.winning)[:, :, c.axis_index("pz", 0.0)].shape == (20, 20)
    with pytest.raises(InputError, match="outside the domain"):
        c.axis_index("px", 5.0)
    with pytest.raises(InputError, match="unknown state"):
        c.axis_index("qx", 0.0)


def test_finite_controller_lookups(files):
    c = symctl.open_controller(files["fig3"])
    assert c.kind == "finite" and c.inputs is None and c.counts is None
    assert c.shape == (c.n_cells,)
    for i, n in enumerate(c.state_names):
        assert c.cell_of(n) == i
        assert c.value_at(n) == c.value[i] and c.symbol_at(n) == c.input[i]
    assert np.array_equal(c.value_at(list(c.state_names)), c.value)
    with pytest.raises(InputError, match="finite system"):
        c.input_at(0)
    with pytest.raises(InputError, match="unknown state"):
        c.cell_of("nope")


def test_safety_controller_arrays(files):
    c = symctl.open_controller(files["dcdc"])
    assert c.objective == "safety" and c.allowed.shape == (c.n_cells, c.n_inputs)
    assert c.allowed.dtype == bool and c.safe.dtype == bool
    assert np.array_equal(c.winning, c.allowed.any(axis=1))
    assert np.array_equal(c.value, np.where(c.winning, 0.0, np.inf))
    assert not np.any(c.winning & ~c.safe)
    r = symctl.open_controller(files["uav"])
    assert r.allowed is None and r.safe is None
    with pytest.raises(InputError, match="reach-avoid"):
        r.allowed_at([0, 0, 0])


def test_dtypes_and_shapes_as_documented(files):
    c = symctl.open_controller(files["uav"])
    N, nu = c.n_cells, c.n_inputs
    assert (c.value.dtype, c.value.shape) == (np.float64, (N,))
    assert (c.input.dtype, c.input.shape) == (np.int32, (N,))
    for a in (c.winning, c.target, c.obstacle):
        assert (a.dtype, a.shape) == (bool, (N,))
    assert (c.inputs.dtype, c.inputs.shape) == (np.float64, (nu, 3))
    assert c.counts.dtype == np.int64 and c.periodic.dtype == bool
    assert c.lower.dtype == c.upper.dtype == c.width.dtype == np.float64
    assert isinstance(c.cell_of([0, 0, 0]), int) and c.cell_of(np.zeros((2, 3))).dtype == np.int64
    assert isinstance(c.value_at([0, 0, 0]), float) and isinstance(c.symbol_at([0, 0, 0]), int)
