"""Build the ahead-of-time compiled kernels (:mod:`symctl.kernels.compiled`).

``python -m symctl.kernels.aot_build`` (``make install`` runs it):

1. warms every group of :mod:`symctl.warmup` but ``blocks`` with numba's
   kernels, so that every entry point of :data:`compiled.EXPORTS`
   holds the specializations (argument types) an in-process synthesis uses;
2. exports each of those specializations with numba's ``pycc`` (plus the
   8- and 16-bit counter types of ``dijkstra_box``, chosen by the largest box
   volume; boxes of more than 65,535 cells run numba's kernel) into the
   extension module ``symctl/kernels/_aot<suffix>``, built in a temporary
   directory;
3. renames the module into place and writes the index ``_aot.json`` (each
   export's module, name and dispatch key; the hash of the kernel sources;
   numpy's major version; the CPU it was compiled for) last, also by rename:
   a build that fails or is killed leaves no index that names a missing
   or partial module.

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
    """``[(module, name, py_func, signature)]``: every specialization of the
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


def cpu_tag():
    """What the compiled code is tied to: the machine and, on Linux, the CPU
    model and its flags (compared at load time by :mod:`compiled`)."""
    return compiled.cpu_tag()


def build(verbose=True):
    """Build the module and its index (module docstring); returns the
    number of exports, or 0 when the build is not possible here."""
    import numpy as np

    from .. import warmup

    t0 = time.perf_counter()
    with compiled.disabled():
        warmup.warm(("solver", "insertion", "simulation", "safety", "verify"))
    specs = specializations()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    tmp = tempfile.mkdtemp(prefix="symctl-aot-")
    try:
        cc = CC("_aot", source_module="symctl.kernels")
        cc.output_dir = tmp
        cc.target_cpu = "host"
        cc.verbose = False
        exports = []
        for i, (module, name, fn, sig, keys) in enumerate(specs):
            ex = f"{module}__{name}__{i}"
            cc.export(ex, sig)(fn)
            exports.append({"module": module, "name": name, "export": ex, "key": list(keys)})
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cc.compile()
        except Exception as e:  # no compiler, no Python headers, ...
            if verbose:
                print(f"symctl: ahead-of-time kernels not built ({type(e).__name__}: {e}); "
                      f"numba's kernels are used", file=sys.stderr)
            return 0
        suffix = sysconfig.get_config_var("EXT_SUFFIX")
        built = [f for f in os.listdir(tmp) if f.startswith("_aot") and f.endswith(suffix)]
        if not built:
            return 0  # pragma: no cover - pycc wrote nothing
        dst = os.path.join(compiled.HERE, "_aot" + suffix)
        # the index goes first (no index: the module is not used), then the
        # module, then the new index
        try:
            os.unlink(compiled.INDEX)
        except FileNotFoundError:
            pass
        part = dst + ".tmp-build"
        shutil.copyfile(os.path.join(tmp, built[0]), part)
        os.replace(part, dst)
        idx = {"sources": compiled.source_hash(), "numpy": np.__version__.split(".")[0],
               "cpu": compiled.cpu_tag(), "exports": exports}
        part = compiled.INDEX + ".tmp-build"
        with open(part, "w") as f:
            json.dump(idx, f, indent=1)
        os.replace(part, compiled.INDEX)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if verbose:
        print(f"symctl: {len(exports)} ahead-of-time kernels built in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return len(exports)


if __name__ == "__main__":  # pragma: no cover - make install
    build()
    sys.exit(0)
