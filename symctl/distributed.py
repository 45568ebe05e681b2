"""symctl on a dask.distributed cluster: block-decomposed synthesis, several
specs at once, Monte Carlo batches.

Imported only when a distributed option is used (``--workers``,
``--scheduler``): it imports ``dask.distributed``, an extra
(``pip install 'symctl[distributed]'``).  See ``docs/distributed.md``.

* :func:`cluster` starts a ``LocalCluster`` of worker processes or connects
  to a running scheduler, and always closes what it opened.
* :func:`synthesize_blocks` runs :func:`symctl.blocks.run_rounds` with the
  client as executor (block states are task results kept on the workers, so
  Dask recomputes them from their lineage when a worker dies) and writes the
  controller file piece by piece (:func:`symctl.blocks.write_blocks`).
* :func:`map_specs` synthesizes whole specs, one task each.
* :func:`simulate_batches` runs Monte Carlo batches.

Task functions are plain functions of symctl modules (never numba
dispatchers).  A worker runs the ahead-of-time compiled kernels of ``make
install`` where they are usable there (they release the GIL, so its event
loop keeps answering the scheduler; the worker then never imports numba:
about 70 MB and the kernels' load time saved per worker), else numba's
from its on-disk cache: before the first block task every worker checks
(:func:`worker_kernels`) and compiles numba's block kernels only when some
are missing.  The client itself never imports numba (it only plans,
schedules and writes: 0.2 s and ~120 MB saved).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time

from .errors import ClusterError, InputError


#: Dask settings of the local clusters symctl starts (``--workers N``): on
#: one machine a worker that fetches data from a worker that died gives up
#: after seconds, not after the default 30 s connect timeout (the lost task
#: is then recomputed from its lineage).
LOCAL_CONFIG = {"distributed.comm.timeouts.connect": "5s"}

#: The log level of the local clusters' own Dask loggers (scheduler, nannies,
#: workers): symctl reports what fails itself, in one line; what Dask logs
#: while a local cluster shuts down (a worker whose heartbeat meets a scheduler
#: already closed logs a traceback at ERROR) is noise to the user.
LOCAL_LOG_LEVEL = logging.CRITICAL


class _DropAllExit(logging.Filter):
    """Drop asyncio's "Task exception was never retrieved" reports of
    ``distributed.client.AllExit``: a gather still pending when its client
    closes (after Ctrl-C or a lost cluster) ends that way, and nobody is
    left to retrieve it; the caller has its own error already."""

    def filter(self, record):
        exc = record.exc_info[1] if record.exc_info else None
        return not (exc is not None and type(exc).__name__ == "AllExit")


_DROP_ALL_EXIT = _DropAllExit()


@contextlib.contextmanager
def _quiet_dask_logs(level=LOCAL_LOG_LEVEL):
    """Raise the level of the stream handlers that Dask's logging
    configuration gives its ``distributed`` logger in this process (its child
    loggers, e.g. ``distributed.client``, have levels of their own and log
    through these handlers), and restore them afterwards."""
    handlers = [h for h in logging.getLogger("distributed").handlers
                if isinstance(h, logging.StreamHandler) and h.level < level]
    old = [h.level for h in handlers]
    for h in handlers:
        h.setLevel(level)
    try:
        yield
    finally:
        for h, lv in zip(handlers, old):
            h.setLevel(lv)


def _import_distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError("the distributed options (--workers, --scheduler) need dask.distributed: "
                         "pip install 'symctl[distributed]'") from None
    logging.getLogger("asyncio").addFilter(_DROP_ALL_EXIT)  # (once: a set of filters)
    return distributed


@contextlib.contextmanager
def cluster(workers=None, scheduler=None, timeout=60.0, connect_timeout=10.0):
    """A ``dask.distributed.Client``: on a new ``LocalCluster`` of ``workers``
    processes (one thread each, ``NUMBA_NUM_THREADS=1``, dashboard on a random port), or
    on the scheduler at ``scheduler`` (an address such as
    ``tcp://host:8786``, or the path of a scheduler file written by
    ``dask scheduler --scheduler-file``).  Closes the client (and the
    cluster it started; never a cluster it did not start).  While it is
    open, Dask's loggers in this process log nothing below CRITICAL
    (:data:`LOCAL_LOG_LEVEL`; a local cluster's processes likewise): symctl
    reports a failure itself, as a :class:`ClusterError`.

    Raises
    ------
    ClusterError
        The scheduler cannot be reached, or no worker joined within
        ``timeout`` seconds.
    """
    distributed = _import_distributed()
    import dask

    if (workers is None) == (scheduler is None):
        raise InputError("give exactly one of --workers N and --scheduler ADDRESS")
    cl = None
    quiet = contextlib.ExitStack()
    try:
        if workers is not None:
            if workers < 1:
                raise InputError("--workers must be at least 1")
            try:
                with dask.config.set(LOCAL_CONFIG):
                    cl = distributed.LocalCluster(
                        n_workers=int(workers), threads_per_worker=1, processes=True,
                        dashboard_address=":0", silence_logs=LOCAL_LOG_LEVEL, memory_limit=0,
                        # (the workers ignore Ctrl-C: the command stops them)
                        preload=["symctl._local_worker"],
                        env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
            except RuntimeError as e:
                if "failed to start" not in str(e):
                    raise
                raise ClusterError(
                    "the local Dask worker processes failed to start; in a Python script, "
                    "call symctl under `if __name__ == \"__main__\":` (each worker process "
                    "imports the script's main module), and a script read from stdin cannot "
                    "start local workers") from None
            client = distributed.Client(cl)
        else:
            scheduler = os.fspath(scheduler)
            if ("://" not in scheduler and not os.path.isfile(scheduler)
                    and (os.sep in scheduler or scheduler.endswith(".json"))):
                raise InputError(f"--scheduler {scheduler}: no such scheduler file; give the "
                                 "scheduler's address (tcp://HOST:PORT) or the file that "
                                 "`dask scheduler --scheduler-file FILE` writes")
            # this process's Dask loggers (its client's): what a lost scheduler
            # makes the client log ("Failed to reconnect ...", tracebacks of its
            # pending calls) would precede symctl's own one-line error
            quiet.enter_context(_quiet_dask_logs())
            try:
                if os.path.isfile(scheduler):
                    client = distributed.Client(scheduler_file=scheduler, timeout=connect_timeout)
                else:
                    client = distributed.Client(scheduler, timeout=connect_timeout)
            except (OSError, TimeoutError, ValueError) as e:
                raise ClusterError(f"cannot reach the dask scheduler at {scheduler}: "
                                   f"{str(e).splitlines()[0] if str(e) else type(e).__name__}"
                                   ) from None
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            client.close()
            raise ClusterError(f"no dask worker joined the scheduler within {timeout:g} s") from None
    except BaseException:
        if cl is not None:
            cl.close()
        quiet.close()
        raise
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if cl is not None:
            with contextlib.suppress(Exception):
                cl.close()
        quiet.close()


def n_workers(client):
    return len(client.scheduler_info().get("workers", {}))


def warm_kernels():
    """Compile (or load) the block kernels once in this process
    (:func:`symctl.warmup.warm`, group ``blocks``): ``python -m
    symctl.distributed --warm``."""
    from . import warmup

    warmup.warm(["blocks"])


#: The kernel modules of a block solve (:mod:`symctl.blocks`,
#: :mod:`symctl.blocks_safety`).
BLOCK_KERNEL_MODULES = ("symctl.kernels.blocks", "symctl.kernels.boxsolve",
                        "symctl.kernels.inverse", "symctl.kernels.safety")


def kernels_cached(modules=BLOCK_KERNEL_MODULES):
    """Whether every numba dispatcher of ``modules`` has an index in numba's
    on-disk cache (imports the modules, loads nothing).  A dispatcher whose
    index lacks a specialization still compiles it on first use."""
    import importlib

    from numba.core.dispatcher import Dispatcher

    for name in modules:
        mod = importlib.import_module(name)
        for obj in vars(mod).values():
            if isinstance(obj, Dispatcher) and obj.__module__ == name \
                    and obj.targetoptions.get("inline") != "always":  # (inlined: never cached)
                try:
                    if not os.path.exists(obj._cache._cache_file._index_path):
                        return False
                except AttributeError:  # pragma: no cover - another numba layout
                    return False
    return True


def worker_kernels():
    """On a worker (``client.run``): make sure the rounds never wait on a
    compile; returns whether it compiled.  Where the ahead-of-time compiled
    kernels are usable there (:mod:`symctl.kernels.compiled`: built on this
    machine's CPU from these sources, releasing the GIL) the block solves
    run them and nothing is loaded: the worker never imports numba.  Else it
    compiles numba's block kernels unless they are cached.  The workers run
    it at the same time; with a cold cache each compiles on its own (numba
    writes its cache files atomically)."""
    from .kernels import compiled

    if compiled.allowed() or kernels_cached():
        return False
    warm_kernels()
    return True


def _cluster_error(e, what):
    """A ClusterError for a failure of the cluster (not of symctl)."""
    name = type(e).__name__
    msg = str(e).splitlines()[0] if str(e) else name
    if name == "KilledWorker":
        return ClusterError(f"{what}: workers died while running a task, more often than "
                            f"distributed.scheduler.allowed-failures permits ({msg})")
    if "scheduler-connection-lost" in msg:
        return ClusterError(f"{what}: lost the connection to the Dask scheduler (it stopped, "
                            "or the network between it and this process failed)")
    return ClusterError(f"{what}: the cluster failed ({name}: {msg})")


def _is_cluster_failure(e):
    names = {c.__name__ for c in type(e).__mro__}
    return bool(names & {"KilledWorker", "CommClosedError", "CancelledError", "FutureCancelledError",
                         "TimeoutError", "OSError"})


def synthesize_blocks(spec, client, output, n_blocks=None, cut=None, progress=None, ex=None,
                      plan=None):
    """Block-decomposed synthesis of ``spec`` into the controller file
    ``output`` (written piece by piece to a temp file, renamed at the end).

    Parameters
    ----------
    spec : OdeSpec or FiniteSpec
    client : dask.distributed.Client or None
        ``None`` runs the blocks one after another in this process.
    n_blocks : int, optional
        Default: the number of workers.
    cut : dict, optional
        :func:`symctl.blocks.parse_cut`.
    progress : callable, optional
        ``progress(phase, done, total)``.
    plan : BlockPlan, optional
        The cut, planned beforehand (:func:`symctl.blocks.plan_blocks`; then
        ``n_blocks`` and ``cut`` are not read).

    Returns
    -------
    dict : the JSON summary (sizes, seconds, the ``distributed`` report).
    """
    import numpy as np

    from . import blocks as BL

    t0 = time.perf_counter()
    if ex is None:
        ex = client if client is not None else BL.LocalExecutor()
    workers = n_workers(client) if client is not None else 1
    if plan is None:
        plan = BL.plan_blocks(spec, n_blocks or workers, cut, exact=n_blocks is not None)
    kw = None
    if client is not None:
        client.run(worker_kernels)
        addrs = sorted(client.scheduler_info().get("workers", {}))

        def place(b):
            # block b's first task on worker b mod W; the rounds follow its state
            # (loosely: if that worker dies, Dask rebuilds the block elsewhere)
            return ({"workers": [addrs[b % len(addrs)]], "allow_other_workers": True}
                    if addrs else {})

        kw = {"pure": False, "keys": True, "worker_of": place}
    cb = (lambda r, ch: progress("rounds", r, None)) if progress else None
    what = f"{spec.name}: distributed synthesis"
    safety = getattr(spec, "objective", "reach-avoid") == "safety"
    try:
        if safety:
            from . import blocks_safety as BS

            sts, infos, rr = BS.run_rounds(spec.text, plan, ex, progress=cb, submit_kw=kw)
        else:
            sts, infos, rr = BL.run_rounds(spec.text, plan, ex, progress=cb, submit_kw=kw)
        t1 = time.perf_counter()
        wcb = (lambda done, total: progress("write", done, total)) if progress else None
        summ = BL.write_blocks(output, spec, plan, sts, ex,
                               meta={"synthesis_seconds": t1 - t0}, progress=wcb, infos=infos)
        t2 = time.perf_counter()
    except Exception as e:
        if client is not None and _is_cluster_failure(e):
            raise _cluster_error(e, what) from None
        raise
    N = int(np.prod(plan.counts))
    peaks = None
    if client is not None:
        with contextlib.suppress(Exception):
            peaks = sorted(round(v / 1024, 1) for v in client.run(_peak_rss_kib).values())
    rep = {"cells": N, "inputs": summ["inputs"], "pairs": N * summ["inputs"],
           "transitions": rr.transitions,
           "winning_cells": summ["winning_cells"], "target_cells": summ["target_cells"],
           "obstacle_cells": summ["obstacle_cells"],
           "seconds": {"solve": round(t1 - t0, 6), "write": round(t2 - t1, 6)},
           "workers": workers, "worker_peak_rss_mb": peaks,
           "client_peak_rss_mb": round(_peak_rss_kib() / 1024, 1), "distributed": rr.as_dict()}
    if safety:
        rep = {"objective": "safety", **rep, "safe_cells": summ["safe_cells"],
               "allowed_pairs": summ["allowed_pairs"]}
    return rep


def _peak_rss_kib():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _synth_task(spec_text, source):
    from .spec import load_spec
    from .synthesis import synthesize

    spec = load_spec(spec_text, source=source)
    return synthesize(spec)


def map_specs(client, specs, on_result):
    """Synthesize several specs in-process on the workers, one task each;
    ``on_result(i, artifact, report)`` on the client as each finishes (the
    client writes the files)."""
    distributed = _import_distributed()
    futs = {client.submit(_synth_task, s.text, s.source or s.name, pure=False): i
            for i, s in enumerate(specs)}
    try:
        for fut in distributed.as_completed(list(futs)):
            art, rep = fut.result()
            on_result(futs[fut], art, rep)
            fut.release()
    except Exception as e:
        if _is_cluster_failure(e):
            raise _cluster_error(e, "synthesis") from None
        raise


#: The controller file a worker loaded last for ``simulate`` batches:
#: ``path -> ((path, inode, size, mtime), artifact, spec)``.
_LOADED = {}
_LOADED_LOCK = threading.Lock()


def _loaded(path):
    """The controller file ``path`` and its embedded spec, loaded once per
    worker process while the file stays the same (inode, size, modification
    time: a file replaced by a rename, as symctl writes, is loaded again).
    Loading the file and compiling its spec for each batch was most of a
    batch's time (100,000 runs in batches of 250 on 2 workers: 24.0 s with
    a load per batch, 15.9 s with this)."""
    from . import artifact
    from .spec import load_spec

    try:
        st = os.stat(path)
    except OSError:
        artifact.load(path)  # (raises the file's error, as without the cache)
        raise
    key = (path, st.st_ino, st.st_size, st.st_mtime_ns)
    with _LOADED_LOCK:
        hit = _LOADED.get(path)
        if hit is None or hit[0] != key:
            art = artifact.load(path)
            spec = load_spec(art.spec_text, source=f"{path} (embedded spec)")
            _LOADED.clear()  # (one file at a time)
            _LOADED[path] = hit = (key, art, spec)
    return hit[1], hit[2]


def _sim_task(path, x0, steps, disturbance, seed, injections, substeps, measurement,
              record=True):
    import copy

    from . import warmup
    from .simulation import simulate

    art, spec = _loaded(path)
    if injections:
        # an injection patches the controller it runs on, in memory: every
        # batch starts from the file's controller (as in-process)
        art = copy.deepcopy(art)
        # as in-process: the insertion kernels and the controller's kernel
        # arrays before step 0, so that each injection's latency excludes them
        warmup.prepare([art])
    return simulate(art, spec, x0, steps=steps, disturbance=disturbance, seed=seed,
                    injections=injections, substeps=substeps, measurement=measurement,
                    record=record)


def simulate_batches(client, path, batches, steps, disturbance, injections, substeps,
                     measurement="random", record=True):
    """Run Monte Carlo batches ``[(x0, seed), ...]`` of the controller file
    ``path`` (which every worker must be able to read) on the cluster;
    returns their :class:`~symctl.simulation.Trajectories` in order."""
    import copy

    path = os.path.abspath(path)
    futs = [client.submit(_sim_task, path, x0, steps, disturbance, seed,
                          copy.deepcopy(list(injections)), substeps, measurement, record,
                          pure=False)
            for x0, seed in batches]
    try:
        return client.gather(futs)
    except Exception as e:
        if _is_cluster_failure(e):
            raise _cluster_error(e, "simulate") from None
        raise


if __name__ == "__main__":  # python -m symctl.distributed --warm
    import sys

    if sys.argv[1:] != ["--warm"]:
        sys.exit("usage: python -m symctl.distributed --warm   (fill numba's cache for the "
                 "block kernels)")
    warm_kernels()
