"""Build the ahead-of-time compiled kernels (:mod:`symctl.kernels.compiled`).

``python -m symctl.kernels.aot_build`` (``make install`` runs it):

1. warms the groups of :mod:`symctl.warmup` that the compiled kernels
   cover (``COMPILED_GROUPS``: all of them) with numba's kernels, so that
   every entry point of :data:`compiled.EXPORTS` holds the specializations
   (argument types) a synthesis, in-process or in blocks, uses;
2. exports each of those specializations with numba's ``pycc`` (plus the
   8- and 16-bit counter types of ``dijkstra_box``, chosen by the largest box
   volume; boxes of more than 65,535 cells run numba's kernel) into the
   extension module ``symctl/kernels/_aot_<hash><suffix>``, built in a
   temporary directory, for this CPU's model *and features* as numba's JIT
   targets them (pycc alone takes the model's default features; on this
   project's virtual machine, whose CPU reports a model it does not quite
   match, the repair's ``dijkstra`` ran 1.6 times slower that way);
3. renames the module into place under a name that holds the hash of the
   kernel sources (``_aot_<hash>``), then the index ``_aot.json`` (the
   module's name; each export's kernel module, name and dispatch key; the
   hash of the kernel sources; numpy's major version; the CPU it was
   compiled for), also by rename, and removes older modules: an index only
   ever names a complete module compiled from the sources it records, and
   a build that fails or is killed leaves the previous build usable (or
   unused, when the sources changed).

Every export is compiled with numba's ``release_gil`` flag (pycc's own
flags leave it off): its wrapper releases the GIL while the compiled code
runs, as numba's dispatcher does for a ``nogil=True`` kernel, so a progress
bar's thread and a Dask worker's event loop keep running beside it; the
index records it (``"nogil": true``).

Needs a C compiler (pycc compiles a small C wrapper); without one it prints
why and exits 0: everything runs with numba's kernels as before.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import sysconfig
import tempfile
import time
import warnings

from . import compiled

#: Extra counter types of ``dijkstra_box`` (argument 13, ``cnt``).
_CNT_ARG = 13
_CNT_TYPES = ("uint8", "uint16")  # (larger boxes: numba's kernel)


def _key(t):
    """The dispatch key of a numba type (:func:`compiled.arg_key`), or None."""
    import numpy as np
    from numba.core import types

    if isinstance(t, types.Array):
        if t.layout not in "CFA" or not t.aligned:
            return None
        dt = np.dtype(str(t.dtype))
        return f"{dt.str}{t.ndim}{t.layout}{'' if t.mutable else 'r'}"
    if isinstance(t, (types.Integer, types.Float, types.Boolean)):
        return np.dtype(str(t) if not isinstance(t, types.Boolean) else "bool").str
    if isinstance(t, types.BaseTuple):
        keys = [_key(e) for e in t.types]
        return None if None in keys else "(" + ",".join(keys) + ")"
    return None


def specializations():
    """``[(module, name, py_func, signature, keys)]``: every specialization of the
    exported entry points that numba's dispatchers hold in this process, and
    the counter-type variants of ``dijkstra_box``."""
    import importlib

    from numba.core import types

    out = []
    for module, names in compiled.EXPORTS.items():
        mod = importlib.import_module(compiled.module_path(module))
        for name in names:
            disp = getattr(mod, name)
            sigs = []
            for argtys, cres in disp.overloads.items():
                sigs.append(cres.signature.return_type(*argtys))
            if (module, name) == ("boxsolve", "dijkstra_box"):
                extra = []
                for s in sigs:
                    for ct in _CNT_TYPES:
                        a = list(s.args)
                        a[_CNT_ARG] = types.Array(getattr(types, ct), 1, "C")
                        extra.append(s.return_type(*a))
                sigs += extra
            seen = set()
            for s in sigs:
                keys = tuple(_key(t) for t in s.args)
                if None in keys or keys in seen:
                    continue
                seen.add(keys)
                out.append((module, name, disp.py_func, s, keys))
    return out


def _warm_large_only():
    """The entry points that only large problems call (none of the warm-up's
    tiny ones does), called once with the argument types of those calls."""
    import numpy as np

    from . import insertion as K

    # insertion._first_values: a stopgap that rewrote more than 2**16 cells
    K.first_values(np.zeros(2, np.int64), np.zeros(2, np.int32), 2)


def build(verbose=True):
    """Build the module and its index (module docstring); returns the
    number of exports, or 0 when the build is not possible here (it says
    why on stderr when ``verbose``)."""
    import numpy as np

    from .. import warmup

    def skip(why):
        if verbose:
            print(f"symctl: ahead-of-time kernels not built ({why}); numba's kernels are used",
                  file=sys.stderr)
        return 0

    t0 = time.perf_counter()
    sources = compiled.source_hash()  # (what is compiled: the sources imported now)
    with compiled.disabled():
        warmup.warm(warmup.COMPILED_GROUPS)
        _warm_large_only()
    specs = specializations()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    # the module's name holds the sources' hash: a process that read the
    # previous index imports the previous module, never a new one under an
    # old index
    name = f"_aot_{sources[:12]}"
    tmp = tempfile.mkdtemp(prefix="symctl-aot-")
    # the CPU's own features, as numba's JIT targets them (pycc takes the
    # CPU model's defaults, which a virtual machine's CPU need not have)
    from numba.core import codegen

    aot_cg = getattr(codegen, "AOTCPUCodegen", None)
    saved = getattr(aot_cg, "_customize_tm_features", None)
    if saved is not None and hasattr(aot_cg, "_get_host_cpu_features"):
        aot_cg._customize_tm_features = lambda self: self._get_host_cpu_features()
    # wrappers that release the GIL around the compiled code, as numba's
    # dispatcher does for ``nogil=True`` (pycc's own flags keep it)
    undo_nogil = _release_gil_flags()
    try:
        cc = CC(name, source_module="symctl.kernels")
        cc.output_dir = tmp
        cc.target_cpu = "host"
        cc.verbose = False
        exports = []
        for i, (module, kname, fn, sig, keys) in enumerate(specs):
            ex = f"{module}__{kname}__{i}"
            cc.export(ex, sig)(fn)
            exports.append({"module": module, "name": kname, "export": ex, "key": list(keys)})
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cc.compile()
        except Exception as e:  # no compiler, no Python headers, ...
            return skip(f"{type(e).__name__}: {e}")
        suffix = sysconfig.get_config_var("EXT_SUFFIX")
        built = os.path.join(tmp, name + suffix)
        if not os.path.exists(built):
            return skip("pycc wrote no module")  # pragma: no cover
        try:
            _install(built, name + suffix, {
                "module": name, "sources": sources, "numpy": np.__version__.split(".")[0],
                "cpu": compiled.cpu_tag(), "nogil": undo_nogil is not None, "exports": exports})
        except OSError as e:  # a read-only installation, a full disk
            return skip(f"cannot write into {compiled.HERE}: {e}")
    finally:
        if saved is not None:
            aot_cg._customize_tm_features = saved
        if undo_nogil is not None:
            undo_nogil()
        shutil.rmtree(tmp, ignore_errors=True)
    if verbose:
        print(f"symctl: {len(exports)} ahead-of-time kernels built in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return len(exports)


def _release_gil_flags():
    """Make pycc compile every export with numba's ``release_gil`` flag (its
    Python wrapper then releases the GIL while the compiled code runs, as
    numba's dispatcher does for a ``nogil=True`` kernel).  Returns a function
    that undoes it, or None where this numba has no such flag or pycc does
    not take its flags from ``numba.core.compiler.Flags`` (the module is then
    built as before, holding the GIL)."""
    try:
        from numba.pycc import compiler as pycc_compiler
    except ImportError:  # pragma: no cover - numba without pycc
        return None
    base = getattr(pycc_compiler, "Flags", None)
    if base is None or not hasattr(base(), "release_gil"):
        return None  # pragma: no cover - another numba layout

    class NoGilFlags(base):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    pycc_compiler.Flags = NoGilFlags

    def undo():
        pycc_compiler.Flags = base

    return undo


def _part(path):
    """A temporary name beside ``path`` (unique: builds may run at once)."""
    fd, part = tempfile.mkstemp(dir=os.path.dirname(path), prefix=".aot-", suffix=".tmp-build")
    os.close(fd)
    return part


def _install(built, filename, idx):
    """Rename the module into place, then the index, then remove the
    modules of older builds (a process that imported one keeps it)."""
    dst = os.path.join(compiled.HERE, filename)
    part = _part(dst)
    try:
        shutil.copyfile(built, part)
        os.chmod(part, 0o755)
        os.replace(part, dst)
        part = _part(compiled.INDEX)
        with open(part, "w") as f:
            json.dump(idx, f, indent=1)
        os.replace(part, compiled.INDEX)
    finally:
        if os.path.exists(part):
            os.unlink(part)
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    for f in os.listdir(compiled.HERE):
        if f.startswith("_aot") and f.endswith(suffix) and f != filename:
            try:
                os.unlink(os.path.join(compiled.HERE, f))
            except OSError:  # pragma: no cover - another build removed it
                pass


if __name__ == "__main__":  # pragma: no cover - make install
    build()
    sys.exit(0)
