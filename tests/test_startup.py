"""Start-up of the command line: each command imports only what it runs.

``symctl --version``, ``--help`` and the commands that only read a file must
not load numba (importing it costs about a third of a second, loading the
first compiled kernel as much again); the subcommand modules are imported
lazily by the click group (``symctl.cli.main.LazyGroup``).  Every check runs
the command line (``run()``) in a fresh interpreter and inspects ``sys.modules`` afterwards.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.cli

#: Run symctl's command line (``run()``) with argv, then report the loaded modules on stdout
#: after a marker line (the command's own output comes first).
PROBE = """\
import json, sys
sys.argv = ["symctl"] + json.loads(sys.argv[1])
from symctl.cli.main import run
code = run()  # main() = fast_exit(run()) would end the process here
print("@@MODULES@@")
print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def probe(*args):
    r = subprocess.run([sys.executable, "-c", PROBE, json.dumps(list(map(str, args)))],
                       capture_output=True, text=True, timeout=300)
    assert "@@MODULES@@" in r.stdout, (r.stdout, r.stderr)
    out, tail = r.stdout.split("@@MODULES@@\n", 1)
    d = json.loads(tail)
    return d["code"], set(d["modules"]), out, r.stderr


def loaded(mods, top):
    return sorted(m for m in mods if m == top or m.startswith(top + "."))


@pytest.fixture(scope="module")
def small_controller(tmp_path_factory):
    """A controller file written in this process (numba may load here: the
    probes below run in fresh interpreters)."""
    from symctl.artifact import save
    from symctl.spec import load_spec
    from symctl.synthesis import synthesize

    from conftest import TINY

    spec = load_spec(TINY / "uav-small.yaml")
    art = synthesize(spec)[0]
    p = tmp_path_factory.mktemp("startup") / "c.h5"
    save(p, art)
    return p


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["-h"]],
                         ids=["version", "help", "h"])
def test_version_and_help_import_neither_numpy_nor_numba(args):
    code, mods, out, err = probe(*args)
    assert code == 0, err
    assert "symctl" in out
    assert not loaded(mods, "numba"), loaded(mods, "numba")[:5]
    assert not loaded(mods, "numpy") and not loaded(mods, "h5py")
    # no subcommand module was imported to list the commands
    assert not [m for m in mods if m.startswith("symctl.cli.") and m != "symctl.cli.main"]


def test_help_lists_every_command_with_its_short_help():
    from symctl.cli.main import COMMANDS

    code, mods, out, _ = probe("--help")
    assert code == 0
    for name, (_, short) in COMMANDS.items():
        line = next((ln for ln in out.splitlines() if ln.strip().startswith(name + " ")), None)
        assert line is not None, f"{name} is not listed:\n{out}"
        assert short.split()[0] in line


def test_every_registered_command_is_in_the_lazy_table():
    """Importing every subcommand module registers exactly the commands of
    COMMANDS, each from the module the table names."""
    import importlib

    from symctl.cli.main import COMMANDS, cli

    for name, (mod, _) in COMMANDS.items():
        importlib.import_module(f"symctl.cli.{mod}")
        cmd = cli.commands.get(name)
        assert cmd is not None, f"symctl.cli.{mod} does not define {name!r}"
        assert cmd.callback.__module__ == f"symctl.cli.{mod}"
    assert set(cli.commands) == set(COMMANDS)


@pytest.mark.parametrize("name", ["info", "verify"])
def test_reading_commands_do_not_import_numba(small_controller, name):
    code, mods, out, err = probe(name, small_controller)
    assert code == 0, err
    assert out.strip()
    assert not loaded(mods, "numba"), loaded(mods, "numba")[:5]
    assert not loaded(mods, "symctl.kernels") and "symctl.rowsets" not in mods
    assert "symctl.cli.info" in mods if name == "info" else "symctl.cli.verify" in mods


def test_info_json_does_not_import_numba(small_controller):
    code, mods, out, err = probe("info", small_controller, "--json")
    assert code == 0, err
    assert json.loads(out)["cells"] > 0
    assert not loaded(mods, "numba")


@pytest.mark.parametrize("name", ["synthesize", "info", "verify", "insert-obstacle", "simulate",
                                  "recognize", "mission-plan", "mission-run"])
def test_command_help_does_not_import_numba(name):
    code, mods, out, err = probe(name, "--help")
    assert code == 0, err
    assert f"symctl {name}" in out
    assert not loaded(mods, "numba"), (name, loaded(mods, "numba")[:5])


def test_small_stopgap_insertion_does_not_import_numba(small_controller, tmp_path):
    """A small insertion runs Alg. 1 on numpy alone (symctl.insertion's
    numpy waves): no kernel is loaded."""
    import shutil

    p = tmp_path / "c.h5"
    shutil.copy(small_controller, p)
    code, mods, out, err = probe("insert-obstacle", p, "--box", "px=0.3:0.5,py=0.3:0.5,pz=0.3:0.5",
                                 "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["obstacle_cells"] > 0
    assert not loaded(mods, "numba"), loaded(mods, "numba")[:5]


def test_mission_plan_and_simulate_do_not_import_numba(small_controller):
    """Value look-ups and closed-loop runs on the ODE are numpy: no kernel."""
    from symctl import artifact

    a = artifact.load(small_controller)
    c = int(next(i for i in range(a.n_cells) if a.controller.input[i] >= 0))
    x = ",".join(f"{v:g}" for v in a.grid.centers([c])[:, 0])
    for args in (["mission-plan", "--controller", f"A={small_controller}", "--controller",
                  f"B={small_controller}", "--position", x, "--remaining", "A,B"],
                 ["simulate", small_controller, "--from", x, "--steps", "20", "--json"]):
        code, mods, out, err = probe(*args)
        assert code == 0, err
        assert not loaded(mods, "numba"), (args[0], loaded(mods, "numba")[:5])
