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


@contextlib.contextmanager
def open_atomic(path, mode="w"):
    """Open a temporary beside ``path`` for writing; on a clean exit it is
    renamed over ``path``, on any exception removed (and the exception
    raised; an OSError as :class:`OutputError`)."""
    path = os.fspath(path)
    tmp = _tmp(path)
    try:
        with open(tmp, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OutputError(f"cannot write {path}: {e.strerror or e}") from None
        raise


def write_all(files):
    """Write several files, each whole: ``files`` maps a path to a callable
    ``write(fh)``.  Every file is first written to its temporary; the
    temporaries are renamed only once all are complete, so a failure while
    writing leaves every target as it was (a failure of a rename itself, as
    rare as a failing rename, can leave the ones before it renamed)."""
    tmps = []
    try:
        for path, write in files.items():
            tmp = _tmp(path)
            tmps.append((tmp, os.fspath(path)))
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
            raise OutputError(f"cannot write {e.filename or 'an output'}: {e.strerror or e}"
                              ) from None
        raise
