"""Text outputs written whole or not at all (symctl/outputs.py): the CSV of
``symctl simulate -o`` and the files of ``symctl mission-run -o``.  A
failure at any point of the writing leaves every target as it was, and no
temporary behind."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import symctl
from symctl.errors import OutputError
from symctl.outputs import write_all

ROOT = Path(__file__).resolve().parent.parent
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")


class Boom(Exception):
    pass


def _listing(d):
    return sorted(p.name for p in Path(d).iterdir())


def test_a_file_failing_midway_keeps_the_old_one(tmp_path):
    out = tmp_path / "run.csv"
    out.write_text("old\n")
    for exc in (Boom, KeyboardInterrupt):
        def half(fh, exc=exc):
            fh.write("new, half of it")
            fh.flush()
            raise exc()

        with pytest.raises(exc):
            write_all({out: half})
        assert out.read_text() == "old\n"
        assert _listing(tmp_path) == ["run.csv"]
    write_all({out: lambda fh: fh.write("new\n")})
    assert out.read_text() == "new\n" and _listing(tmp_path) == ["run.csv"]


def test_an_os_error_is_an_output_error_naming_the_target(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputError, match=f"cannot write {tmp_path / 'd'}"):
        write_all({tmp_path / "d": lambda fh: fh.write("x")})  # (a directory is not replaced)
    assert _listing(tmp_path) == ["d"] and _listing(tmp_path / "d") == []


def test_write_all_renames_nothing_until_every_file_is_written(tmp_path):
    (tmp_path / "a.json").write_text("old a")

    def fail(fh):
        fh.write("partial")
        raise Boom()

    with pytest.raises(Boom):
        write_all({tmp_path / "a.json": lambda fh: fh.write("new a"),
                   tmp_path / "b.json": lambda fh: fh.write("new b"),
                   tmp_path / "c.json": fail})
    assert (tmp_path / "a.json").read_text() == "old a"
    assert _listing(tmp_path) == ["a.json"]
    write_all({tmp_path / "a.json": lambda fh: fh.write("new a"),
               tmp_path / "b.json": lambda fh: fh.write("new b")})
    assert (tmp_path / "a.json").read_text() == "new a"
    assert _listing(tmp_path) == ["a.json", "b.json"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctl") / "demo.h5"
    r = subprocess.run([SYMCTL, "synthesize", str(ROOT / "specs/tiny/demo.yaml"), "-o", str(out),
                        "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


def test_simulation_csv_failing_midway_keeps_the_old_file(demo, tmp_path, monkeypatch):
    sim = symctl.simulate(str(demo), x0=[1.0, 1.0, 0.0], steps=20)
    out = tmp_path / "run.csv"
    out.write_text("the old run\n")
    real = symctl.Simulation._write_csv

    def half(self, fh):
        real(self, fh)
        raise Boom()

    monkeypatch.setattr(symctl.Simulation, "_write_csv", half)
    with pytest.raises(Boom):
        sim.to_csv(out)
    assert out.read_text() == "the old run\n" and _listing(tmp_path) == ["run.csv"]
    monkeypatch.setattr(symctl.Simulation, "_write_csv", real)
    sim.to_csv(out)
    assert out.read_text() == sim.to_csv()


def test_mission_run_files_all_or_none(tmp_path, monkeypatch):
    run = symctl.api.MissionRun({"events": [{"step": 0, "event": "start"}],
                                 "summary": {"steps": 1}, "flown": {"A": np.zeros((2, 3))},
                                 "predicted": [{"uav": "A"}]})
    d = tmp_path / "mission"
    real = json.dump
    calls = []

    def dump(obj, fh, **kw):
        calls.append(obj)
        if obj is run.summary:  # (the last file)
            raise Boom()
        return real(obj, fh, **kw)

    monkeypatch.setattr(json, "dump", dump)
    with pytest.raises(Boom):
        run.save(d)
    assert calls and _listing(d) == []
    monkeypatch.setattr(json, "dump", real)
    run.save(d)
    assert _listing(d) == ["events.jsonl", "flown-A.csv", "predicted.json", "summary.json"]
    assert json.loads((d / "summary.json").read_text()) == {"steps": 1}


@pytest.mark.cli
def test_simulate_output_that_cannot_be_written_exits_3(demo, tmp_path):
    # a directory where the CSV should go: exit 3, one line, the directory as
    # it was and no temporary left beside it
    target = tmp_path / "run.csv"
    target.mkdir()
    r = subprocess.run([SYMCTL, "simulate", str(demo), "--from", "1,1,0", "--steps", "20", "-o",
                        str(target)], capture_output=True, text=True)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 3, r.stderr
    assert len(lines) == 1 and lines[0].startswith("symctl: error:") and "cannot write" in lines[0]
    assert "Traceback" not in r.stderr
    assert _listing(tmp_path) == ["run.csv"] and _listing(target) == []
