"""Set-up of the worker processes of the local clusters that symctl starts
(``--workers N``; Dask's worker ``preload``: :func:`dask_setup` runs in each
worker process when it starts, restarted ones included).

A terminal sends Ctrl-C to every process of its foreground job; the command
that started the cluster stops it, so its workers ignore SIGINT (else each
prints its own KeyboardInterrupt traceback).  Workers started by ``dask
worker`` on a cluster of your own never load this module.
"""

import signal
import threading


def dask_setup(worker):  # noqa: ARG001 - Dask's preload interface
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
