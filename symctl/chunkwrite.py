"""Compressed HDF5 chunks encoded on several threads and written directly.

HDF5 runs a dataset's filters (byte shuffle, deflate, fletcher32) on one
thread, inside the call that writes the data.  For the large compressed
datasets of a controller file (the transition tables of a grid whose cells
are their own classes: 5 MB of offsets and 2.5 MB of extents for SCOTS's
DC-DC converter) the deflate is most of the file's write time.  Here the
same pipeline runs in Python -- the shuffle as a numpy transpose, deflate
with :mod:`zlib` (which releases the GIL), HDF5's fletcher32 with numpy --
on up to :data:`MAX_THREADS` threads, and the encoded chunks are stored
with ``write_direct_chunk`` (filter mask 0: every filter applied).  A
reader sees a dataset with the filters its creation property list names;
HDF5 verifies each chunk's checksum and inflates it as if it had written it
itself (``tests/test_chunkwrite.py`` reads every case back through h5py and
checks the checksum against HDF5's own on HDF5-written chunks).
"""

from __future__ import annotations

import os
import struct
import threading
import zlib

import numpy as np

#: Threads that encode chunks (the calling thread included).
MAX_THREADS = 4

#: Level of the deflate filter (as ``compression_opts`` of the datasets).
LEVEL = 1


def fletcher32(buf):
    """HDF5's fletcher32 checksum of ``buf`` (bytes-like): ``H5_checksum_fletcher32``.

    HDF5 sums the big-endian 16-bit words (a last odd byte as its high byte)
    into ``sum1`` and the running ``sum1`` into ``sum2``, folding both with
    end-around carry (``(s & 0xffff) + (s >> 16)``); the checksum is
    ``sum2 << 16 | sum1``.  Folding keeps a sum's residue modulo 65535 and
    keeps it positive, so each part is 0 for an all-zero buffer and
    otherwise the representative of its exact sum in ``1 .. 65535``.

    Returns
    -------
    int
    """
    b = np.frombuffer(buf, dtype=np.uint8)
    n = b.shape[0] // 2
    words = b[:2 * n].view(">u2").astype(np.int64)
    if b.shape[0] % 2:
        words = np.append(words, np.int64(b[-1]) << 8)
    if words.size == 0:
        return 0
    prefix = np.cumsum(words)
    s1, s2 = int(prefix[-1]), int(prefix.sum())
    r1 = 0 if s1 == 0 else (s1 - 1) % 65535 + 1
    r2 = 0 if s1 == 0 else (s2 - 1) % 65535 + 1
    return (r2 << 16) | r1


def encode_chunk(raw, itemsize, shuffle):
    """One chunk as HDF5 stores it after shuffle (where ``shuffle``),
    deflate and fletcher32: the compressed bytes and their checksum
    (little-endian).

    Parameters
    ----------
    raw : ndarray, C-contiguous
        The chunk's elements, padded to the full chunk shape.
    itemsize : int
    shuffle : bool
    """
    b = np.ascontiguousarray(raw).view(np.uint8).reshape(-1)
    if shuffle and itemsize > 1:
        # byte j of element i goes to j * n + i
        b = b.reshape(-1, itemsize).T.copy()
    c = zlib.compress(b, LEVEL)
    return c + struct.pack("<I", fletcher32(c))


def _chunk(data, start, rows):
    """Rows ``start .. start + rows`` of ``data``, zero-padded past its end
    (HDF5 stores an edge chunk whole)."""
    part = data[start:start + rows]
    if part.shape[0] == rows:
        return part
    full = np.zeros((rows,) + data.shape[1:], dtype=data.dtype)
    full[:part.shape[0]] = part
    return full


def _threads():
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, n))


#: Chunks encoded before they are written (bounds the memory held by
#: encoded chunks: 256 chunks of at most a few hundred KiB).
BATCH = 256


def _encode_all(work, out):
    """Encode ``work`` into ``out`` on up to :data:`MAX_THREADS` threads
    (the calling one included)."""
    nxt = [0]
    lock = threading.Lock()
    errors = []

    def run():
        try:
            while True:
                with lock:
                    i = nxt[0]
                    nxt[0] += 1
                if i >= len(work):
                    return
                data, start, rows, shuffle = work[i][1:]
                out[i] = encode_chunk(_chunk(data, start, rows), data.dtype.itemsize, shuffle)
        except BaseException as e:  # pragma: no cover - re-raised below
            errors.append(e)

    helpers = [threading.Thread(target=run, daemon=True)
               for _ in range(min(_threads(), len(work)) - 1)]
    for t in helpers:
        t.start()
    run()
    for t in helpers:
        t.join()
    if errors:
        raise errors[0]


def write_chunks(jobs):
    """Encode and store the chunks of several datasets, :data:`BATCH` at a
    time.

    Parameters
    ----------
    jobs : list of (h5py.Dataset, ndarray, bool)
        Each dataset created empty, chunked along its first dimension only
        (whole rows), with the filters shuffle (where the bool says so),
        gzip at :data:`LEVEL` and fletcher32, and the array to store in it
        (its shape and dtype).
    """
    work = []
    for ds, data, shuffle in jobs:
        data = np.ascontiguousarray(data)
        rows = ds.chunks[0]
        for start in range(0, data.shape[0], rows):
            work.append((ds, data, start, rows, shuffle))
    for b in range(0, len(work), BATCH):
        batch = work[b:b + BATCH]
        out = [None] * len(batch)
        _encode_all(batch, out)
        for (ds, data, start, _rows, _shuffle), enc in zip(batch, out):
            ds.id.write_direct_chunk((start,) + (0,) * (data.ndim - 1), enc, 0)
