"""Long kernels in a thread, so that Ctrl-C is answered at once.

A compiled kernel runs to its end once called: Python sees a Ctrl-C only
when the kernel returns, which for a large solve is minutes later.  The
solver kernels release the GIL, so :func:`run_kernel` runs them in a daemon
thread while the calling thread waits in short joins: a ``KeyboardInterrupt``
arrives in the calling thread within a fifth of a second, and the kernel is
asked to stop (its progress array's second entry, which the kernels read
where they report progress).  Its partial result is never returned.
"""

from __future__ import annotations

import threading

import numpy as np


def progress_array():
    """The kernels' progress array: ``[done, stop]``, (2,) int64 (the kernel
    writes ``done`` and stops early when ``stop`` is non-zero)."""
    return np.zeros(2, dtype=np.int64)


#: Below this many (cell, input) pairs a kernel runs in the calling thread
#: when no progress is reported: it ends within about a second anyway, and a
#: thread costs about 0.1 ms (a few per cent of a small insertion).
THREAD_PAIRS = 1 << 23


def run_kernel(work, prog=None, total=0, progress=None, poll=0.2, pairs=None):
    """``work()`` in a daemon thread; returns its result.

    Parameters
    ----------
    work : callable
        The kernel call.
    prog : ndarray (2,) int64, optional
        The progress array that ``work`` passes to the kernel
        (:func:`progress_array`): ``prog[0]`` is reported, ``prog[1]`` set to
        1 when the caller is interrupted.
    total : int
        The progress total.
    progress : callable, optional
        ``progress(done, total)``, called every ``poll`` seconds and at the
        end.
    pairs : int, optional
        The problem's size: without ``progress`` and below
        :data:`THREAD_PAIRS` pairs, ``work()`` runs in the calling thread.

    Raises
    ------
    Whatever ``work`` raised; ``KeyboardInterrupt`` (or any exception) of the
    waiting thread, after asking the kernel to stop.
    """
    if progress is None and pairs is not None and pairs < THREAD_PAIRS:
        return work()
    out, err = [], []

    def target():
        try:
            out.append(work())
        except BaseException as e:  # pragma: no cover - re-raised below
            err.append(e)

    th = threading.Thread(target=target, name="symctl-kernel", daemon=True)
    th.start()
    try:
        while th.is_alive():
            if progress is not None and prog is not None:
                progress(int(prog[0]), int(total))
            th.join(poll)
    except BaseException:
        if prog is not None and prog.shape[0] > 1:
            prog[1] = 1  # the kernel stops at its next progress report
        raise
    if err:
        raise err[0]
    if progress is not None:
        progress(int(total), int(total))
    return out[0]
