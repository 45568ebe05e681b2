"""`symctl insert-obstacle` and `symctl verify` through the real command line:
crash safety, locking, bad input, history."""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error

from symctl import artifact
from symctl.verification import verify

SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")

SPEC = """\
symctl: 1
name: cli-insert
states:
  - {name: x1, lower: 0, upper: 4, width: 0.1}
  - {name: x2, lower: 0, upper: 4, width: 0.1}
inputs:
  - {name: u1, values: [-1, 0, 1]}
  - {name: u2, values: [-1, 0, 1]}
sampling_time: 0.15
dynamics:
  x1: u1
  x2: u2
disturbance: {x1: 0.02, x2: 0.02}
growth_bound: {}
target:
  - {x1: [3, 4], x2: [3, 4]}
obstacles:
  - {x1: [1.5, 1.7], x2: [0, 2.5]}
"""


def run(*args, **kw):
    return subprocess.run([SYMCTL, *args], capture_output=True, text=True, **kw)


def sha(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


@pytest.fixture(scope="module")
def base_controller(tmp_path_factory):
    d = tmp_path_factory.mktemp("ctrl")
    spec = d / "spec.yaml"
    spec.write_text(SPEC)
    out = d / "base.h5"
    r = run("synthesize", str(spec), "-o", str(out), "-q")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture
def ctrl(base_controller, tmp_path):
    p = tmp_path / "c.h5"
    shutil.copy(base_controller, p)
    return p


def same_controller(path, ref):
    a = artifact.load(path)
    return (np.array_equal(a.controller.input, ref.controller.input)
            and np.array_equal(a.controller.value, ref.controller.value)
            and np.array_equal(a.obstacle, ref.obstacle) and a.history == ref.history)


@pytest.mark.cli
@pytest.mark.parametrize("mode", ["stopgap", "optimal"])
def test_insert_then_verify(ctrl, mode):
    before = artifact.load(ctrl)
    r = run("insert-obstacle", str(ctrl), "--box", "x1=2.4:2.6,x2=2.6:3.2", "--mode", mode,
            "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("newly_forbidden", "switched", "lost_symbol", "seconds", "obstacle_cells"):
        assert k in d
    assert d["obstacle_cells"] > 0
    after = artifact.load(ctrl)
    assert after.obstacle.sum() == before.obstacle.sum() + d["obstacle_cells"]
    assert len(after.history) == 1 and after.history[0]["mode"] == mode
    assert after.optimal == (mode == "optimal")
    v = run("verify", str(ctrl), "--json", "-q")
    assert v.returncode == 0, v.stdout
    assert json.loads(v.stdout)["ok"]
    info = json.loads(run("info", str(ctrl), "--json").stdout)
    assert info["insertions"][0]["boxes"] == [{"x1": [2.4, 2.6], "x2": [2.6, 3.2]}]
    text = run("info", str(ctrl)).stdout
    assert "insertions      1" in text


@pytest.mark.cli
def test_boxes_from_yaml_file_and_positional_form(ctrl, tmp_path):
    f = tmp_path / "boxes.yaml"
    f.write_text("- {x1: [2.4, 2.6], x2: [2.6, 3.2]}\n- {x1: [0.4, 0.6]}\n")
    r = run("insert-obstacle", str(ctrl), "--boxes", str(f), "--box", "0.1:0.2,R", "--json")
    assert r.returncode == 0, r.stderr
    a = artifact.load(ctrl)
    assert len(a.history[0]["boxes"]) == 3


@pytest.mark.cli
def test_dry_run_leaves_the_file_alone(ctrl):
    h = sha(ctrl)
    r = run("insert-obstacle", str(ctrl), "--box", "x1=2.4:2.6", "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["dry_run"] is True
    assert sha(ctrl) == h


@pytest.mark.cli
@pytest.mark.parametrize("args, needle", [
    (["--box", "x1=1:2,x2=1:2,x3=0:1"], "unknown state"),
    (["--box", "1:2,1:2,0:1"], "3 intervals"),
    (["--box", "x1=2:1"], "lower bound"),
    (["--box", "x1=7:9"], "outside the domain"),
    (["--box", "x1=a:b"], "not a number"),
    (["--box", "x1=1"], "not an interval"),
    (["--state", "3"], "finite systems"),
    ([], "no obstacle"),
    (["--mode", "fast", "--box", "x1=1:2"], "fast"),
])
def test_bad_boxes_exit_2_and_leave_the_file_untouched(ctrl, args, needle):
    h = sha(ctrl)
    r = run("insert-obstacle", str(ctrl), *args)
    assert_one_line_error(r, 2, needle)
    assert sha(ctrl) == h


@pytest.mark.cli
def test_bad_files_exit_2(ctrl, tmp_path):
    missing = tmp_path / "missing.h5"
    r = run("insert-obstacle", str(missing), "--box", "x1=1:2")
    assert r.returncode == 2 and "no such file" in r.stderr
    # read-only
    ro = tmp_path / "ro.h5"
    shutil.copy(ctrl, ro)
    os.chmod(ro, 0o444)
    h = sha(ro)
    r = run("insert-obstacle", str(ro), "--box", "x1=2.4:2.6")
    assert r.returncode == 2 and "read-only" in r.stderr, r.stderr
    assert sha(ro) == h
    # foreign HDF5
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["data"] = np.arange(3)
    h = sha(foreign)
    r = run("insert-obstacle", str(foreign), "--box", "x1=1:2")
    assert r.returncode == 2 and "not a symctl controller" in r.stderr
    assert sha(foreign) == h
    # newer major version
    newer = tmp_path / "newer.h5"
    shutil.copy(ctrl, newer)
    with h5py.File(newer, "r+") as f:
        f.attrs["format_major"] = 99
    h = sha(newer)
    r = run("insert-obstacle", str(newer), "--box", "x1=2.4:2.6")
    assert r.returncode == 2 and "newer" in r.stderr
    assert sha(newer) == h
    # not HDF5 at all
    text = tmp_path / "text.h5"
    text.write_text("hello\n")
    r = run("insert-obstacle", str(text), "--box", "x1=1:2")
    assert r.returncode == 2 and "not an HDF5 file" in r.stderr


@pytest.mark.cli
def test_second_writer_fails_with_a_clear_message(ctrl):
    h = sha(ctrl)
    with artifact.locked(ctrl):
        t = time.monotonic()
        r = run("insert-obstacle", str(ctrl), "--box", "x1=2.4:2.6", "--lock-timeout", "0.5")
        assert time.monotonic() - t >= 0.5
    assert r.returncode == 2
    assert "another symctl process is writing" in r.stderr
    assert sha(ctrl) == h


@pytest.mark.cli
def test_two_concurrent_writers_serialize(ctrl):
    """Both patches land, one after the other: the file records both and
    holds both obstacles.  The two writers are made to contend: the test
    holds the writer lock while they start, so both wait for it and go when
    it is released."""
    boxes = ("x1=2.4:2.6,x2=2.6:3.2", "x1=0.4:0.6,x2=0.4:0.6")
    with artifact.locked(ctrl):
        procs = [subprocess.Popen([SYMCTL, "insert-obstacle", str(ctrl), "--box", box],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for box in boxes]
        time.sleep(2.0)  # (past their start-up: both wait on the lock)
        assert all(p.poll() is None for p in procs)
    for p in procs:
        p.wait(timeout=120)
        assert p.returncode == 0, p.stderr.read()
    a = artifact.load(ctrl)
    assert len(a.history) == 2
    from symctl.insertion import obstacle_cells
    from symctl.userinput import to_boxes

    for box in boxes:
        assert a.obstacle[obstacle_cells(a, to_boxes([box], a.state_names, "box"))].all()
    assert verify(a).ok


@pytest.mark.cli
@pytest.mark.slow
def test_kill_at_random_moments_leaves_old_or_new(ctrl, tmp_path):
    """SIGKILL at random moments of a patch (loading and locking included;
    the points of the write itself: the test above): the file opens,
    verifies and is exactly the old or exactly the new controller."""
    box = ["--box", "x1=2.4:2.6,x2=2.6:3.2", "--mode", "optimal"]
    old = artifact.load(ctrl)
    ref = tmp_path / "ref.h5"
    shutil.copy(ctrl, ref)
    t0 = time.monotonic()
    assert run("insert-obstacle", str(ref), *box).returncode == 0
    duration = time.monotonic() - t0
    new = artifact.load(ref)
    rng = random.Random(1234)
    outcomes = {"old": 0, "new": 0}
    n = 24
    for i in range(n):
        p = tmp_path / f"k{i}.h5"
        shutil.copy(ctrl, p)
        # most kills late in the run, where the file is written
        delay = duration * (rng.uniform(0.6, 1.05) if i % 4 else rng.uniform(0.0, 1.0))
        proc = subprocess.Popen([SYMCTL, "insert-obstacle", str(p), *box],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        a = artifact.load(p)
        assert verify(a).ok
        if same_controller(p, old):
            outcomes["old"] += 1
        else:
            assert np.array_equal(a.controller.input, new.controller.input)
            assert np.array_equal(a.controller.value, new.controller.value)
            assert np.array_equal(a.obstacle, new.obstacle)
            outcomes["new"] += 1
        if i % 8 == 0:
            # a later writer removes the killed writer's temp file and succeeds
            assert run("insert-obstacle", str(p), "--box", "x1=0.4:0.6", "-q").returncode == 0
            assert not [f for f in os.listdir(tmp_path) if f.startswith(f".k{i}.h5.tmp-")]


#: Runs ``symctl`` with a SIGKILL of itself at one point of the patched
#: file's writing (``KILL_AT``): while the datasets are laid out, before the
#: compressed chunks are written, before the temp file's fsync, before the
#: rename, right after the rename; or (``enospc``) with a full disk at the
#: rename.
_KILL_LAUNCHER = """
import os, signal, sys
import symctl.artifact as A

def die(*_):
    os.kill(os.getpid(), signal.SIGKILL)

at = os.environ["KILL_AT"]
if at == "datasets":
    real_ds, n = A._ds, [0]
    def ds(*a, **k):
        n[0] += 1
        if n[0] == 4:
            die()
        return real_ds(*a, **k)
    A._ds = ds
elif at == "chunks":
    A.write_chunks = die
elif at == "before-fsync":
    os.fsync = die
elif at == "before-replace":
    os.replace = die
elif at == "enospc":
    def full(*_):
        raise OSError(28, "No space left on device")
    os.replace = full
elif at == "after-replace":
    real_replace = os.replace
    def rep(a, b):
        real_replace(a, b)
        die()
    os.replace = rep
from symctl.cli.main import main
sys.argv[0] = "symctl"
main()
"""


@pytest.mark.cli
@pytest.mark.parametrize("at", ["datasets", "chunks", "before-fsync", "before-replace",
                                "after-replace"])
def test_kill_at_each_point_of_the_write_leaves_old_or_new(ctrl, tmp_path, at):
    """SIGKILL at each point of a patch's write, deterministically: up to the
    rename the file is the old controller, bit for bit, and the killed
    writer's temp file lies beside it until the next writer removes it; from
    the rename on it is the new controller (the one an uninterrupted run
    writes), history included."""
    box = ["--box", "x1=2.4:2.6,x2=2.6:3.2", "--mode", "optimal", "-q"]
    before = sha(ctrl)
    old = artifact.load(ctrl)
    ref = tmp_path / "ref.h5"
    shutil.copy(ctrl, ref)
    assert run("insert-obstacle", str(ref), *box).returncode == 0
    new = artifact.load(ref)
    r = subprocess.run([sys.executable, "-c", _KILL_LAUNCHER, "insert-obstacle", str(ctrl), *box],
                       capture_output=True, text=True, env=dict(os.environ, KILL_AT=at))
    assert r.returncode == -signal.SIGKILL, (r.returncode, r.stderr)
    temps = [f for f in os.listdir(ctrl.parent) if f.startswith(".c.h5.tmp-")]
    a = artifact.load(ctrl)
    assert verify(a).ok
    if at == "after-replace":
        assert not temps
        assert np.array_equal(a.controller.input, new.controller.input)
        assert np.array_equal(a.controller.value, new.controller.value)
        assert np.array_equal(a.obstacle, new.obstacle)
        assert len(a.history) == len(old.history) + 1 == len(new.history)
    else:
        assert sha(ctrl) == before and same_controller(ctrl, old)
        assert len(temps) == 1, temps
        # the next writer removes the killed writer's temp file and succeeds
        assert run("insert-obstacle", str(ctrl), *box).returncode == 0
        assert not [f for f in os.listdir(ctrl.parent) if f.startswith(".c.h5.tmp-")]
        b = artifact.load(ctrl)
        assert np.array_equal(b.controller.input, new.controller.input)
        assert np.array_equal(b.controller.value, new.controller.value)


@pytest.mark.cli
def test_a_write_error_exits_3_and_leaves_the_file(ctrl):
    # the disk fills at the rename: exit 3, one line, the old controller bit
    # for bit and no temporary left
    from conftest import assert_one_line_error

    before = sha(ctrl)
    r = subprocess.run([sys.executable, "-c", _KILL_LAUNCHER, "insert-obstacle", str(ctrl),
                        "--box", "x1=2.4:2.6,x2=2.6:3.2"],
                       capture_output=True, text=True, env=dict(os.environ, KILL_AT="enospc"))
    assert_one_line_error(r, 3, "No space left on device")
    assert sha(ctrl) == before
    assert not [f for f in os.listdir(ctrl.parent) if ".tmp-" in f]


def test_failed_write_leaves_the_old_file(ctrl, monkeypatch):
    """A write that fails half-way (disk full, ...) leaves the old file."""
    h = sha(ctrl)
    a = artifact.load(ctrl)
    a.controller.value[:] = 1.0

    def boom(f, art):
        f.create_dataset("partial", data=np.zeros(10))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(artifact, "_write", boom)
    with pytest.raises(artifact.ArtifactWriteError):
        artifact.save(ctrl, a)
    assert sha(ctrl) == h
    assert not [f for f in os.listdir(os.path.dirname(ctrl)) if ".tmp-" in f]


@pytest.mark.cli
def test_verify_finds_a_broken_controller(ctrl, tmp_path):
    bad = tmp_path / "bad.h5"
    a = artifact.load(ctrl)
    # give a winning cell an input that may lead into the obstacle
    ab = a.abstraction
    changed = False
    for x in np.flatnonzero(a.controller.input >= 0):
        for u in range(a.n_inputs):
            lo, ext, ok = ab.successor_box(int(x), u)
            if not ok:
                continue
            cells = [int(np.ravel_multi_index(tuple(lo + np.array(o)), tuple(ab.grid.counts)))
                     for o in np.ndindex(*ext)]
            if a.obstacle[cells].any():
                a.controller.input[x] = u
                changed = True
                break
        if changed:
            break
    assert changed
    artifact.save(bad, a)
    r = run("verify", str(bad), "--json", "-q")
    assert r.returncode == 1
    d = json.loads(r.stdout)
    assert not d["ok"] and d["violation_count"] >= 1
    # every engine gives the same report
    for engine in ("kernel", "numpy"):
        r = run("verify", str(bad), "--json", "-q", "--engine", engine)
        assert r.returncode == 1 and json.loads(r.stdout) == d, engine
    r = run("verify", str(bad), "--engine", "fast")
    assert r.returncode == 2 and "fast" in r.stderr and "Traceback" not in r.stderr
    # a wrong value is caught by the Bellman check
    a = artifact.load(ctrl)
    w = np.flatnonzero(np.isfinite(a.controller.value) & (a.controller.input >= 0))[0]
    a.controller.value[w] += 0.5
    artifact.save(bad, a)
    r = run("verify", str(bad), "-q")
    assert r.returncode == 1 and "violations" in r.stdout
