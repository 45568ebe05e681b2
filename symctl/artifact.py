"""The controller artifact: one versioned HDF5 file (format v1).

See ``docs/artifact-format.md`` for the layout dataset by dataset.  Files are
always written whole to ``NAME.tmp-PID`` beside the target, flushed, fsynced
and renamed over it, so a reader sees the old file or the new one, never a
mix.  :func:`load` validates the structure and raises
:class:`~symctl.errors.ArtifactError` with a clear message for a missing,
foreign, damaged or newer-version file.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import glob
import hashlib
import json
import os
import stat
import time
from dataclasses import dataclass, field
from typing import Optional

import h5py
import numpy as np

from . import __version__
from .abstraction import BoxAbstraction
from .errors import ArtifactError, ArtifactWriteError
from .grid import Grid
from .solver import Controller, CsrArrays

FORMAT_NAME = "symctl-controller"
FORMAT_MAJOR = 1
FORMAT_MINOR = 1

#: Arrays at least this large are chunked and compressed.
_COMPRESS_MIN = 4096


@dataclass
class Artifact:
    """Everything a controller file holds.

    Attributes
    ----------
    kind : {"ode", "finite"}
    name : str
        The spec's name.
    spec_text : str
        The spec as written (YAML).
    abstraction : BoxAbstraction or None
        For ``kind == "ode"``.
    system : CsrArrays or None
        For ``kind == "finite"``.
    state_names, input_names : tuple of str
    target, obstacle : ndarray (N,), bool
        ``obstacle`` includes every obstacle inserted since synthesis.
    controller : Controller
    optimal : bool
        Whether ``controller.value`` is the optimal value function of the
        current obstacle set (false after a stopgap insertion).
    value_semantics : {"optimal", "lower-bound", "closed-loop", "stale"}
        What ``controller.value`` is: the optimal values; after stopgap
        insertions into an optimal file, a lower bound of the new optimum
        (exact ``inf`` where the symbol was lost); with re-evaluation, the
        worst-case cost of the patched closed loop; "stale" when stopgap
        insertions with and without re-evaluation were mixed (the values are
        neither).
    history : list of dict
        Inserted obstacles, oldest first.
    meta : dict
        Root attributes read from the file (versions, creation time, ...).
    """

    kind: str
    name: str
    spec_text: str
    abstraction: Optional[BoxAbstraction]
    system: Optional[CsrArrays]
    state_names: tuple
    input_names: tuple
    target: np.ndarray
    obstacle: np.ndarray
    controller: Controller
    optimal: bool = True
    value_semantics: str = "optimal"
    history: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return int(self.target.shape[0])

    @property
    def n_inputs(self) -> int:
        if self.abstraction is not None:
            return self.abstraction.n_inputs
        return self.system.n_inputs

    @property
    def grid(self) -> Optional[Grid]:
        return self.abstraction.grid if self.abstraction is not None else None

    @property
    def spec_sha256(self) -> str:
        return hashlib.sha256(self.spec_text.encode()).hexdigest()


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


#: Chunk length of the uncompressed large datasets.
_RAW_CHUNK = 1 << 18


def _ds(group, name, data, compress=True):
    """A dataset; large ones chunked with checksums (fletcher32, so that a
    damaged chunk fails loudly) and, unless ``compress`` is false, gzip."""
    data = np.asarray(data)
    kw = {}
    if data.size >= _COMPRESS_MIN and data.ndim >= 1:
        if compress:
            kw = dict(compression="gzip", compression_opts=1, shuffle=True, fletcher32=True,
                      chunks=True)
        else:
            kw = dict(fletcher32=True, chunks=(min(data.shape[0], _RAW_CHUNK),) + data.shape[1:])
    group.create_dataset(name, data=data, **kw)


def _input_dtype(n_inputs):
    """The smallest signed integer type that holds -2 .. n_inputs - 1."""
    for t in (np.int8, np.int16):
        if n_inputs - 1 <= np.iinfo(t).max:
            return t
    return np.int32


def _write(f, a: Artifact):
    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_major"] = FORMAT_MAJOR
    f.attrs["format_minor"] = FORMAT_MINOR
    f.attrs["symctl_version"] = __version__
    f.attrs["created"] = a.meta.get("created") or _dt.datetime.now(_dt.timezone.utc).isoformat()
    f.attrs["modified"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
    f.attrs["kind"] = a.kind
    f.attrs["spec_name"] = a.name
    f.attrs["spec_text"] = a.spec_text
    f.attrs["spec_sha256"] = a.spec_sha256
    f.attrs["state_names"] = json.dumps(list(a.state_names))
    f.attrs["input_names"] = json.dumps(list(a.input_names))
    for k in ("synthesis_seconds",):
        if k in a.meta:
            f.attrs[k] = a.meta[k]
    if a.kind == "ode":
        ab = a.abstraction
        g = f.create_group("grid")
        _ds(g, "lower", ab.grid.lower)
        _ds(g, "upper", ab.grid.upper)
        _ds(g, "counts", ab.grid.counts)
        _ds(g, "periodic", ab.grid.periodic.astype(np.uint8))
        _ds(f, "inputs", ab.inputs)
        t = f.create_group("transitions")
        t.attrs["representation"] = "factored-boxes"
        _ds(t, "dep_dims", ab.dep_dims)
        _ds(t, "off_lo", ab.off_lo)
        _ds(t, "ext", ab.ext)
        _ds(t, "valid", ab.valid.astype(np.uint8))
        _ds(t, "cost_dims", ab.cost_dims)
        _ds(t, "cost", ab.cost)
        _ds(t, "radius", ab.radius)
        if np.any(ab.measurement_error):  # optional: absent means z = 0
            _ds(t, "measurement_error", ab.measurement_error)
    else:
        s = a.system
        t = f.create_group("transitions")
        t.attrs["representation"] = "explicit"
        t.attrs["n_states"] = s.n_states
        t.attrs["n_inputs"] = s.n_inputs
        _ds(t, "succ_ptr", s.succ_ptr)
        _ds(t, "succ", s.succ.astype(np.int32))
        _ds(t, "cost", s.cost)
    sets = f.create_group("sets")
    _ds(sets, "target", a.target.astype(np.uint8))
    _ds(sets, "obstacle", a.obstacle.astype(np.uint8))
    c = f.create_group("controller")
    c.attrs["optimal"] = bool(a.optimal)
    c.attrs["value_semantics"] = a.value_semantics
    # the value function is written raw: its finite entries barely compress
    # (x2.5 overall, from the inf cells) and gzip would dominate the time of
    # patching a large controller in place
    _ds(c, "value", a.controller.value, compress=False)
    _ds(c, "input", a.controller.input.astype(_input_dtype(a.n_inputs)))
    h = f.create_group("history")
    h.attrs["insertions"] = json.dumps(a.history, default=_json_default)


def _remove_stale_temps(path):
    """Remove temp files of writers that were killed (their PID is gone)."""
    d = os.path.dirname(os.path.abspath(path))
    for tmp in glob.glob(os.path.join(glob.escape(d), f".{glob.escape(os.path.basename(path))}.tmp-*")):
        try:
            pid = int(tmp.rsplit("-", 1)[1])
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        except PermissionError:
            pass


def _os_reason(e):
    """A short reason from an OSError, also from h5py's long messages."""
    if e.strerror:
        return e.strerror
    msg = str(e)
    if "error message = '" in msg:
        return msg.split("error message = '", 1)[1].split("'", 1)[0]
    return msg.splitlines()[0] if msg else type(e).__name__


def save(path, a: Artifact):
    """Write ``a`` to ``path`` atomically (temp file beside it, fsync, rename).

    Raises
    ------
    ArtifactWriteError
        When the file cannot be written; ``path`` is then untouched.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(d, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    _remove_stale_temps(path)
    try:
        with h5py.File(tmp, "w") as f:
            _write(f, a)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        try:
            dfd = os.open(d, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass
    except OSError as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise ArtifactWriteError(f"cannot write {path}: {_os_reason(e)}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


_REQUIRED = {
    "ode": {"grid/lower": 1, "grid/upper": 1, "grid/counts": 1, "grid/periodic": 1,
            "inputs": 2, "transitions/dep_dims": 1, "transitions/off_lo": 3,
            "transitions/ext": 3, "transitions/valid": 2, "transitions/cost_dims": 1,
            "transitions/cost": 2, "transitions/radius": 2},
    "finite": {"transitions/succ_ptr": 1, "transitions/succ": 1, "transitions/cost": 1},
}
_COMMON = {"sets/target": 1, "sets/obstacle": 1, "controller/value": 1, "controller/input": 1}


def _read(f, path):
    def damaged(what):
        return ArtifactError(f"{path}: damaged controller file ({what}); re-run `symctl synthesize`")

    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT_NAME:
        raise ArtifactError(f"{path}: not a symctl controller file (no '{FORMAT_NAME}' format "
                            "attribute); was it written by `symctl synthesize`?")
    major = int(f.attrs.get("format_major", -1))
    minor = int(f.attrs.get("format_minor", 0))
    if major > FORMAT_MAJOR:
        raise ArtifactError(f"{path}: controller format {major}.{minor} is newer than this "
                            f"symctl ({__version__}) reads ({FORMAT_MAJOR}.x); upgrade symctl")
    if major < 1:
        raise damaged("format version missing")
    kind = str(f.attrs.get("kind", ""))
    if kind not in _REQUIRED:
        raise damaged(f"unknown kind {kind!r}")
    arrays = {}
    for key, ndim in {**_REQUIRED[kind], **_COMMON}.items():
        if key not in f or not isinstance(f[key], h5py.Dataset):
            raise damaged(f"dataset /{key} is missing")
        if f[key].ndim != ndim:
            raise damaged(f"dataset /{key} has {f[key].ndim} dimensions, expected {ndim}")
        arrays[key] = f[key][()]
    meta = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()
            if k != "spec_text"}
    state_names = tuple(json.loads(f.attrs.get("state_names", "[]")))
    input_names = tuple(json.loads(f.attrs.get("input_names", "[]")))
    if kind == "ode":
        counts = arrays["grid/counts"].astype(np.int64)
        grid = Grid(lower=arrays["grid/lower"].astype(np.float64),
                    upper=arrays["grid/upper"].astype(np.float64), counts=counts,
                    periodic=arrays["grid/periodic"].astype(bool), names=state_names)
        ab = BoxAbstraction(grid=grid, inputs=arrays["inputs"].astype(np.float64),
                            dep_dims=arrays["transitions/dep_dims"].astype(np.int64),
                            off_lo=arrays["transitions/off_lo"].astype(np.int32),
                            ext=arrays["transitions/ext"].astype(np.int32),
                            valid=arrays["transitions/valid"].astype(bool),
                            cost_dims=arrays["transitions/cost_dims"].astype(np.int64),
                            cost=arrays["transitions/cost"].astype(np.float64),
                            radius=arrays["transitions/radius"].astype(np.float64),
                            measurement_error=(f["transitions/measurement_error"][()].astype(np.float64)
                                               if "measurement_error" in f["transitions"] else None))
        N, nu, d = grid.size, ab.inputs.shape[0], grid.ndim
        n_class = int(np.prod([counts[i] for i in ab.dep_dims])) if len(ab.dep_dims) else 1
        if ab.off_lo.shape != (n_class, nu, d) or ab.ext.shape != (n_class, nu, d):
            raise damaged("transition tables do not match the grid")
        if ab.measurement_error.shape != (d,) or not np.all(ab.measurement_error >= 0):
            raise damaged("dataset /transitions/measurement_error does not match the grid")
        system = None
    else:
        n, nu = int(f["transitions"].attrs["n_states"]), int(f["transitions"].attrs["n_inputs"])
        system = CsrArrays(n, nu, arrays["transitions/succ_ptr"], arrays["transitions/succ"],
                           arrays["transitions/cost"])
        if system.succ_ptr.shape[0] != n * nu + 1 or system.succ_ptr[-1] != system.succ.shape[0]:
            raise damaged("successor lists do not match the state count")
        ab, N = None, n
    for key in _COMMON:
        if arrays[key].shape[0] != N:
            raise damaged(f"dataset /{key} has {arrays[key].shape[0]} entries, expected {N}")
    history = json.loads(f["history"].attrs.get("insertions", "[]")) if "history" in f else []
    ctrl = Controller(arrays["controller/value"].astype(np.float64),
                      arrays["controller/input"].astype(np.int32))
    return Artifact(kind=kind, name=str(f.attrs.get("spec_name", "")),
                    spec_text=str(f.attrs.get("spec_text", "")), abstraction=ab, system=system,
                    state_names=state_names, input_names=input_names,
                    target=arrays["sets/target"].astype(bool),
                    obstacle=arrays["sets/obstacle"].astype(bool), controller=ctrl,
                    optimal=bool(f["controller"].attrs.get("optimal", True)),
                    value_semantics=str(f["controller"].attrs.get(
                        "value_semantics",
                        "optimal" if f["controller"].attrs.get("optimal", True) else "stale")),
                    history=history,
                    meta=meta)


def load(path) -> Artifact:
    """Open and validate a controller file.

    Raises
    ------
    ArtifactError
        Missing file, not HDF5, foreign HDF5, newer major version, damaged.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ArtifactError(f"{path}: no such file")
    if os.path.isdir(path):
        raise ArtifactError(f"{path}: is a directory, expected a controller file (.h5)")
    try:
        with h5py.File(path, "r") as f:
            return _read(f, path)
    except ArtifactError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:
        msg = str(e)
        if "signature" in msg or "file signature" in msg or "not an HDF5" in msg.lower():
            raise ArtifactError(f"{path}: not an HDF5 file, expected a symctl controller") from None
        raise ArtifactError(f"{path}: damaged controller file ({msg.splitlines()[0]})") from None


@contextlib.contextmanager
def locked(path, timeout=30.0):
    """Hold the exclusive writer lock of a controller file.

    The lock is an ``flock`` on ``.NAME.lock`` beside the file (the file
    itself is replaced by every write, so it cannot carry the lock).  A second
    writer waits up to ``timeout`` seconds, then fails with
    :class:`~symctl.errors.ArtifactError`.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    lock = os.path.join(d, f".{os.path.basename(path)}.lock")
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise ArtifactError(f"{path}: cannot create the lock file {lock}: "
                            f"{e.strerror or e}") from None
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() >= deadline:
                    raise ArtifactError(f"{path}: another symctl process is writing this file "
                                        f"(lock {lock} held for {timeout:g} s); try again") from None
                time.sleep(0.02)
        yield
    finally:
        os.close(fd)


def check_writable(path):
    """Raise ArtifactError when ``path`` (an existing controller) cannot be
    patched in place: read-only file or directory."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ArtifactError(f"{path}: no such file")
    mode = os.stat(path).st_mode
    if not os.access(path, os.W_OK) or not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        raise ArtifactError(f"{path}: file is read-only; cannot patch it in place "
                            "(copy it or change its permissions)")
    d = os.path.dirname(os.path.abspath(path))
    if not os.access(d, os.W_OK):
        raise ArtifactError(f"{path}: directory {d} is read-only; the patched file is written "
                            "beside it and renamed over it")
