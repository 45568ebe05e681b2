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
from .chunkwrite import write_chunks
from .errors import ArtifactError, ArtifactWriteError
from .grid import Grid
from .safety import SafetyPolicy, row_any, row_bits
from .solver import CsrArrays, Policy

FORMAT_NAME = "symctl-controller"
FORMAT_MAJOR = 1
FORMAT_MINOR = 2

#: Objectives a controller file may hold (root attribute ``objective``, since
#: format 1.2; absent: reach-avoid).
OBJECTIVES = ("reach-avoid", "safety")

#: HDF5 file format versions written: those of HDF5 1.10, whose metadata
#: (superblock, object headers with the attributes, chunk indexes) carry
#: checksums, so that a damaged byte anywhere fails the read.
LIBVER = ("v110", "v110")

#: Arrays at least this large are compressed.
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
        ``target`` is all false for a safety controller.
    controller : Policy or SafetyPolicy
        A :class:`~symctl.safety.SafetyPolicy` (the permissive input sets)
        when ``objective == "safety"``.
    optimal : bool
        Whether ``controller.value`` is the optimal value function of the
        current obstacle set (false after a stopgap insertion); for a safety
        controller, whether it is the maximal one (always true: an insertion
        shrinks it to the maximal one again).
    value_semantics : {"optimal", "lower-bound", "closed-loop", "stale", "safety"}
        What ``controller.value`` is: the optimal values; after stopgap
        insertions into an optimal file, a lower bound of the new optimum
        (exact ``inf`` where the symbol was lost); with re-evaluation, the
        worst-case cost of the patched closed loop; "stale" when stopgap
        insertions with and without re-evaluation were mixed (the values are
        neither); "safety" for a safety controller (0 on the winning set,
        ``inf`` elsewhere).
    history : list of dict
        Inserted obstacles, oldest first.
    meta : dict
        Root attributes read from the file (versions, creation time, ...).
    objective : {"reach-avoid", "safety"}
    safe : ndarray (N,), bool, or None
        A safety controller's safe set (inner approximation, obstacles not
        removed); ``None`` for reach-avoid.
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
    controller: Policy
    optimal: bool = True
    value_semantics: str = "optimal"
    history: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    objective: str = "reach-avoid"
    safe: Optional[np.ndarray] = None

    @property
    def safety(self) -> bool:
        """Whether this is a safety (invariance) controller."""
        return self.objective == "safety"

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


#: Bytes per chunk of the compressed datasets (whole rows).
_GZIP_CHUNK = 1 << 16
#: Chunk length of the uncompressed large datasets.
_RAW_CHUNK = 1 << 18


@dataclass(frozen=True)
class Deferred:
    """A dataset of an :class:`Artifact` that is written later, piece by
    piece (:func:`save_blockwise`): only its shape and dtype."""

    shape: tuple
    dtype: object

    def astype(self, dtype):
        return Deferred(tuple(self.shape), np.dtype(dtype))

    @property
    def size(self):
        return int(np.prod(self.shape))

    @property
    def ndim(self):
        return len(self.shape)


def _ds(group, name, data, compress=True, shuffle=True, pending=None):
    """A dataset, chunked with a fletcher32 checksum (so that a damaged chunk
    fails loudly); large ones, unless ``compress`` is false, also gzip (with
    the byte shuffle where ``shuffle`` and an element has several bytes).  A
    :class:`Deferred` ``data`` creates the dataset empty, with the same
    layout, to be filled later (:func:`save_blockwise`).  With a list
    ``pending``, a compressed dataset is created empty and its chunks are
    left to :func:`symctl.chunkwrite.write_chunks` (encoded on several
    threads): ``(dataset, data, shuffle)`` is appended."""
    deferred = isinstance(data, Deferred)
    if not deferred:
        data = np.asarray(data)
    if data.size == 0:
        # no data, nothing to checksum (HDF5 has no zero-sized chunks)
        group.create_dataset(name, shape=data.shape, dtype=data.dtype)
        return
    if data.size >= _COMPRESS_MIN and compress:
        # chunks of whole rows of about 64 KiB (a quarter of the guessed
        # chunks' count for the transition tables, same ratio); the byte
        # shuffle only where an element has several bytes
        size = np.dtype(data.dtype).itemsize
        row = int(np.prod(data.shape[1:], dtype=np.int64)) * size
        chunks = (int(min(data.shape[0], max(1, _GZIP_CHUNK // max(row, 1)))),) + tuple(
            data.shape[1:])
        kw = dict(compression="gzip", compression_opts=1, shuffle=shuffle and size > 1,
                  chunks=chunks)
    else:
        kw = dict(chunks=(min(data.shape[0], _RAW_CHUNK),) + tuple(data.shape[1:]))
    if deferred:
        group.create_dataset(name, shape=data.shape, dtype=data.dtype, fletcher32=True, **kw)
    elif pending is not None and "compression" in kw:
        ds = group.create_dataset(name, shape=data.shape, dtype=data.dtype, fletcher32=True, **kw)
        pending.append((ds, data, kw["shuffle"]))
    else:
        group.create_dataset(name, data=data, fletcher32=True, **kw)


def _u8(a):
    """A 0/1 array as uint8: a view of a contiguous bool array (no copy); a
    :class:`Deferred` one as a deferred uint8 dataset."""
    if isinstance(a, Deferred):
        return a.astype(np.uint8)
    a = np.asarray(a)
    if a.dtype == np.bool_ and a.flags.c_contiguous:
        return a.view(np.uint8)
    return a.astype(np.uint8)


def _smallest_int(a, signed=True):
    """``a`` in the smallest of int8/int16/int32 (uint8/uint16/uint32 when
    not ``signed``) that holds its values: what the transition tables are
    stored as (a reader converts them back to int32).  A :class:`Deferred`
    table (written block by block) keeps its type."""
    if isinstance(a, Deferred):
        return a
    a = np.asarray(a)
    lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
    for t in ((np.int8, np.int16, np.int32) if signed else (np.uint8, np.uint16, np.uint32)):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return a.astype(t, copy=False)
    return a


def _input_dtype(n_inputs):
    """The smallest signed integer type that holds -2 .. n_inputs - 1."""
    for t in (np.int8, np.int16):
        if n_inputs - 1 <= np.iinfo(t).max:
            return t
    return np.int32


def pack_allowed(allowed):
    """The permissive input sets as stored in ``/controller/allowed``: bit
    ``u % 8`` of byte ``u // 8`` of row ``x`` is input ``u`` at cell ``x``
    (little bit order), padding bits 0.

    Parameters
    ----------
    allowed : ndarray (N, nu), bool

    Returns
    -------
    ndarray (N, ceil(nu / 8)), uint8
    """
    allowed = np.asarray(allowed, dtype=bool)
    bits = row_bits(allowed)  # (one byte per row: 5x numpy's packbits along rows)
    return bits[:, None] if bits is not None else np.packbits(allowed, axis=1,
                                                              bitorder="little")


def unpack_allowed(packed, nu):
    """Inverse of :func:`pack_allowed`: (N, nu) bool."""
    return np.unpackbits(packed, axis=1, count=nu, bitorder="little").astype(bool)


def _write(f, a: Artifact):
    # the compressed datasets' chunks are encoded on several threads at the
    # end (symctl.chunkwrite), the others written as they come
    pending = []

    def ds(*args, **kw):
        _ds(*args, pending=pending, **kw)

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
    f.attrs["objective"] = a.objective
    for k in ("synthesis_seconds",):
        if k in a.meta:
            f.attrs[k] = a.meta[k]
    if a.kind == "ode":
        ab = a.abstraction
        g = f.create_group("grid")
        ds(g, "lower", ab.grid.lower)
        ds(g, "upper", ab.grid.upper)
        ds(g, "counts", ab.grid.counts)
        ds(g, "periodic", ab.grid.periodic.astype(np.uint8))
        ds(f, "inputs", ab.inputs)
        t = f.create_group("transitions")
        t.attrs["representation"] = "factored-boxes"
        ds(t, "dep_dims", ab.dep_dims)
        ds(t, "off_lo", _smallest_int(ab.off_lo))
        ds(t, "ext", _smallest_int(ab.ext, signed=False))
        ds(t, "valid", _u8(ab.valid))
        ds(t, "cost_dims", ab.cost_dims)
        ds(t, "cost", ab.cost)
        ds(t, "radius", ab.radius)
        if np.any(ab.measurement_error):  # optional: absent means z = 0
            ds(t, "measurement_error", ab.measurement_error)
    else:
        s = a.system
        t = f.create_group("transitions")
        t.attrs["representation"] = "explicit"
        t.attrs["n_states"] = s.n_states
        t.attrs["n_inputs"] = s.n_inputs
        ds(t, "succ_ptr", s.succ_ptr)
        ds(t, "succ", s.succ.astype(np.int32))
        ds(t, "cost", s.cost)
    sets = f.create_group("sets")
    ds(sets, "target", _u8(a.target))
    ds(sets, "obstacle", _u8(a.obstacle))
    if a.safety:
        ds(sets, "safe", _u8(a.safe))
    c = f.create_group("controller")
    c.attrs["optimal"] = bool(a.optimal)
    c.attrs["value_semantics"] = a.value_semantics
    # a reach-avoid value function is written raw: its finite entries barely
    # compress (x2.5 overall, from the inf cells) and gzip would dominate the
    # time of patching a large controller in place; a safety controller's
    # (0 or inf) shrinks 150-fold, in less time than the raw write takes
    ds(c, "value", a.controller.value, compress=a.safety, shuffle=False)
    ds(c, "input", a.controller.input.astype(_input_dtype(a.n_inputs)))
    if a.safety:
        # (a Deferred ``allowed`` is in the packed layout, filled later)
        allowed = a.controller.allowed
        if isinstance(allowed, Deferred):
            packed = allowed
        else:
            # (up to 8 inputs the controller's own row bytes are the packing)
            bits = getattr(a.controller, "row_bits", None)
            packed = bits[:, None] if bits is not None else pack_allowed(allowed)
        ds(c, "allowed", packed)
    write_chunks(pending)
    h = f.create_group("history")
    h.attrs["insertions"] = json.dumps(a.history, default=_json_default)
    # the attributes' own checksum (variable-length strings live in HDF5's
    # global heap, which carries none), computed from what a reader reads
    f.attrs["attrs_sha256"] = np.bytes_(attributes_sha256(f))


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
    _save(path, a, None)


def save_blockwise(path, a: Artifact, fill):
    """Write ``a`` atomically, its :class:`Deferred` datasets piece by piece.

    The file is laid out by the same code as :func:`save`; then ``fill(f)``
    writes the deferred datasets (``f["controller/value"][a:b] = ...``)
    into the open temp file, which is renamed over ``path`` only when
    ``fill`` returned.  Any exception leaves ``path`` untouched.
    """
    _save(path, a, fill)


def _save(path, a, fill):
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(d, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    _remove_stale_temps(path)
    try:
        with h5py.File(tmp, "w", libver=LIBVER) as f:
            _write(f, a)
            if fill is not None:
                fill(f)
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
#: Datasets a file may hold (absent: the default the reader documents).
_OPTIONAL = {"ode": {"transitions/measurement_error": 1, "sets/safe": 1, "controller/allowed": 2},
             "finite": {"sets/safe": 1, "controller/allowed": 2}}
#: Optional datasets a safety controller must hold.
_SAFETY = ("sets/safe", "controller/allowed")
_COMMON = {"sets/target": 1, "sets/obstacle": 1, "controller/value": 1, "controller/input": 1}

#: What each dataset must hold: "int", "float" or "bool" (an integer type holding 0/1).
_KINDS = {"grid/lower": "float", "grid/upper": "float", "grid/counts": "int",
          "grid/periodic": "bool", "inputs": "float", "transitions/dep_dims": "int",
          "transitions/off_lo": "int", "transitions/ext": "int", "transitions/valid": "bool",
          "transitions/cost_dims": "int", "transitions/cost": "float",
          "transitions/radius": "float", "transitions/succ_ptr": "int",
          "transitions/succ": "int", "sets/target": "bool", "sets/obstacle": "bool",
          "controller/value": "float", "controller/input": "int",
          "transitions/measurement_error": "float", "sets/safe": "bool",
          "controller/allowed": "int"}

#: The largest grid (cells) and the most inputs a controller file may have:
#: the kernels index cells and classes with 32-bit integers.
MAX_CELLS = 2**31 - 1
MAX_INPUTS = 2**31 - 1

VALUE_SEMANTICS = ("optimal", "lower-bound", "closed-loop", "stale", "safety")


class _Damaged(Exception):
    """A validation failure: ``what`` is wrong (the message's middle part)."""

    def __init__(self, what):
        super().__init__(what)
        self.what = what


def _first_bad(key, a, bad, expected):
    """Raise _Damaged naming the first entry of ``a`` where ``bad`` holds."""
    where = np.argwhere(bad)[0]
    idx = int(where[0]) if a.ndim == 1 else tuple(int(i) for i in where)
    v = a[tuple(where)]
    shown = f"{float(v):g}" if np.issubdtype(a.dtype, np.floating) else f"{int(v)}"
    raise _Damaged(f"dataset /{key}: entry {idx} is {shown}, expected {expected}")


def _check_range(key, a, lo, hi, expected=None):
    """Integers of ``a`` within ``lo .. hi`` (inclusive; each may be an array
    broadcast against ``a``)."""
    if a.size == 0:
        return
    if np.isscalar(lo) and np.isscalar(hi):
        if lo <= a.min() and a.max() <= hi:
            return
    bad = (a < lo) | (a > hi)
    if bad.any():
        _first_bad(key, a, bad, expected or f"{lo} .. {hi}")


def _check_float(key, a, positive=False, nonneg=False, finite=True):
    """Floats of ``a`` not NaN; finite unless ``finite`` is false; > 0 or >= 0
    on request (inf counts as > 0)."""
    if a.size == 0:
        return
    with np.errstate(invalid="ignore"):
        if positive:
            bad = ~(a > 0)
            what = "a number > 0"
        elif nonneg:
            bad = ~(a >= 0)
            what = "a number >= 0"
        else:
            bad = np.isnan(a)
            what = "a number"
        if finite:
            bad = bad | ~np.isfinite(a)
            what = what.replace("a number", "a finite number")
    if bad.any():
        _first_bad(key, a, bad, what)


def _check_dims(key, a, d):
    """A sorted list of distinct state dimensions."""
    _check_range(key, a, 0, d - 1, f"a state dimension 0 .. {d - 1}")
    if a.size > 1 and not np.all(np.diff(a) > 0):
        raise _Damaged(f"dataset /{key}: dimensions {a.tolist()} are not sorted and distinct")


def _cells(counts, dims):
    """Number of cells of the sub-grid over ``dims`` (Python int, no overflow)."""
    n = 1
    for i in dims:
        n *= int(counts[int(i)])
    return n


def _json_list(attrs, key):
    v = attrs.get(key, "[]")
    if isinstance(v, bytes):
        v = v.decode()
    try:
        out = json.loads(v)
    except (TypeError, ValueError):
        raise _Damaged(f"attribute {key} is not JSON") from None
    if not isinstance(out, list):
        raise _Damaged(f"attribute {key} is not a JSON list")
    return out


def _names(lst, key, n):
    if len(lst) != n or not all(isinstance(x, str) for x in lst):
        raise _Damaged(f"attribute {key} holds {len(lst)} entries, expected {n} names")
    return tuple(lst)


def _attr_str(attrs, key, default=""):
    v = attrs.get(key, default)
    if isinstance(v, bytes):
        v = v.decode()
    if not isinstance(v, str):
        raise _Damaged(f"attribute {key} is not a string")
    return v


def _attr_int(attrs, key, lo, hi):
    v = attrs.get(key)
    try:
        iv = int(v)
    except (TypeError, ValueError, OverflowError):
        raise _Damaged(f"attribute {key} is missing or not an integer") from None
    if isinstance(v, (float, np.floating)) and v != iv:
        raise _Damaged(f"attribute {key} is not an integer")
    if not lo <= iv <= hi:
        raise _Damaged(f"attribute {key} is {iv}, expected {lo} .. {hi}")
    return iv


def _read_arrays(f, kind):
    """Every required dataset, checked for presence, dimensionality and type."""
    arrays = {}
    optional = _OPTIONAL[kind]
    for key, ndim in {**_REQUIRED[kind], **_COMMON, **optional}.items():
        if key in optional and key not in f:
            continue
        if key not in f or not isinstance(f[key], h5py.Dataset):
            raise _Damaged(f"dataset /{key} is missing")
        ds = f[key]
        if ds.ndim != ndim:
            raise _Damaged(f"dataset /{key} has {ds.ndim} dimensions, expected {ndim}")
        a = ds[()]
        want = _KINDS[key]
        k = a.dtype.kind
        if (want == "float" and k != "f") or (want in ("int", "bool") and k not in "iub"):
            raise _Damaged(f"dataset /{key} holds {a.dtype} values, expected "
                           + ("floats" if want == "float" else "integers"))
        if want == "bool":
            _check_range(key, a, 0, 1, "0 or 1")
        arrays[key] = a
    return arrays


def _validate_ode(arrays, state_names, input_names):
    """Check everything the kernels index with in a box abstraction; returns
    ``(N, nu)``.  Also clamps, in memory, extents wider than a non-periodic
    domain to ``counts + 1`` (such a pair fails at every cell either way)."""
    lower, upper = arrays["grid/lower"], arrays["grid/upper"]
    counts, periodic = arrays["grid/counts"], arrays["grid/periodic"]
    d = counts.shape[0]
    if d == 0:
        raise _Damaged("dataset /grid/counts is empty: a grid has at least one dimension")
    for key in ("grid/lower", "grid/upper", "grid/periodic"):
        if arrays[key].shape != (d,):
            raise _Damaged(f"dataset /{key} has {arrays[key].shape[0]} entries, expected {d} "
                           "(one per dimension of /grid/counts)")
    _check_float("grid/lower", lower)
    _check_float("grid/upper", upper)
    if not np.all(upper > lower):
        i = int(np.argmin(upper > lower))
        raise _Damaged(f"datasets /grid/lower, /grid/upper: dimension {i} has lower "
                       f"{float(lower[i]):g} >= upper {float(upper[i]):g}")
    _check_range("grid/counts", counts, 1, MAX_CELLS, "a cell count >= 1")
    N = _cells(counts, range(d))
    if N > MAX_CELLS:
        raise _Damaged(f"dataset /grid/counts: {counts.tolist()} make {N} cells, more than "
                       f"{MAX_CELLS}")
    if len(state_names) != d:
        raise _Damaged(f"attribute state_names holds {len(state_names)} names, expected {d}")
    inputs = arrays["inputs"]
    nu = inputs.shape[0]
    if nu < 1 or inputs.shape[1] < 1:
        raise _Damaged(f"dataset /inputs has shape {inputs.shape}, expected at least one "
                       "input symbol of at least one dimension")
    _check_float("inputs", inputs)
    if len(input_names) != inputs.shape[1]:
        raise _Damaged(f"attribute input_names holds {len(input_names)} names, expected "
                       f"{inputs.shape[1]} (the columns of /inputs)")
    dep, cdims = arrays["transitions/dep_dims"], arrays["transitions/cost_dims"]
    _check_dims("transitions/dep_dims", dep, d)
    _check_dims("transitions/cost_dims", cdims, d)
    n_class, n_cost = _cells(counts, dep), _cells(counts, cdims)
    for key, shape in (("transitions/off_lo", (n_class, nu, d)),
                       ("transitions/ext", (n_class, nu, d)),
                       ("transitions/valid", (n_class, nu)),
                       ("transitions/cost", (n_cost, nu)),
                       ("transitions/radius", (nu, d))):
        if arrays[key].shape != shape:
            raise _Damaged(f"dataset /{key} has shape {arrays[key].shape}, expected {shape} "
                           "for this grid, dep_dims/cost_dims and inputs")
    per = periodic.astype(bool)
    n = counts.astype(np.int64)
    ext = arrays["transitions/ext"]
    # a periodic extent never exceeds the count; a non-periodic one may be
    # anything >= 1 (wider than the domain: the pair fails everywhere)
    cap = np.where(per, n, np.iinfo(np.int64).max)
    _check_range("transitions/ext", ext, 1, cap,
                 "an extent >= 1 (and at most the count in a periodic dimension)")
    wide = ~per & (ext.max(axis=(0, 1)) > n + 1) if ext.size else np.zeros(d, bool)
    if wide.any():
        arrays["transitions/ext"] = np.minimum(ext, np.where(per, n, n + 1)).astype(np.int32)
    big = np.iinfo(np.int32).max // 2
    _check_range("transitions/off_lo", arrays["transitions/off_lo"], -big, big,
                 f"an offset within +-{big}")
    _check_float("transitions/cost", arrays["transitions/cost"], positive=True)
    _check_float("transitions/radius", arrays["transitions/radius"], nonneg=True)
    z = arrays.get("transitions/measurement_error")
    if z is not None:
        if z.shape != (d,):
            raise _Damaged(f"dataset /transitions/measurement_error has {z.shape[0]} entries, "
                           f"expected {d} (one per state)")
        _check_float("transitions/measurement_error", z, nonneg=True)
    return N, nu


def _validate_finite(t, arrays, state_names, input_names):
    n = _attr_int(t, "n_states", 1, MAX_CELLS)
    nu = _attr_int(t, "n_inputs", 1, MAX_INPUTS)
    if n * nu > MAX_CELLS:
        raise _Damaged(f"{n} states x {nu} inputs make more than {MAX_CELLS} pairs")
    ptr, succ = arrays["transitions/succ_ptr"], arrays["transitions/succ"]
    if ptr.shape[0] != n * nu + 1:
        raise _Damaged(f"dataset /transitions/succ_ptr has {ptr.shape[0]} entries, expected "
                       f"{n * nu + 1} (states x inputs + 1)")
    if ptr[0] != 0:
        raise _Damaged(f"dataset /transitions/succ_ptr starts at {int(ptr[0])}, expected 0")
    steps = np.diff(ptr)
    if steps.size and steps.min() < 0:
        i = int(np.argmax(steps < 0))
        raise _Damaged(f"dataset /transitions/succ_ptr decreases at entry {i + 1} "
                       f"({int(ptr[i])} -> {int(ptr[i + 1])})")
    if int(ptr[-1]) != succ.shape[0]:
        raise _Damaged(f"dataset /transitions/succ_ptr ends at {int(ptr[-1])}, expected "
                       f"{succ.shape[0]} (the length of /transitions/succ)")
    _check_range("transitions/succ", succ, 0, n - 1, f"a state 0 .. {n - 1}")
    if arrays["transitions/cost"].shape != (n * nu,):
        raise _Damaged(f"dataset /transitions/cost has {arrays['transitions/cost'].shape[0]} "
                       f"entries, expected {n * nu} (one per state and input)")
    _check_float("transitions/cost", arrays["transitions/cost"], positive=True)
    if len(state_names) != n:
        raise _Damaged(f"attribute state_names holds {len(state_names)} names, expected {n}")
    if len(input_names) != nu:
        raise _Damaged(f"attribute input_names holds {len(input_names)} names, expected {nu}")
    return n, nu


def _validate_common(arrays, N, nu):
    for key in _COMMON:
        if arrays[key].shape[0] != N:
            raise _Damaged(f"dataset /{key} has {arrays[key].shape[0]} entries, expected {N} "
                           "(one per cell)")
    _check_float("controller/value", arrays["controller/value"], nonneg=True, finite=False)
    _check_range("controller/input", arrays["controller/input"], -2, nu - 1,
                 f"-2 (target), -1 (no input) or an input 0 .. {nu - 1}")


def _validate_safety(arrays, N, nu, semantics):
    """The datasets of a safety controller: the safe set, the packed
    permissive input sets, and the views derived from them (value 0 exactly
    on the cells with an allowed input, ``inf`` elsewhere; the stored input
    an allowed one, -1 off the winning set; no target).  Returns the
    (N, nu) bool allowed sets."""
    for key in _SAFETY:
        if key not in arrays:
            raise _Damaged(f"dataset /{key} is missing (a safety controller holds it)")
    if semantics != "safety":
        raise _Damaged(f"attribute /controller value_semantics is {semantics!r}, expected "
                       "'safety' for a safety controller")
    safe = arrays["sets/safe"]
    if safe.shape[0] != N:
        raise _Damaged(f"dataset /sets/safe has {safe.shape[0]} entries, expected {N} "
                       "(one per cell)")
    packed = arrays["controller/allowed"]
    nb = (nu + 7) // 8
    if packed.shape != (N, nb):
        raise _Damaged(f"dataset /controller/allowed has shape {packed.shape}, expected "
                       f"{(N, nb)} (cells x ceil(inputs / 8) bytes)")
    _check_range("controller/allowed", packed, 0, 255, "a byte 0 .. 255")
    packed = packed.astype(np.uint8, copy=False)
    if nu % 8 and packed.size and (packed[:, -1] >> (nu % 8)).any():
        row = int(np.argmax((packed[:, -1] >> (nu % 8)) != 0))
        raise _Damaged(f"dataset /controller/allowed: row {row} sets a bit beyond input "
                       f"{nu - 1}")
    allowed = unpack_allowed(packed, nu)
    win = row_any(allowed)
    value, inp = arrays["controller/value"], arrays["controller/input"]
    bad = np.where(win, value != 0, value != np.inf)
    if bad.any():
        _first_bad("controller/value", value, bad,
                   "0 where the cell has an allowed input, inf elsewhere (a safety controller)")
    if arrays["sets/target"].any():
        _first_bad("sets/target", arrays["sets/target"], arrays["sets/target"] != 0,
                   "0 (a safety controller has no target)")
    ok = np.where(win, inp >= 0, inp == -1)
    sel = np.flatnonzero(ok & win)
    ok[sel] = allowed[sel, inp[sel].astype(np.int64)]
    if not ok.all():
        _first_bad("controller/input", inp, ~ok,
                   "an allowed input of the cell (-1 where none is allowed)")
    return allowed


def _attrs(obj):
    return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in obj.attrs.items()}


def _all_attrs(f):
    """The attributes of the root and of every group: {group: {name: value}}."""
    out = {"/": _attrs(f)}
    for name, obj in f.items():
        if isinstance(obj, h5py.Group):
            out[name] = _attrs(obj)
    return out


def attributes_sha256(f):
    """The checksum of an open file's attributes that format 1.1 stores as
    the root attribute ``attrs_sha256`` (SHA-256, hex, of every attribute of
    the root and of the top-level groups but ``attrs_sha256`` itself, as
    canonical JSON): a writer that changes attributes stores it anew."""
    return _attrs_digest(_all_attrs(f))


def _attrs_digest(groups):
    """SHA-256 (hex) of every attribute but ``attrs_sha256`` itself, in a
    canonical JSON form."""
    canon = {g: {k: v for k, v in sorted(a.items()) if k != "attrs_sha256"}
             for g, a in sorted(groups.items())}
    text = json.dumps(canon, sort_keys=True, default=_json_default, ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _read_raw(f):
    """Everything :func:`_parse` needs, read out of the open file into plain
    Python and numpy objects (all HDF5 access happens here)."""
    groups = _all_attrs(f)
    raw = {"attrs": groups["/"], "groups": groups}
    if raw["attrs"].get("format") != FORMAT_NAME:
        return raw
    kind = raw["attrs"].get("kind")
    if kind not in _REQUIRED:
        return raw
    raw["arrays"] = _read_arrays(f, kind)
    for name in ("transitions", "controller", "history"):
        raw[name] = groups.get(name, {})
    return raw


def _parse(raw, path):
    """Validate what :func:`_read_raw` read and build the :class:`Artifact`."""
    attrs = raw["attrs"]
    if attrs.get("format") != FORMAT_NAME:
        raise ArtifactError(f"{path}: not a symctl controller file (no '{FORMAT_NAME}' format "
                            "attribute); was it written by `symctl synthesize`?")
    major = _attr_int(attrs, "format_major", -2**62, 2**62) if "format_major" in attrs else -1
    minor = _attr_int(attrs, "format_minor", -2**62, 2**62) if "format_minor" in attrs else 0
    if major > FORMAT_MAJOR:
        raise ArtifactError(f"{path}: controller format {major}.{minor} is newer than this "
                            f"symctl ({__version__}) reads ({FORMAT_MAJOR}.x); upgrade symctl")
    if major < 1:
        raise _Damaged("format version missing")
    stored = attrs.get("attrs_sha256")
    if stored is not None and stored != _attrs_digest(raw["groups"]):
        raise _Damaged("the attributes do not match their checksum attrs_sha256")
    for g, a in raw["groups"].items():
        for k, v in a.items():
            if isinstance(v, str):
                try:
                    v.encode("utf-8")
                except UnicodeEncodeError:
                    raise _Damaged(f"attribute {k} of {g} is not valid UTF-8") from None
    kind = _attr_str(attrs, "kind")
    if kind not in _REQUIRED:
        raise _Damaged(f"unknown kind {kind!r}")
    arrays = raw["arrays"]
    meta = {k: v for k, v in attrs.items() if k != "spec_text"}
    state_names = _json_list(attrs, "state_names")
    input_names = _json_list(attrs, "input_names")
    spec_text = _attr_str(attrs, "spec_text")
    name = _attr_str(attrs, "spec_name")
    if kind == "ode":
        N, nu = _validate_ode(arrays, state_names, input_names)
    else:
        N, nu = _validate_finite(raw["transitions"], arrays, state_names, input_names)
    _validate_common(arrays, N, nu)
    objective = _attr_str(attrs, "objective", "reach-avoid")
    if objective not in OBJECTIVES:
        raise ArtifactError(f"{path}: controller objective {objective!r} is unknown to this "
                            f"symctl ({__version__}, which reads: {', '.join(OBJECTIVES)}); "
                            "upgrade symctl")
    state_names = _names(state_names, "state_names", len(state_names))
    input_names = _names(input_names, "input_names", len(input_names))
    history = _json_list(raw["history"], "insertions")
    if not all(isinstance(h, dict) for h in history):
        raise _Damaged("attribute /history insertions is not a list of JSON objects")
    c = raw["controller"]
    optimal = bool(c.get("optimal", True))
    semantics = _attr_str(c, "value_semantics", "optimal" if optimal else "stale")
    if semantics not in VALUE_SEMANTICS:
        raise _Damaged(f"attribute /controller value_semantics is {semantics!r}, expected one of "
                       + ", ".join(VALUE_SEMANTICS))
    if objective == "safety":
        allowed = _validate_safety(arrays, N, nu, semantics)
    elif semantics == "safety":
        raise _Damaged("attribute /controller value_semantics is 'safety' in a reach-avoid "
                       "controller")
    if kind == "ode":
        grid = Grid(lower=arrays["grid/lower"].astype(np.float64, copy=False),
                    upper=arrays["grid/upper"].astype(np.float64, copy=False),
                    counts=arrays["grid/counts"].astype(np.int64, copy=False),
                    periodic=arrays["grid/periodic"].astype(bool, copy=False), names=state_names)
        ab = BoxAbstraction(grid=grid, inputs=arrays["inputs"].astype(np.float64, copy=False),
                            dep_dims=arrays["transitions/dep_dims"].astype(np.int64, copy=False),
                            off_lo=arrays["transitions/off_lo"].astype(np.int32, copy=False),
                            ext=arrays["transitions/ext"].astype(np.int32, copy=False),
                            valid=arrays["transitions/valid"].astype(bool, copy=False),
                            cost_dims=arrays["transitions/cost_dims"].astype(np.int64, copy=False),
                            cost=arrays["transitions/cost"].astype(np.float64, copy=False),
                            radius=arrays["transitions/radius"].astype(np.float64, copy=False),
                            measurement_error=arrays.get("transitions/measurement_error"))
        system = None
    else:
        ab = None
        system = CsrArrays(N, nu, arrays["transitions/succ_ptr"], arrays["transitions/succ"],
                           arrays["transitions/cost"])
    if objective == "safety":
        ctrl = SafetyPolicy(allowed)
        safe = arrays["sets/safe"].astype(bool, copy=False)
    else:
        ctrl = Policy(arrays["controller/value"].astype(np.float64, copy=False),
                          arrays["controller/input"].astype(np.int32, copy=False))
        safe = None
    return Artifact(kind=kind, name=name, spec_text=spec_text, abstraction=ab, system=system,
                    state_names=state_names, input_names=input_names,
                    target=arrays["sets/target"].astype(bool, copy=False),
                    obstacle=arrays["sets/obstacle"].astype(bool, copy=False), controller=ctrl,
                    optimal=optimal, value_semantics=semantics, history=history, meta=meta,
                    objective=objective, safe=safe)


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
        try:
            with h5py.File(path, "r") as f:
                raw = _read_raw(f)
        except _Damaged:
            raise
        except Exception as e:
            # h5py and the HDF5 library report damaged files in many ways: a
            # failed checksum (fletcher32 on every dataset, checksummed
            # metadata), a truncated file, a broken B-tree, an unreadable type
            msg = str(e)
            if "signature" in msg or "not an HDF5" in msg.lower():
                raise ArtifactError(f"{path}: not an HDF5 file, expected a symctl "
                                    "controller") from None
            first = msg.splitlines()[0] if msg else type(e).__name__
            if len(first) > 200:
                first = first[:200] + "..."
            raise _Damaged(first) from None
        return _parse(raw, path)
    except _Damaged as e:
        raise ArtifactError(f"{path}: damaged controller file ({e.what}); re-run "
                            "`symctl synthesize`") from None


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
