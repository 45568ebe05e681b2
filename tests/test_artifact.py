"""The controller artifact (symctl.artifact): HDF5 roundtrip, atomic writes,
and clear errors on bad files.

Proves:

* ``save`` then ``load`` gives back every array and attribute, for an ODE
  spec and for a finite spec;
* a save leaves no ``.tmp-`` file; a failing save raises
  ``ArtifactWriteError``, removes its temporary file and leaves an existing
  target byte-for-byte untouched;
* ``load`` raises ``ArtifactError`` naming the path and the problem for a
  missing file, a directory, a text file, an empty or truncated file, a
  foreign HDF5 file, a newer major version, a missing or malformed dataset.
"""

import contextlib
import os
import stat

import h5py
import numpy as np
import pytest

from conftest import is_root
from symctl import artifact
from symctl.errors import ArtifactError, ArtifactWriteError
from symctl.spec import load_spec
from symctl.synthesis import synthesize

ODE = """\
symctl: 1
name: tiny-ode
description: a 2-D integrator with a periodic angle, for the artifact tests
kind: ode
states:
  - {name: p, lower: 0, upper: 4, cells: 16}
  - {name: th, lower: -pi, upper: pi, cells: 8, periodic: true}
inputs:
  - {name: v, values: [-1, 0, 1]}
  - {name: w, values: [-1, 1]}
sampling_time: 0.5
dynamics:
  p: v * (1 + 0.1 * cos(th))
  th: w
disturbance: {p: 0.01}
growth_bound:
  p: {th: 0.1 * abs(v)}
target:
  - {p: [3, 4]}
obstacles:
  - {p: [1.4, 1.6], th: [0, 1]}
cost: "1 + 0.1 * p"
"""

FINITE = """\
symctl: 1
name: fig3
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


@pytest.fixture(scope="module")
def ode_artifact():
    art, rep = synthesize(load_spec(ODE))
    assert rep.winning_cells > rep.target_cells, "expected a non-trivial controller"
    return art


@pytest.fixture(scope="module")
def finite_artifact():
    art, _ = synthesize(load_spec(FINITE))
    return art


def _tmp_leftovers(d):
    return [n for n in os.listdir(d) if ".tmp-" in n]


def assert_same(a, b):
    assert b.kind == a.kind and b.name == a.name and b.spec_text == a.spec_text
    assert tuple(b.state_names) == tuple(a.state_names)
    assert tuple(b.input_names) == tuple(a.input_names)
    assert b.optimal == a.optimal and b.history == a.history
    for x, y in [(a.target, b.target), (a.obstacle, b.obstacle),
                 (a.controller.value, b.controller.value),
                 (a.controller.input, b.controller.input)]:
        assert x.shape == y.shape
        np.testing.assert_array_equal(x, y)
        assert y.dtype.kind == x.dtype.kind
    if a.kind == "ode":
        p, q = a.abstraction, b.abstraction
        for name in ("lower", "upper", "counts", "periodic"):
            np.testing.assert_array_equal(getattr(p.grid, name), getattr(q.grid, name))
        for name in ("inputs", "dep_dims", "off_lo", "ext", "valid", "cost_dims", "cost",
                     "radius"):
            x, y = getattr(p, name), getattr(q, name)
            assert x.shape == y.shape, name
            np.testing.assert_array_equal(x, y, err_msg=name)
            assert x.dtype == y.dtype, name
    else:
        s, t = a.system, b.system
        assert (s.n_states, s.n_inputs) == (t.n_states, t.n_inputs)
        for name in ("succ_ptr", "succ", "cost"):
            np.testing.assert_array_equal(getattr(s, name), getattr(t, name), err_msg=name)


# ---------------------------------------------------------------- roundtrip
def test_roundtrip_ode(tmp_path, ode_artifact):
    path = tmp_path / "c.h5"
    artifact.save(path, ode_artifact)
    back = artifact.load(path)
    assert_same(ode_artifact, back)
    assert back.meta["format"] == artifact.FORMAT_NAME
    assert int(back.meta["format_major"]) == artifact.FORMAT_MAJOR
    assert back.spec_sha256 == ode_artifact.spec_sha256
    assert _tmp_leftovers(tmp_path) == []
    # the loaded controller still solves the same problem: re-saving is lossless
    artifact.save(tmp_path / "d.h5", back)
    assert_same(ode_artifact, artifact.load(tmp_path / "d.h5"))


def test_roundtrip_finite(tmp_path, finite_artifact):
    path = tmp_path / "f.h5"
    artifact.save(str(path), finite_artifact)
    back = artifact.load(str(path))
    assert_same(finite_artifact, back)
    assert back.abstraction is None and back.grid is None
    assert back.n_cells == 6 and back.n_inputs == 2
    assert _tmp_leftovers(tmp_path) == []


def test_roundtrip_history_and_flags(tmp_path, ode_artifact):
    import copy

    a = copy.copy(ode_artifact)
    a.history = [{"box": [[0.0, 1.0], [-1.0, 1.0]], "cells": 12, "seconds": 0.5}]
    a.optimal = False
    artifact.save(tmp_path / "h.h5", a)
    back = artifact.load(tmp_path / "h.h5")
    assert back.history == a.history and back.optimal is False


def test_save_replaces_atomically(tmp_path, ode_artifact, finite_artifact):
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    inode = os.stat(path).st_ino
    artifact.save(path, ode_artifact)
    assert os.stat(path).st_ino != inode, "expected a new file renamed over the old one"
    assert artifact.load(path).kind == "ode"
    assert sorted(os.listdir(tmp_path)) == ["c.h5"]


# ---------------------------------------------------------------- failing saves
@pytest.mark.skipif(is_root(), reason="root ignores directory permissions")
def test_save_into_read_only_directory(tmp_path, ode_artifact, finite_artifact):
    d = tmp_path / "ro"
    d.mkdir()
    path = d / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    os.chmod(d, stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(ArtifactWriteError, match="cannot write"):
            artifact.save(path, ode_artifact)
    finally:
        os.chmod(d, stat.S_IRWXU)
    assert path.read_bytes() == before
    assert _tmp_leftovers(d) == []


def test_save_into_read_only_directory_emulated(tmp_path, ode_artifact, finite_artifact,
                                                monkeypatch):
    """The read-only directory as h5py reports it (EACCES on creating the
    temporary file); runs as root too."""
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    real = h5py.File

    def create(name, mode="r", *args, **kw):
        if mode != "r":
            raise PermissionError(13, f"Unable to create file (name = '{name}', errno = 13, "
                                      "error message = 'Permission denied')")
        return real(name, mode, *args, **kw)

    monkeypatch.setattr(artifact.h5py, "File", create)
    with pytest.raises(ArtifactWriteError, match="cannot write .*c.h5"):
        artifact.save(path, ode_artifact)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert _tmp_leftovers(tmp_path) == []


def test_save_into_missing_directory(tmp_path, ode_artifact):
    with pytest.raises(ArtifactWriteError, match="cannot write"):
        artifact.save(tmp_path / "no" / "such" / "c.h5", ode_artifact)
    assert not (tmp_path / "no").exists()


def test_failing_rename_leaves_target_untouched(tmp_path, ode_artifact, finite_artifact,
                                                monkeypatch):
    """Fails at the last moment (the rename, as on a full or read-only
    filesystem): the old file is intact and the temporary file removed.
    Works as root too, unlike a permission-based test."""
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()

    def boom(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(artifact.os, "replace", boom)
    with pytest.raises(ArtifactWriteError, match="Permission denied"):
        artifact.save(path, ode_artifact)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert _tmp_leftovers(tmp_path) == []
    assert_same(finite_artifact, artifact.load(path))


def test_failing_write_leaves_target_untouched(tmp_path, ode_artifact, finite_artifact,
                                               monkeypatch):
    """An I/O error in the middle of writing (disk full)."""
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    real = artifact._write

    def half(f, a):
        real(f, a)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(artifact, "_write", half)
    with pytest.raises(ArtifactWriteError, match="No space left"):
        artifact.save(path, ode_artifact)
    assert path.read_bytes() == before
    assert _tmp_leftovers(tmp_path) == []


def test_blocked_temporary_path(tmp_path, ode_artifact, finite_artifact):
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    blocker = tmp_path / f".c.h5.tmp-{os.getpid()}"
    blocker.mkdir()
    with pytest.raises(ArtifactWriteError):
        artifact.save(path, ode_artifact)
    assert path.read_bytes() == before


def test_non_os_error_while_writing_leaves_no_temporary(tmp_path, ode_artifact):
    import copy

    a = copy.copy(ode_artifact)
    a.history = [{"cells": np.int64(3)}]
    with contextlib.suppress(Exception):
        artifact.save(tmp_path / "c.h5", a)
    assert _tmp_leftovers(tmp_path) == []


# ---------------------------------------------------------------- bad files
def _load_error(path):
    with pytest.raises(ArtifactError) as ei:
        artifact.load(path)
    msg = str(ei.value)
    assert str(path) in msg, msg
    assert "\n" not in msg
    return msg


def test_load_missing_file(tmp_path):
    assert "no such file" in _load_error(tmp_path / "nope.h5")


def test_load_directory(tmp_path):
    assert "directory" in _load_error(tmp_path)


@pytest.mark.parametrize("content", [b"", b"hello, world\n", b"symctl: 1\nname: x\n",
                                     b"\x89HDF\r\n\x1a\n" + b"\0" * 8])
def test_load_not_hdf5(tmp_path, content):
    path = tmp_path / "c.h5"
    path.write_bytes(content)
    msg = _load_error(path)
    assert "HDF5" in msg or "damaged" in msg


def test_load_foreign_hdf5(tmp_path):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.arange(10))
        f.attrs["format"] = "something-else"
    assert "not a symctl controller file" in _load_error(path)
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.arange(10))
    assert "not a symctl controller file" in _load_error(path)


def _saved(tmp_path, art, name="c.h5"):
    path = tmp_path / name
    artifact.save(path, art)
    return path


@pytest.mark.parametrize("major", [artifact.FORMAT_MAJOR + 1, 99])
def test_load_newer_major_version(tmp_path, ode_artifact, major):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        f.attrs["format_major"] = major
    msg = _load_error(path)
    assert "newer" in msg and f"{major}." in msg and "upgrade" in msg


def test_load_newer_minor_version_is_fine(tmp_path, ode_artifact):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        f.attrs["format_minor"] = artifact.FORMAT_MINOR + 5
    assert_same(ode_artifact, artifact.load(path))


@pytest.mark.parametrize("key", ["controller/value", "controller/input", "sets/target",
                                 "transitions/off_lo", "grid/counts", "inputs"])
def test_load_missing_dataset(tmp_path, ode_artifact, key):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        del f[key]
    msg = _load_error(path)
    assert "damaged" in msg and f"/{key}" in msg and "missing" in msg


@pytest.mark.parametrize("key", ["transitions/succ", "controller/value"])
def test_load_missing_dataset_finite(tmp_path, finite_artifact, key):
    path = _saved(tmp_path, finite_artifact)
    with h5py.File(path, "r+") as f:
        del f[key]
    assert f"/{key}" in _load_error(path)


def test_load_wrong_shapes(tmp_path, ode_artifact):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        v = f["controller/value"][()]
        del f["controller/value"]
        f.create_dataset("controller/value", data=v[:-1])
    assert "/controller/value" in _load_error(path)
    path = _saved(tmp_path, ode_artifact, "d.h5")
    with h5py.File(path, "r+") as f:
        e = f["transitions/ext"][()]
        del f["transitions/ext"]
        f.create_dataset("transitions/ext", data=e.reshape(e.shape[0], -1))
    assert "/transitions/ext" in _load_error(path)


def test_load_unknown_kind(tmp_path, ode_artifact):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        f.attrs["kind"] = "quantum"
    assert "damaged" in _load_error(path)


@pytest.mark.parametrize("keep", [0.0, 0.01, 0.5, 0.9, 0.999])
def test_load_truncated_file(tmp_path, ode_artifact, keep):
    path = _saved(tmp_path, ode_artifact)
    data = path.read_bytes()
    n = int(len(data) * keep)
    if n == len(data):
        n -= 1
    path.write_bytes(data[:n])
    msg = _load_error(path)
    assert "damaged" in msg or "HDF5" in msg
