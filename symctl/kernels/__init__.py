"""numba kernels over flat arrays (the hot loops of abstraction, solver and insertion).

Grouped by algorithm, one module each, so that a command loads only the
kernels it runs: :mod:`.boxes` (box walks, the system tuple, the heap),
:mod:`.inverse` (the factored predecessor index), :mod:`.dijkstra` and
:mod:`.boxsolve` (the solvers), :mod:`.insertion` (Alg. 1 waves, backward
closure, affected region), :mod:`.safety` (the safety game),
:mod:`.verify` (``symctl verify``'s own successor checks, sharing nothing
with the others).  This package itself imports nothing.

Conventions shared by every kernel
----------------------------------
* A grid has ``d`` dimensions with ``counts`` (d,) int64, ``periodic`` (d,)
  uint8 and row-major ``strides`` (d,) int64.
* A pair ``(x, u)`` has the flat id ``p = x * nu + u``.
* Box transitions are factored (see :mod:`symctl.abstraction`): ``cls_of``
  (N,) int32 maps a cell to its class; ``off_lo``/``ext`` (n_class, nu, d)
  int32 give the successor box relative to the cell; ``valid`` (n_class, nu)
  uint8.
* ``inv_ptr``/``inv_k`` (CSR over ``q * nu + u`` for a class ``q``) list the
  classes ``k`` whose box under ``u``, restricted to the dependent dimensions,
  contains the dependent coordinates of class ``q``: the predecessors of a
  cell, factored.

``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python.
"""
