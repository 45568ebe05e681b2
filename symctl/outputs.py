"""Text outputs written whole or not at all (``symctl simulate -o``,
``symctl mission-run -o``).

A file is written to ``.NAME.tmp-PID`` beside its target, flushed and
fsynced, and renamed over the target only when complete: a failure (a full
disk, an exception, Ctrl-C, a kill) leaves the target as it was (absent, or
its old content) and removes the temporary where the process still can.
The controller files have their own writer (:mod:`symctl.artifact`).
"""

from __future__ import annotations

import contextlib
import os

from .errors import OutputError


def _tmp(path):
    d, name = os.path.split(os.path.abspath(path))
    return os.path.join(d, f".{name}.tmp-{os.getpid()}")


def write_all(files):
    """Write one or several text files, each whole: ``files`` maps a path to
    a callable ``write(fh)``.  Every file is first written to its temporary
    (flushed, fsynced); the temporaries are renamed only once all are
    complete, so a failure while writing (an exception, Ctrl-C) leaves every
    target as it was and removes the temporaries (a failure of a rename
    itself, as rare as a failing rename, can leave the ones before it
    renamed).  An OSError is raised as :class:`OutputError` naming the
    target."""
    tmps = []
    path = None
    try:
        for path, write in files.items():
            path = os.fspath(path)
            tmp = _tmp(path)
            tmps.append((tmp, path))
            with open(tmp, "w") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, path in tmps:
            os.replace(tmp, path)
    except BaseException as e:
        for tmp, _ in tmps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(e, OSError):
            raise OutputError(f"cannot write {path}: {e.strerror or e}") from None
        raise
