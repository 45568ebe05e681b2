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

import os
import stat

import h5py
from pathlib import Path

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


def test_save_replaces_atomically(tmp_path, ode_artifact, finite_artifact, monkeypatch):
    # the new file is written whole to a temporary beside the target and
    # renamed over it: at the rename the temporary is a complete controller
    # and the target still the old one
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    old_bytes = path.read_bytes()
    seen = []
    real = os.replace

    def spy(src, dst):
        seen.append((os.fspath(src), os.fspath(dst), Path(dst).read_bytes() == old_bytes,
                     artifact.load(src).kind))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    artifact.save(path, ode_artifact)
    assert len(seen) == 1
    src, dst, target_was_old, kind = seen[0]
    assert dst == str(path) and target_was_old and kind == "ode"
    assert os.path.dirname(src) == str(tmp_path) and os.path.basename(src).startswith(".c.h5.tmp-")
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


def test_blocked_temporary_path(tmp_path, ode_artifact, finite_artifact):
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    blocker = tmp_path / f".c.h5.tmp-{os.getpid()}"
    blocker.mkdir()
    with pytest.raises(ArtifactWriteError):
        artifact.save(path, ode_artifact)
    assert path.read_bytes() == before


@pytest.mark.parametrize("exc, raised", [
    (lambda: OSError(28, "No space left on device"), ArtifactWriteError),  # (disk full)
    (lambda: TypeError("while writing"), TypeError),  # (a bug)
    (lambda: KeyboardInterrupt(), KeyboardInterrupt),  # (Ctrl-C)
])
def test_failing_write_leaves_target_untouched(tmp_path, ode_artifact, finite_artifact,
                                               monkeypatch, exc, raised):
    """The writer fails after part of the new file is written: the old
    controller stays, bit for bit, and no temporary is left."""
    path = tmp_path / "c.h5"
    artifact.save(path, finite_artifact)
    before = path.read_bytes()
    real = artifact._write

    def half(f, a):
        real(f, a)
        f.flush()
        assert any(".tmp-" in n for n in os.listdir(tmp_path))  # (mid-write)
        raise exc()

    monkeypatch.setattr(artifact, "_write", half)
    with pytest.raises(raised):
        artifact.save(path, ode_artifact)
    assert path.read_bytes() == before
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
        f.create_group("future").attrs["note"] = "ignored by this reader"
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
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


# ---------------------------------------------------------------- validation on open
def _set_entry(path, key, value, index=0):
    """Set one entry of a dataset through h5py (its checksum stays right: a
    crafted file, not a damaged one).  An integer dataset stored in a type
    too small for ``value`` (symctl writes the transition tables in the
    smallest that holds them) is rewritten as int64."""
    with h5py.File(path, "r+") as f:
        a = f[key][()]
        if a.dtype.kind in "iu" and not np.can_cast(np.min_scalar_type(value), a.dtype):
            a = a.astype(np.int64)
            del f[key]
            f.create_dataset(key, data=a, chunks=True, fletcher32=True)
        a.reshape(-1)[index] = value
        f[key][...] = a


def _replace(path, key, data):
    with h5py.File(path, "r+") as f:
        del f[key]
        f.create_dataset(key, data=data)


#: (dataset, value of the first entry, what the message says besides the dataset)
ODE_CRAFTED = [
    ("controller/input", 6, "-2 (target), -1 (no input) or an input 0 .. 5"),
    ("controller/input", -3, "input 0 .. 5"),
    ("controller/value", np.nan, ">= 0"),
    ("controller/value", -1.0, ">= 0"),
    ("controller/value", -np.inf, ">= 0"),
    ("sets/target", 2, "0 or 1"),
    ("sets/obstacle", 255, "0 or 1"),
    ("transitions/valid", 3, "0 or 1"),
    ("grid/periodic", 7, "0 or 1"),
    ("transitions/ext", 0, "extent >= 1"),
    ("transitions/ext", -1, "extent >= 1"),
    ("transitions/dep_dims", 2, "state dimension 0 .. 1"),
    ("transitions/dep_dims", -1, "state dimension"),
    ("transitions/cost_dims", 5, "state dimension"),
    ("transitions/cost", 0.0, "> 0"),
    ("transitions/cost", np.nan, "> 0"),
    ("transitions/cost", np.inf, "finite"),
    ("transitions/radius", np.nan, ">= 0"),
    ("transitions/off_lo", np.iinfo(np.int32).min, "offset"),
    ("grid/lower", np.nan, "finite"),
    ("grid/upper", -np.inf, "finite"),
    ("inputs", np.inf, "finite"),
    ("grid/counts", 0, "cell count >= 1"),
]


@pytest.mark.parametrize("key, value, needle", ODE_CRAFTED,
                         ids=[f"{k}={v}" for k, v, _ in ODE_CRAFTED])
def test_crafted_entry_is_refused_naming_the_dataset(tmp_path, ode_artifact, key, value, needle):
    path = _saved(tmp_path, ode_artifact)
    _set_entry(path, key, value)
    msg = _load_error(path)
    assert "damaged" in msg and f"/{key}" in msg and needle in msg, msg


def test_periodic_extent_beyond_the_count_is_refused(tmp_path, ode_artifact):
    """th (dimension 1) is periodic with 8 cells: an extent of 9 is not a box
    of this grid (the kernels would walk cells twice)."""
    path = _saved(tmp_path, ode_artifact)
    _set_entry(path, "transitions/ext", 9, index=1)
    assert "/transitions/ext" in _load_error(path)


@pytest.mark.parametrize("value", [17, 2**31 - 1])
def test_wide_box_in_a_non_periodic_dimension_opens_and_fails_everywhere(
        tmp_path, ode_artifact, value):
    """An extent wider than a non-periodic domain (symctl wrote up to 2^29 for
    such boxes) means the pair fails at every cell: the file opens, with the
    extent capped in memory at counts + 1, and `verify` does not hang."""
    from symctl.verification import verify

    path = _saved(tmp_path, ode_artifact)
    _set_entry(path, "transitions/ext", value, index=0)
    a = artifact.load(path)
    assert a.abstraction.ext.reshape(-1)[0] == 17  # p has 16 cells
    for cell in range(a.n_cells):
        k = int(a.abstraction.cell_class([cell])[0])
        if k == 0:
            assert not a.abstraction.successor_box(cell, 0)[2]
    rep = verify(a)
    assert rep.checked_cells > 0


@pytest.mark.parametrize("key", ["dep_dims", "cost_dims"])
@pytest.mark.parametrize("bad", [[0, 0], [1, 0]])
def test_dim_lists_must_be_sorted_and_distinct(tmp_path, ode_artifact, key, bad):
    # a repeated or unsorted list of dimensions (the class tables' layout
    # depends on their order) is a damaged file, named by its dataset
    path = _saved(tmp_path, ode_artifact)
    _replace(path, f"transitions/{key}", np.array(bad, dtype=np.int64))
    msg = _load_error(path)
    assert f"/transitions/{key}" in msg and "sorted and distinct" in msg


def test_shapes_must_match_the_grid(tmp_path, ode_artifact):
    path = _saved(tmp_path, ode_artifact)
    _set_entry(path, "grid/counts", 17)  # p: 16 -> 17 cells
    msg = _load_error(path)
    assert "/transitions/cost" in msg and "expected (17, 6)" in msg, msg  # cost reads p
    path = _saved(tmp_path, ode_artifact, "d.h5")
    _set_entry(path, "grid/counts", 9, index=1)  # th: the classes change too
    msg = _load_error(path)
    assert "/transitions/off_lo" in msg and "shape" in msg, msg


@pytest.mark.parametrize("key, value, needle", [
    ("transitions/succ_ptr", 5, "succ_ptr starts at 5"),
    ("transitions/succ", 6, "a state 0 .. 5"),
    ("transitions/succ", -1, "a state 0 .. 5"),
    ("transitions/cost", np.nan, "> 0"),
    ("controller/input", 2, "input 0 .. 1"),
])
def test_crafted_finite_entry_is_refused(tmp_path, finite_artifact, key, value, needle):
    path = _saved(tmp_path, finite_artifact)
    _set_entry(path, key, value)
    msg = _load_error(path)
    assert f"/{key}" in msg and needle in msg, msg


def test_csr_pointers_must_be_monotone_and_end_at_the_list(tmp_path, finite_artifact):
    path = _saved(tmp_path, finite_artifact)
    with h5py.File(path, "r") as f:
        ptr = f["transitions/succ_ptr"][()]
    bad = ptr.copy()
    bad[3] = bad[4] + 1
    _replace(path, "transitions/succ_ptr", bad)
    assert "succ_ptr decreases at entry 4" in _load_error(path)
    path = _saved(tmp_path, finite_artifact, "d.h5")
    bad = ptr.copy()
    bad[-1] += 1
    _replace(path, "transitions/succ_ptr", bad)
    assert "length of /transitions/succ" in _load_error(path)


@pytest.mark.parametrize("attr, value, needle", [
    ("n_states", 7, "/transitions/succ_ptr"),
    ("n_states", 0, "n_states"),
    ("n_inputs", 2**40, "n_inputs"),
])
def test_crafted_finite_attributes(tmp_path, finite_artifact, attr, value, needle):
    path = _saved(tmp_path, finite_artifact)
    with h5py.File(path, "r+") as f:
        f["transitions"].attrs[attr] = value
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    assert needle in _load_error(path)


@pytest.mark.parametrize("attr, value, needle", [
    ("state_names", '["p"]', "state_names"),
    ("state_names", "not json", "state_names is not JSON"),
    ("input_names", '["v", "w", "z"]', "input_names"),
])
def test_crafted_name_lists(tmp_path, ode_artifact, attr, value, needle):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        f.attrs[attr] = value
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    assert needle in _load_error(path)


# ---------------------------------------------------------------- checksums
def test_every_dataset_and_attribute_is_checksummed(tmp_path, ode_artifact, finite_artifact):
    for art in (ode_artifact, finite_artifact):
        path = _saved(tmp_path, art, f"{art.kind}.h5")
        with h5py.File(path, "r") as f:
            names = []
            f.visititems(lambda k, o: names.append(k) if isinstance(o, h5py.Dataset) else None)
            for k in names:
                assert f[k].size == 0 or f[k].fletcher32, k
            assert f.attrs["attrs_sha256"].decode() == artifact.attributes_sha256(f)
        # superblock version >= 2: checksummed metadata (object headers, chunk indexes)
        assert path.read_bytes()[8] >= 2


def test_any_changed_attribute_is_detected(tmp_path, ode_artifact):
    """Variable-length strings live in HDF5's global heap, which carries no
    checksum: attrs_sha256 covers them."""
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        f.attrs["spec_text"] = f.attrs["spec_text"].replace("0.5", "0.6")
    assert "attrs_sha256" in _load_error(path)


def test_flipped_byte_in_a_dataset_is_detected(tmp_path, ode_artifact):
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r") as f:
        off = f["controller/value"].id.get_chunk_info(0).byte_offset
    data = bytearray(path.read_bytes())
    data[off + 3] ^= 0x10
    path.write_bytes(bytes(data))
    msg = _load_error(path)
    assert "damaged" in msg


def test_files_written_before_checksums_still_open(tmp_path, ode_artifact, finite_artifact):
    """Format 1.0 files: small datasets contiguous and without fletcher32,
    metadata in the earliest HDF5 format, no attrs_sha256."""
    for art in (ode_artifact, finite_artifact):
        new = _saved(tmp_path, art, f"new-{art.kind}.h5")
        old = tmp_path / f"old-{art.kind}.h5"
        with h5py.File(new, "r") as src, h5py.File(old, "w", libver="earliest") as dst:
            for k, v in src.attrs.items():
                if k != "attrs_sha256":
                    dst.attrs[k] = v
            dst.attrs["format_minor"] = 0

            def copy(name, obj):
                if isinstance(obj, h5py.Group):
                    g = dst.require_group(name)
                    for k, v in obj.attrs.items():
                        g.attrs[k] = v
                else:
                    dst.create_dataset(name, data=obj[()])

            src.visititems(copy)
        assert old.read_bytes()[8] == 0
        back = artifact.load(old)
        assert_same(art, back)
        assert back.meta["format_minor"] == 0


# ---------------------------------------------------------------- safety controllers (format 1.2)
SAFETY_FINITE = """\
symctl: 1
name: safety-finite
kind: finite
objective: safety
states: 5
inputs: 10
transitions:
  0: {0: [1], 9: [0, 2]}
  1: {0: [0], 3: [4]}
  2: {0: [2, 3]}
safe: [0, 1, 2, 3]
"""


@pytest.fixture(scope="module")
def safety_artifacts():
    from conftest import ROOT

    ode = synthesize(load_spec(ROOT / "specs" / "tiny" / "dcdc-small.yaml"))[0]
    fin = synthesize(load_spec(SAFETY_FINITE))[0]
    return ode, fin


def test_roundtrip_safety(tmp_path, safety_artifacts):
    for art in safety_artifacts:
        path = _saved(tmp_path, art, f"{art.kind}.h5")
        back = artifact.load(path)
        assert back.safety and back.objective == "safety" and back.value_semantics == "safety"
        assert np.array_equal(back.controller.allowed, art.controller.allowed)
        assert np.array_equal(back.safe, art.safe)
        assert np.array_equal(back.controller.value, art.controller.value)
        assert np.array_equal(back.controller.input, art.controller.input)
        with h5py.File(path, "r") as f:
            packed = f["controller/allowed"][()]
            assert f.attrs["format_minor"] == 2 and f.attrs["objective"] == "safety"
        # the documented bit layout: bit u % 8 of byte u // 8
        nu = art.n_inputs
        bits = (packed[:, np.arange(nu) // 8] >> (np.arange(nu) % 8)) & 1
        assert np.array_equal(bits.astype(bool), art.controller.allowed)
    assert safety_artifacts[1].n_inputs == 10  # two bytes per row, six padding bits


SAFETY_CRAFTED = [
    ("controller/value", 5.0, "0 where the cell has an allowed input"),
    ("controller/input", -1, "an allowed input of the cell"),
    ("sets/target", 1, "no target"),
    ("sets/safe", 2, "0 or 1"),
]


@pytest.mark.parametrize("key, value, needle", SAFETY_CRAFTED,
                         ids=[f"{k}={v}" for k, v, _ in SAFETY_CRAFTED])
def test_crafted_safety_entry_is_refused(tmp_path, safety_artifacts, key, value, needle):
    ode, _ = safety_artifacts
    path = _saved(tmp_path, ode)
    first = int(np.flatnonzero(ode.controller.winning)[0])
    _set_entry(path, key, value, index=first)
    msg = _load_error(path)
    assert "damaged" in msg and f"/{key}" in msg and needle in msg, msg


def test_crafted_permissive_sets_are_refused(tmp_path, safety_artifacts):
    _, fin = safety_artifacts
    path = _saved(tmp_path, fin)
    with h5py.File(path, "r") as f:
        packed = f["controller/allowed"][()]
    bad = packed.copy()
    bad[0, 1] |= 0x80  # input 15 of 10
    _replace(path, "controller/allowed", bad)
    assert "beyond input 9" in _load_error(path)
    _replace(path, "controller/allowed", packed[:, :1])
    assert "/controller/allowed" in _load_error(path)
    _replace(path, "controller/allowed", packed.astype(np.int32) + 256)
    assert "/controller/allowed" in _load_error(path)
    path = _saved(tmp_path, fin, "d.h5")
    with h5py.File(path, "r+") as f:
        del f["controller/allowed"]
    assert "/controller/allowed is missing" in _load_error(path)
    path = _saved(tmp_path, fin, "e.h5")
    with h5py.File(path, "r+") as f:
        del f["sets/safe"]
    assert "/sets/safe is missing" in _load_error(path)


@pytest.mark.parametrize("attr, value, needle", [
    ("objective", "reach-the-moon", "unknown to this symctl"),
    ("objective", "reach-avoid", "value_semantics is 'safety' in a reach-avoid"),
])
def test_crafted_objective(tmp_path, safety_artifacts, attr, value, needle):
    path = _saved(tmp_path, safety_artifacts[0])
    with h5py.File(path, "r+") as f:
        f.attrs[attr] = value
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    assert needle in _load_error(path)


def test_safety_controller_needs_safety_semantics(tmp_path, safety_artifacts):
    path = _saved(tmp_path, safety_artifacts[0])
    with h5py.File(path, "r+") as f:
        f["controller"].attrs["value_semantics"] = "optimal"
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    assert "expected 'safety'" in _load_error(path)


def test_files_of_format_1_1_open_as_reach_avoid(tmp_path, ode_artifact):
    """A 1.1 file has no objective attribute: it is a reach-avoid controller."""
    path = _saved(tmp_path, ode_artifact)
    with h5py.File(path, "r+") as f:
        del f.attrs["objective"]
        f.attrs["format_minor"] = 1
        f.attrs["attrs_sha256"] = np.bytes_(artifact.attributes_sha256(f))
    back = artifact.load(path)
    assert back.objective == "reach-avoid" and not back.safety and back.safe is None
    assert_same(ode_artifact, back)


@pytest.mark.parametrize("extreme", [-100, 127, 128, -32769, 40000, 2**29])
def test_transition_tables_are_stored_small_and_read_exactly(tmp_path, ode_artifact, extreme):
    """off_lo and ext are written in the smallest integer type that holds
    them (int8/int16/int32, unsigned for ext) and read back as the same
    int32 values."""
    import dataclasses

    ab = ode_artifact.abstraction
    off = ab.off_lo.copy()
    off.reshape(-1)[1] = extreme
    a = dataclasses.replace(ode_artifact,
                            abstraction=dataclasses.replace(ab, off_lo=off, ext=ab.ext.copy()))
    path = tmp_path / "c.h5"
    artifact.save(path, a)
    with h5py.File(path) as f:
        stored_off, stored_ext = f["transitions/off_lo"].dtype, f["transitions/ext"].dtype
    lo, hi = min(int(off.min()), extreme), max(int(off.max()), extreme)
    want = next(t for t in (np.int8, np.int16, np.int32)
                if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max)
    assert stored_off == want
    assert stored_ext == np.uint8 and int(ab.ext.max()) <= 255
    b = artifact.load(path)
    assert b.abstraction.off_lo.dtype == np.int32 and b.abstraction.ext.dtype == np.int32
    assert np.array_equal(b.abstraction.off_lo, off)
    assert np.array_equal(b.abstraction.ext, ab.ext)


@pytest.mark.parametrize("nu", [1, 2, 3, 7, 8, 9, 16, 17])
def test_packed_inputs_are_numpys_packbits_and_unpack(nu):
    """The permissive sets' packing (a byte-wise fast path up to 8 inputs)
    equals numpy's little-order packbits along rows and unpacks exactly."""
    rng = np.random.default_rng(nu)
    for p in (0.0, 0.3, 1.0):
        a = rng.random((257, nu)) < p
        packed = artifact.pack_allowed(a)
        assert packed.dtype == np.uint8
        assert np.array_equal(packed, np.packbits(a, axis=1, bitorder="little"))
        assert np.array_equal(artifact.unpack_allowed(packed, nu), a)
