"""numba's ``njit`` for every kernel module, with a faster load from the cache.

Every kernel module imports ``njit`` from here (never from numba directly),
so that the adjustment below is in place before the first kernel is loaded.

Loading a compiled kernel from numba's on-disk cache
----------------------------------------------------
Before numba loads a function's object code from its cache
(``numba.core.caching.Cache.load_overload``) it *refreshes* its whole CPU
target context: it imports and registers every implementation numba has
(about a hundred modules: the array, linalg, random, typed-container,
datetime, polynomial, unicode, ... implementations) and rebuilds the typing
tables.  That is what compiling needs; loading object code that is already
compiled needs only numba's runtime (NRT: the allocator the kernels' arrays
use) to be initialised.  On this project's kernels the refresh costs
0.25-0.35 s of a fresh process: about a third of a small synthesis (SCOTS's
maze: the whole ``symctl synthesize`` process took about 0.9 s with it).

:func:`install` therefore replaces ``Cache.load_overload`` by the same
function without the refresh, but with ``rtsys.initialize`` (which the
refresh would have called first).  Nothing else changes:

* the object code loaded is the same bytes (numba's own index, keyed by the
  signature, the target machine and the source file's stamp, decides what
  is loaded, as before);
* a cache miss still compiles, and numba's compiler refreshes the context
  itself (``CompilerBase.__init__``), so a compile never runs on a partial
  context;
* the replacement is installed only where numba has the private methods it
  calls (``_guard_against_spurious_io_errors``, ``_load_overload``) and the
  runtime's ``rtsys.initialize``; otherwise numba's own method stays.  Set
  ``SYMCTL_NUMBA_FULL_REFRESH=1`` to keep numba's own method regardless.

Every test of the kernels runs with it (each test process loads the kernels
from the cache that ``make test`` fills first), and
``tests/test_jit.py`` runs fresh processes with and without it and
compares the controllers bit for bit.
"""

from __future__ import annotations

import os

from numba import njit  # noqa: F401  (re-exported)

#: Whether :func:`install` replaced numba's cache loader in this process.
INSTALLED = False


def install():
    """Load cached kernels without refreshing numba's target context (see
    the module docstring).  Idempotent; returns whether the fast loader is
    in place."""
    global INSTALLED
    if INSTALLED:
        return True
    if os.environ.get("SYMCTL_NUMBA_FULL_REFRESH"):
        return False
    try:
        from numba.core.caching import Cache
        from numba.core.runtime import rtsys
    except ImportError:  # pragma: no cover - another numba layout
        return False
    if not all(hasattr(Cache, a) for a in ("_guard_against_spurious_io_errors",
                                            "_load_overload", "load_overload")) \
            or not hasattr(rtsys, "initialize"):
        return False  # pragma: no cover - another numba layout

    def load_overload(self, sig, target_context):
        # numba's own method, less ``target_context.refresh()``: the runtime
        # is all that loading compiled code needs
        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload.__doc__ = Cache.load_overload.__doc__
    Cache.load_overload = load_overload
    INSTALLED = True
    return True


install()
