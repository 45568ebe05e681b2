"""Kernel work split over threads of this process.

The compiled kernels release the GIL, so where a kernel's work falls into
independent pieces (rows of a round, pairs to check, candidates of a wave)
several threads can each run the serial kernel on a slice of it.  This
replaces numba's ``parallel=True``, which its ahead-of-time compiler does
not take and which doubles the compile time.

* :func:`kernel_threads`: how many threads (``NUMBA_NUM_THREADS`` where it
  is set: the workers of a local Dask cluster have 1; else the CPUs this
  process may run on; at most :data:`MAX_THREADS`).
* :func:`map_slices`: ``work(i, j)`` over about four slices per thread of
  ``range(n)``, on one pool of threads shared by the whole process (a thread
  that finishes early takes the next slice).  Callers must not call it from
  a thread of that pool.
"""

from __future__ import annotations

import os
import threading

#: The most threads :func:`kernel_threads` gives.
MAX_THREADS = 8

_pool = None
_lock = threading.Lock()


def kernel_threads():
    """Threads for kernels that split their work: ``NUMBA_NUM_THREADS``
    where set, else the CPUs this process may run on, at most
    :data:`MAX_THREADS`."""
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return min(int(env), MAX_THREADS)
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_THREADS))


def parts(n, threads):
    """Bounds ``[(i, j), ...]`` of about ``4 * threads`` consecutive slices
    covering ``range(n)`` (at least one slice; none is empty when ``n >= 1``)."""
    k = max(1, min(n, 4 * threads))
    return [(i * n // k, (i + 1) * n // k) for i in range(k)]


def _executor(threads):
    global _pool
    with _lock:
        if _pool is None or _pool._max_workers < threads:
            from concurrent.futures import ThreadPoolExecutor

            old, _pool = _pool, ThreadPoolExecutor(threads, thread_name_prefix="symctl-kernel")
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def map_slices(work, n, threads, min_size=1):
    """``[work(i, j) for (i, j) in parts(n, threads)]``, the slices run by
    ``threads`` threads at once; ``[work(0, n)]`` in the calling thread when
    ``threads < 2`` or ``n < min_size``.  ``work`` must only write what its
    slice owns.  An exception of a slice (or a KeyboardInterrupt while
    waiting) is raised here once no slice runs any more: the slices not yet
    started are cancelled, the running ones finish."""
    if threads < 2 or n < max(min_size, 2):
        return [work(0, n)]
    ps = parts(n, threads)
    futures = []
    for i, j in ps:
        try:
            futures.append(_executor(threads).submit(work, i, j))
        except RuntimeError:
            # the interpreter is shutting down (a kernel thread outlived an
            # interrupted command): this slice runs in the calling thread
            futures.append(None)
    from concurrent.futures import wait

    try:
        out = [None if f is not None else work(i, j) for f, (i, j) in zip(futures, ps)]
    except BaseException:
        _settle(futures)
        raise
    try:
        wait([f for f in futures if f is not None])
    except BaseException:  # (Ctrl-C while waiting)
        _settle(futures)
        raise
    # every slice has finished: now an error of one of them is raised
    return [f.result() if f is not None else o for f, o in zip(futures, out)]


def _settle(futures):
    """Cancel the slices not started yet and wait for the running ones, so
    that no slice still writes into the caller's arrays once the caller sees
    an error."""
    from concurrent.futures import wait

    live = [f for f in futures if f is not None]
    for f in live:
        f.cancel()
    while True:
        try:
            wait(live)
            return
        except KeyboardInterrupt:  # (a second Ctrl-C: the slices are short)
            continue
