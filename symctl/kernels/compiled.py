"""The kernels of synthesis, insertion, ``verify`` and block solves, compiled ahead of time.

A fresh process that calls a numba kernel pays for numba before its first
instruction: importing numba (about 0.13 s: its typing, lowering and
compiler packages), initialising LLVM and loading the object code from
numba's cache (0.02-0.08 s per kernel group), and about 100 MB of resident
memory.  On a small problem that is most of the run: SCOTS's maze solves in
0.17 s inside a 0.6 s process.

``make install`` therefore also compiles the entry points of an in-process
synthesis, of obstacle insertion, of ``symctl verify`` and of a block-wise
synthesis's workers (:data:`EXPORTS`)
ahead of time with numba's ``pycc`` into one
extension module, ``symctl/kernels/_aot_<hash><suffix>`` (see
:mod:`symctl.kernels.aot_build`).  It is the same numba code, compiled once
more for the argument types the warm-up saw; the module needs numpy at run
time, not numba.  This module, which imports neither, hands a caller each
kernel from there when it may, else numba's:

* :func:`kernels` ``(module, allow)`` returns a namespace for
  ``symctl.kernels.<module>``; each of its functions checks, per call, that
  an ahead-of-time compiled version exists for the arguments' types (dtype,
  dimensions, layout, writability: numba's own dispatch key) and calls it,
  and otherwise calls the numba dispatcher (importing numba then);
* the compiled module is used only when its index records the hash of the
  kernel sources it was compiled from and that hash equals the hash of the
  sources on disk now (any edit of ``symctl/kernels/*.py`` or
  ``symctl/rowsets.py`` turns it off until the next ``make install``), the
  same numpy major version and the same CPU (:func:`cpu_tag`);
* the builder compiles every export with numba's ``release_gil`` flag:
  the module's functions release the GIL while they run, as numba's
  ``nogil=True`` kernels do (:func:`releases_gil`, recorded in the index),
  so a progress thread and a Dask worker's event loop keep running beside
  them;
* :func:`allowed` is the policy: never with ``SYMCTL_AOT=0``; with a
  module that releases the GIL, always; with one that holds it (built by a
  numba without the flag), never in a task of a Dask worker (its event loop
  must keep answering the scheduler) nor for a large problem whose caller
  shows progress (the progress thread would stop).

Both versions are compiled from the same source by the same compiler, and
the tests run the oracle comparisons of the solvers, the safety game,
insertion and ``verify`` with each (``conftest.kernel_backend``;
``tests/test_compiled.py`` for this module itself): the same values and
inputs, bit for bit.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
#: The index written beside the extension module by the builder.
INDEX = os.path.join(HERE, "_aot.json")

#: The entry points compiled ahead of time, per kernel module: those of an
#: in-process synthesis (the affine abstraction; box and explicit systems,
#: reach-avoid and safety),
#: of obstacle insertion (Alg. 1's waves, the repair's closure and
#: re-solve), of ``symctl verify`` and of the block solves of a decomposed
#: synthesis (:mod:`symctl.blocks`, on Dask workers or in-process).
EXPORTS = {
    "affine": ("affine_boxes",),
    "blocks": ("box_round", "box_start", "csr_round", "csr_start"),
    "boxsolve": ("box_tables", "dijkstra_box", "canonical_box", "canonical_csr",
                 "gmin_per_class", "pred_room", "trans_tables"),
    "boxes": ("count_transitions", "max_box_volume"),
    "dijkstra": ("dijkstra",),
    "inverse": ("build_inverse", "build_inverse_deltas"),
    "insertion": ("affected_region", "backward_closure", "first_values", "stopgap_wave",
                  "stopgap_wave_sat"),
    "repair": ("canonical_cells", "repair_box"),
    "safety": ("box_available", "box_available_corners", "box_corners", "box_predecessors",
               "invariance", "invariance_corners", "invariance_csr"),
    "verify": ("box_pairs", "csr_pairs"),
    "rowsets": ("assign_inputs", "cells_of_bits", "fix_round", "rows_from_cells", "rows_of_cells",
                "rows_to_revisit"),
}

#: Kernel modules outside :mod:`symctl.kernels` (by their short name).
OUTSIDE = {"rowsets": "symctl.rowsets"}


def module_path(module):
    """The importable name of a kernel module given by its short name."""
    return OUTSIDE.get(module, f"symctl.kernels.{module}")


#: With a compiled module that holds the GIL: above this many pairs (cells x
#: inputs) a caller that shows progress gets numba's kernels (they release
#: the GIL for the progress thread); below, the solve takes well under a
#: second anyway.
PROGRESS_PAIRS = 1 << 23

_state = {}


def source_hash():
    """sha256 of the kernel sources (``symctl/kernels/*.py`` but this
    module, sorted by name, and ``symctl/rowsets.py``): what the compiled
    module must have been compiled from."""
    h = hashlib.sha256()
    files = [os.path.join(HERE, n) for n in sorted(os.listdir(HERE))
             if n.endswith(".py") and n != "compiled.py"]
    files.append(os.path.join(os.path.dirname(HERE), "rowsets.py"))
    for path in files:
        h.update(os.path.basename(path).encode())
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()


def cpu_tag():
    """The machine and, where ``/proc/cpuinfo`` exists, a hash of the CPU's
    model name and flags: compiled code for the host CPU runs only there."""
    tag = os.uname().machine if hasattr(os, "uname") else sys.platform
    try:
        with open("/proc/cpuinfo", "rb") as f:
            lines = [ln for ln in f.read().split(b"\n\n")[0].splitlines()
                     if ln.startswith((b"model name", b"flags"))]
        tag += ":" + hashlib.sha256(b"\n".join(lines)).hexdigest()[:16]
    except OSError:
        pass
    return tag


class disabled:
    """Context manager: numba's kernels only inside it (the warm-up fills
    numba's cache with them)."""

    def __enter__(self):
        _state["off"] = _state.get("off", 0) + 1
        return self

    def __exit__(self, *exc):
        _state["off"] -= 1
        return False


def _load():
    """``(module, {(kernel_module, name): {key: export}})``, or
    ``(None, reason)`` when no usable compiled module exists."""
    if "loaded" in _state:
        return _state["loaded"]
    res = (None, "not built (make install builds it)")
    try:
        with open(INDEX) as f:
            idx = json.load(f)
    except (OSError, ValueError):
        idx = None
    if idx is not None:
        if idx.get("sources") != source_hash():
            res = (None, "stale: the kernel sources changed since it was built")
        elif idx.get("numpy") != np.__version__.split(".")[0]:
            res = (None, "built for another numpy")
        elif idx.get("cpu") != cpu_tag():
            res = (None, "built on another CPU")
        else:
            try:
                mod = importlib.import_module(f"symctl.kernels.{idx['module']}")
            except (ImportError, KeyError) as e:
                res = (None, f"cannot be imported ({e})")
            else:
                table = {}
                for e in idx["exports"]:
                    table.setdefault((e["module"], e["name"]), {})[tuple(e["key"])] = e["export"]
                res = (mod, table)
                _state["nogil"] = bool(idx.get("nogil"))
    _state["loaded"] = res
    return res


def status():
    """``(True, n_exports)`` when the compiled module is usable, else
    ``(False, reason)``."""
    mod, t = _load()
    if mod is None:
        return False, t
    return True, sum(len(v) for v in t.values())


def _in_dask_task():
    """Whether this thread runs a task of a Dask worker."""
    d = sys.modules.get("distributed")
    if d is None:
        return False
    try:
        d.get_worker()
    except Exception:
        return False
    return True


def releases_gil():
    """Whether the compiled module's functions release the GIL while they run
    (the index records how it was built: :mod:`symctl.kernels.aot_build`)."""
    return _load()[0] is not None and bool(_state.get("nogil"))


def allowed(pairs=0, progress=False):
    """Whether a caller may use the compiled kernels (module docstring)."""
    if os.environ.get("SYMCTL_AOT", "1") == "0" or _state.get("off"):
        return False
    if _load()[0] is None:
        return False
    if releases_gil():
        return True
    if _in_dask_task():
        return False
    return not (progress and pairs > PROGRESS_PAIRS)


def arg_key(a):
    """The dispatch key of one argument, as the builder derives it from the
    numba type: ``dtype.str + ndim + layout (+ 'r' when read-only)`` for an
    array, ``dtype.str`` for a scalar, ``(key,key,...)`` for a tuple; None
    for anything else."""
    if isinstance(a, np.ndarray):
        fl = a.flags
        lay = "C" if fl.c_contiguous else ("F" if fl.f_contiguous else "A")
        return f"{a.dtype.str}{a.ndim}{lay}{'' if fl.writeable else 'r'}"
    if isinstance(a, bool):
        return "|b1"
    if isinstance(a, int):
        return "<i8" if -(1 << 63) <= a < (1 << 63) else None
    if isinstance(a, float):
        return "<f8"
    if isinstance(a, np.generic):
        return a.dtype.str
    if isinstance(a, tuple):
        keys = [arg_key(e) for e in a]
        return None if None in keys else "(" + ",".join(keys) + ")"
    return None


#: Calls per path, for the tests: {"aot": n, "jit": n}.
CALLS = {"aot": 0, "jit": 0}


class _Kernel:
    """One kernel: the compiled version for the argument types it was
    compiled for, numba's otherwise."""

    __slots__ = ("module", "name", "mod", "table")

    def __init__(self, module, name, mod, table):
        self.module, self.name, self.mod, self.table = module, name, mod, table

    def __repr__(self):
        return f"<{module_path(self.module)}.{self.name}, ahead-of-time compiled where it can>"

    def __call__(self, *args):
        ex = self.table.get(tuple(arg_key(a) for a in args))
        if ex is not None:
            CALLS["aot"] += 1
            return getattr(self.mod, ex)(*args)
        CALLS["jit"] += 1
        return getattr(importlib.import_module(module_path(self.module)), self.name)(*args)


class _Namespace:
    def __init__(self, module, mod, table):
        self._module, self._mod, self._table = module, mod, table

    def __getattr__(self, name):
        t = self._table.get((self._module, name))
        if t is None:
            f = getattr(importlib.import_module(module_path(self._module)), name)
        else:
            f = _Kernel(self._module, name, self._mod, t)
        setattr(self, name, f)
        return f


def kernels(module, allow=True):
    """The functions of ``symctl.kernels.<module>`` (or ``symctl.rowsets``):
    the compiled ones where
    ``allow`` and they exist (per call, for the argument types they were
    compiled for), numba's otherwise.  With ``allow`` False, or without a
    usable compiled module, the numba module itself.

    Parameters
    ----------
    module : str
        A kernel module's name, e.g. ``"boxsolve"``.
    allow : bool
        Usually :func:`allowed` of the caller's problem.
    """
    mod, table = _load() if allow else (None, None)
    if mod is None or not any(m == module for m, _ in table):
        return importlib.import_module(module_path(module))
    key = ("ns", module)
    if key not in _state:
        _state[key] = _Namespace(module, mod, table)
    return _state[key]


def get(module, pairs=0, progress=False):
    """``kernels(module, allowed(pairs, progress))``: the kernels for a
    caller's problem of ``pairs`` (cell, input) pairs, which shows progress
    or not."""
    return kernels(module, allowed(pairs, progress))


if __name__ == "__main__":  # pragma: no cover - a diagnostic for users
    ok, what = status()
    print(f"ahead-of-time kernels: {what} entry points, usable" if ok
          else f"ahead-of-time kernels: {what}; numba's kernels are used")
    sys.exit(0 if ok else 1)
