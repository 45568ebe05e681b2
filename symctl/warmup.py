"""Load (or compile) every numba kernel once, before the time-critical work.

The kernels are ``@njit(cache=True)``: the first call in a process either
compiles them (tens of seconds on a fresh machine) or loads them from numba's
on-disk cache (≈ 0.1-0.3 s per group).  Both happen at the first call with a
given argument type signature.  :func:`warm` makes those first calls on a tiny
problem built in memory, through the library's own functions (synthesis,
insertion, simulation), so that the real calls later hit the same, already
loaded specializations: the tiny problem is an ordinary spec, and the
functions give the kernels arrays of the same dtypes and layouts as for any
controller file.

Groups (:data:`GROUPS`):

``solver``
    synthesis of a small box system (abstraction, inverse predecessor index,
    hypergraph Dijkstra) and of a small finite (CSR) system.
``insertion``
    obstacle insertion into both: Alg. 1 with each engine (predecessor
    waves, summed-area-table waves, bit rows), with re-evaluation of the
    values, and the exact repair (local re-solve and full re-solve).
``simulation``
    :func:`symctl.simulation.simulate` with obstacles injected during the
    run (the simulation itself is numpy; its injections run the insertion
    kernels).
``safety``
    the safety game (``objective: safety``): synthesis with explicit
    predecessor lists and with the factored index, an insertion into each,
    and a finite safety game.
``verify``
    the independent check of ``symctl verify`` with its kernels
    (:mod:`symctl.kernels.verify`) on the small box and finite controllers,
    and on a finite safety controller.
``blocks``
    the block kernels of a decomposed synthesis (``--workers``,
    :mod:`symctl.blocks`) on the same two problems cut into two blocks,
    with every counter type, and the safety games in two blocks
    (:mod:`symctl.blocks_safety`).

``python -m symctl.warmup [GROUP ...] [--skip GROUP ...]`` warms the named
groups (default: all but the skipped ones) and prints one line per group to
stderr; ``make install`` runs it to fill numba's cache (``make demo`` with
``--skip blocks``).  Long-running commands (``mission-run``, ``simulate
--inject``) call :func:`prepare` before their first step: :func:`warm`, and
the kernel arrays (predecessor index) of their controllers.

:func:`dispatchers` and :func:`signatures` list the compiled functions and
their loaded specializations, to check that nothing is compiled or loaded
later (a specialization appears in ``Dispatcher.signatures`` when it is
compiled or loaded from the cache).
"""

from __future__ import annotations

import copy
import sys
import time

from .errors import InputError

#: The kernel groups, in the order :func:`warm` runs them.
GROUPS = ("solver", "insertion", "simulation", "safety", "verify", "blocks")
#: The groups whose calls the ahead-of-time compiled kernels cover
#: (:mod:`symctl.kernels.compiled`; the builder warms these to learn the
#: argument types): :func:`prepare` loads nothing for them when those
#: kernels are usable.
COMPILED_GROUPS = ("solver", "insertion", "simulation", "safety", "verify", "blocks")

#: Modules that hold numba kernels.
def _kernel_modules():
    import os

    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "kernels")
    names = sorted(f[:-3] for f in os.listdir(here) if f.endswith(".py")
                   and f not in ("__init__.py", "compiled.py", "aot_build.py"))
    return tuple(f"symctl.kernels.{n}" for n in names) + ("symctl.rowsets",)


#: Every module that holds numba kernels: the modules of :mod:`symctl.kernels`
#: (found on disk, without importing them) and :mod:`symctl.rowsets`.
KERNEL_MODULES = _kernel_modules()

# A kinematic point in a 3-D box (the UAVs' model), 6 x 6 x 20 cells, 27
# inputs; the long z axis is not read by the dynamics (the bit-row engine's
# bit dimension).  x has a disturbance, z none (boxes ending on cell faces).
_BOX_SPEC = """\
symctl: 1
name: warm-up
description: tiny kinematic system to load the kernels (symctl.warmup)
kind: ode
states:
  - {name: x, lower: 0, upper: 0.6, cells: 6}
  - {name: y, lower: 0, upper: 0.6, cells: 6}
  - {name: z, lower: 0, upper: 2.0, cells: 20}
inputs:
  - {name: vx, values: [-0.15, -0.05, 0.05, 0.15]}
  - {name: vy, values: [-0.15, -0.05, 0.05, 0.15]}
  - {name: vz, values: [-0.15, -0.05, 0.05, 0.15]}
sampling_time: 1.0
integration: {substeps: 1}
dynamics: {x: vx, y: vy, z: vz}
disturbance: {x: 0.01}
growth_bound: {}
target:
  - {x: [0, 0.2], y: [0, 0.2], z: [0, 0.4]}
obstacles:
  - {x: [0.4, 0.6], y: [0.4, 0.6], z: [1.6, 2.0]}
"""

# Example III.1 of the paper (a finite system), as in specs/fig3.yaml.
_FINITE_SPEC = """\
symctl: 1
name: warm-up-finite
kind: finite
states: 15
inputs: 2
transitions:
  0:
  1:
  2:
  3:
  4:  {0: [0],     1: [1, 5]}
  5:  {0: [1, 4],  1: [8]}
  6:  {0: [2],     1: [3, 7]}
  7:  {0: [3],     1: [8]}
  8:  {0: [3, 7],  1: [12]}
  9:  {0: [6],     1: [4]}
  10: {0: [6, 7],  1: [5, 6]}
  11: {0: [7, 8],  1: [12]}
  12: {0: [8],     1: [11]}
  13: {0: [10],    1: [9]}
  14: {0: [7, 10], 1: [11, 12]}
targets: [0, 1, 2, 3]
"""

# A safety game: a 2-D affine system (each cell its own class) on 8 x 8 cells.
_SAFETY_SPEC = """\
symctl: 1
name: warm-up-safety
kind: ode
objective: safety
states:
  - {name: x, lower: 0, upper: 1, cells: 8}
  - {name: y, lower: 0, upper: 1, cells: 8}
inputs:
  - {name: u, values: [-1, 1]}
sampling_time: 0.1
integration: {substeps: 2}
dynamics: {x: u * 0.5 - 0.1 * (x - 0.5), y: 0.2 * (0.5 - y) + 0.1 * (x - 0.5)}
growth_bound: auto
safe:
  - {x: [0.05, 0.95], y: [0.05, 0.95]}
"""

_FINITE_SAFETY = """\
symctl: 1
name: warm-up-finite-safety
kind: finite
objective: safety
states: 4
inputs: 2
transitions:
  0: {0: [1], 1: [0, 2]}
  1: {0: [0], 1: [3]}
  2: {0: [2, 3]}
safe: [0, 1, 2]
"""

#: A new obstacle for the box system (in the middle of its winning domain),
#: and one that makes the optimal repair re-solve most of the grid.
_BOX_OBSTACLE = ((0.2, 0.4), (0.2, 0.4), (0.8, 1.2))
_BIG_OBSTACLE = ((0.2, 0.6), (0.0, 0.6), (0.4, 2.0))


def _problems():
    """The tiny box and finite artifacts and the box system's spec (cached)."""
    global _CACHE
    if _CACHE is None:
        from .spec import load_spec
        from .synthesis import synthesize

        spec = load_spec(_BOX_SPEC, source="symctl.warmup")
        box, _ = synthesize(spec)
        fin, _ = synthesize(load_spec(_FINITE_SPEC, source="symctl.warmup"))
        _CACHE = (box, fin, spec)
    return _CACHE


_CACHE = None


def _solver():
    global _CACHE
    _CACHE = None  # synthesize again: every call of this group runs the solver
    _problems()


def _insertion():
    from . import insertion as I
    from .spec import Box

    box, fin, _ = _problems()
    H = I.obstacle_cells(box, [Box(_BOX_OBSTACLE)])
    old = I.ENGINE
    try:
        for engine in ("pred", "table", "rows"):
            I.ENGINE = engine
            I.insert(copy.deepcopy(box), H, "stopgap")
        I.ENGINE = None
        I.insert(copy.deepcopy(box), H, "stopgap", evaluate=True)
    finally:
        I.ENGINE = old
    I.insert(copy.deepcopy(box), H, "optimal")
    I.insert(copy.deepcopy(box), I.obstacle_cells(box, [Box(_BIG_OBSTACLE)]), "optimal")
    Hf = I.obstacle_cells(fin, states=["6"])
    I.insert(copy.deepcopy(fin), Hf, "stopgap")
    I.insert(copy.deepcopy(fin), Hf, "stopgap", evaluate=True)
    I.insert(copy.deepcopy(fin), Hf, "optimal")


def _simulation():
    from .simulation import Injection, simulate, winning_starts
    from .spec import Box

    box, _, spec = _problems()
    x0 = winning_starts(box, 4, seed=0)
    for mode in ("stopgap", "optimal"):
        simulate(copy.deepcopy(box), spec, x0, steps=4, seed=0,
                 injections=[Injection(step=1, boxes=(Box(_BOX_OBSTACLE),), mode=mode)])


def _safety():
    from . import insertion as I
    from . import safety as SF
    from .spec import Box, load_spec
    from .synthesis import synthesize

    spec = load_spec(_SAFETY_SPEC, source="symctl.warmup")
    old = SF.ENGINE
    try:
        for engine in ("corners", "explicit", "factored"):
            SF.ENGINE = engine
            art, _ = synthesize(spec)
            I.insert(art, I.obstacle_cells(art, [Box(((0.4, 0.6), (0.4, 0.6)))]), "stopgap")
    finally:
        SF.ENGINE = old
    fin, _ = synthesize(load_spec(_FINITE_SAFETY, source="symctl.warmup"))
    I.insert(fin, I.obstacle_cells(fin, states=["1"]), "stopgap")


def _verify():
    from .spec import load_spec
    from .synthesis import synthesize
    from .verification import verify

    box, fin, _ = _problems()
    fsafe, _ = synthesize(load_spec(_FINITE_SAFETY, source="symctl.warmup"))
    for art in (box, fin, fsafe):
        verify(art, engine="kernel")


def _blocks():
    """The block kernels of a decomposed synthesis (:mod:`symctl.blocks`):
    the box and finite systems in two blocks each, every counter type, and
    the safety games in two blocks (:mod:`symctl.blocks_safety`)."""
    import numpy as np

    from . import blocks as BL
    from .kernels import blocks as KBk
    from .spec import load_spec

    from . import blocks_safety as BS

    for text in (_BOX_SPEC, _FINITE_SPEC):
        spec = load_spec(text, source="symctl.warmup")
        plan = BL.plan_blocks(spec, 2)
        ex = BL.LocalExecutor()
        sts, infos, _ = BL.run_rounds(spec.text, plan, ex, schedule={"budget": 50})
        BL.gather_controller(plan, sts, ex)
    # the safety games in blocks (their windows' availability and fixpoint)
    for text in (_SAFETY_SPEC, _FINITE_SAFETY):
        spec = load_spec(text, source="symctl.warmup")
        plan = BL.plan_blocks(spec, 2)
        ex = BL.LocalExecutor()
        sts, _, _ = BS.run_rounds(spec.text, plan, ex)
        BS.gather_controller(plan, sts, ex)
    # the other counter types (a box's largest volume decides: 1, 2 or 4 bytes)
    st = BL.start_block(_BOX_SPEC, BL.plan_blocks(load_spec(_BOX_SPEC), 2), 0)
    fst = BL.start_block(_FINITE_SPEC, BL.plan_blocks(load_spec(_FINITE_SPEC), 2), 0)
    e64, f64 = np.zeros(0, dtype=np.int64), np.zeros(0)
    stats = np.zeros(KBk.N_STATS, dtype=np.int64)
    for dt in (np.uint8, np.uint16, np.int32):
        cnt = st.cnt.astype(dt)
        h = KBk.box_start(st.S, st.st, st.V.copy(), cnt, st.act.copy(), st.R.copy(), stats)
        KBk.box_round(st.S, st.st, st.V.copy(), cnt, st.act.copy(), st.R.copy(), *h, 0.0,
                      np.inf, -1, e64, f64, stats, st.dep_imp.copy(), st.chg)
        fc = fst.cnt.astype(dt)
        nu, lptr, lsucc, cost, pptr, px = fst.C
        hv, hx, n = KBk.csr_start(nu, lptr, lsucc, cost, pptr, px, fst.st, fst.V.copy(), fc,
                                  fst.R.copy(), stats)
        KBk.csr_round(nu, lptr, lsucc, cost, pptr, px, fst.st, fst.V.copy(), fc, fst.R.copy(),
                      hv, hx, n, 0.0, np.inf, -1, e64, f64, stats, fst.dep_imp.copy(), fst.chg)


_RUN = {"solver": _solver, "insertion": _insertion, "simulation": _simulation,
        "safety": _safety, "verify": _verify, "blocks": _blocks}


def warm(groups=None, progress=None):
    """Load (compile on first use) the kernels of ``groups``.

    Parameters
    ----------
    groups : iterable of str, optional
        Names from :data:`GROUPS`; default all.
    progress : callable, optional
        ``progress(group, seconds)`` after each group.

    Returns
    -------
    dict str -> float
        Seconds per group, in the order run.

    Raises
    ------
    InputError
        An unknown group name.
    """
    names = list(GROUPS) if groups is None else [str(g) for g in groups]
    unknown = [g for g in names if g not in _RUN]
    if unknown:
        raise InputError(f"unknown warm-up group(s) {', '.join(map(repr, unknown))}; "
                         f"expected: {', '.join(GROUPS)}")
    from .kernels import compiled

    out = {}
    for g in dict.fromkeys(names):
        t0 = time.perf_counter()
        with compiled.disabled():  # numba's kernels (their cache is what this fills)
            _RUN[g]()
        out[g] = time.perf_counter() - t0
        if progress is not None:
            progress(g, out[g])
    return out


def prepare(artifacts, groups=("insertion",)):
    """Warm ``groups`` (:func:`warm`) and build the kernel arrays of each
    artifact (its predecessor index, cached on it), so that an insertion
    into them later pays neither: what an operating controller does before
    it may need to react.  Where the ahead-of-time compiled kernels are
    usable and cover the groups (:data:`COMPILED_GROUPS`) nothing is warmed:
    only their module is imported (numba is not).

    Parameters
    ----------
    artifacts : iterable of Artifact
    groups : iterable of str

    Returns
    -------
    (float, float)
        Seconds spent loading the kernels, and building the arrays.
    """
    from .insertion import system_arrays

    artifacts = list(artifacts)
    groups = list(groups)
    if any(getattr(a, "safety", False) for a in artifacts) and "safety" not in groups:
        groups.append("safety")
    from .kernels import compiled

    t0 = time.perf_counter()
    if compiled.allowed() and set(groups) <= set(COMPILED_GROUPS):
        # the ahead-of-time compiled kernels run these groups' calls (the same
        # argument types as the warm-up's: that is what they were compiled
        # for): nothing to load but their module, imported here
        compiled.status()
    else:
        warm(groups)
    t1 = time.perf_counter()
    for art in artifacts:
        if getattr(art, "safety", False):
            from .safety import prepare as prepare_safety

            prepare_safety(system_arrays(art), art.controller)
        else:
            system_arrays(art).system()
    return t1 - t0, time.perf_counter() - t1


def dispatchers():
    """Every numba dispatcher of the kernel modules (:data:`KERNEL_MODULES`),
    imported on the way.

    Returns
    -------
    dict "module.name" -> Dispatcher
    """
    import importlib

    from numba.core.dispatcher import Dispatcher

    out = {}
    for modname in KERNEL_MODULES:
        mod = importlib.import_module(modname)
        for name, obj in vars(mod).items():
            if isinstance(obj, Dispatcher) and getattr(obj, "__module__", modname) == modname:
                out[f"{modname}.{name}"] = obj
    return out


def signatures():
    """The specializations each dispatcher holds now (compiled or loaded from
    the cache in this process): dict "module.name" -> tuple of signatures."""
    return {k: tuple(d.signatures) for k, d in dispatchers().items()}


def main(argv=None):
    """``python -m symctl.warmup [GROUP ...] [--skip GROUP ...]``: one line
    per group on stderr; exit 2 on an unknown group."""
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(f"usage: python -m symctl.warmup [GROUP ...] [--skip GROUP ...]\n\nLoad, or "
              f"compile into numba's cache, the kernels of the groups (default: all but the "
              f"skipped ones): {', '.join(GROUPS)}.", file=sys.stderr)
        return 0
    skip = []
    while "--skip" in args:
        k = args.index("--skip")
        if k + 1 >= len(args):
            print("symctl warm-up: error: --skip needs a group", file=sys.stderr)
            return 2
        skip.append(args.pop(k + 1))
        args.pop(k)
    bad = [g for g in skip if g not in GROUPS]
    if bad:
        print(f"symctl warm-up: error: unknown group {bad[0]!r}; the groups are "
              f"{', '.join(GROUPS)}", file=sys.stderr)
        return 2
    if skip:
        args = [g for g in (args or GROUPS) if g not in skip]
        if not args:
            return 0
    total = time.perf_counter()

    def line(group, seconds):
        print(f"symctl warm-up: {group}: {seconds:.1f} s", file=sys.stderr, flush=True)

    try:
        warm(args or None, progress=line)
    except InputError as e:
        print(f"symctl warm-up: error: {e}", file=sys.stderr)
        return 2
    n = sum(len(s) > 0 for s in signatures().values())
    print(f"symctl warm-up: done in {time.perf_counter() - total:.1f} s ({n} kernels loaded)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
