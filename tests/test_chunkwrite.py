"""symctl.chunkwrite: HDF5's chunk pipeline (shuffle, deflate, fletcher32)
run in Python on several threads and written with write_direct_chunk.

* the checksum equals a line-by-line port of HDF5's C routine (its
  360-word blocks and end-around-carry folds) on random and adversarial
  buffers, and HDF5's own checksum on chunks HDF5 wrote;
* every dataset written this way reads back through h5py (which verifies
  each chunk's checksum and inflates it) equal to the array, for random
  dtypes, shapes, edge chunks, shuffle on/off, 1-4 threads and batches of
  1-9 chunks; a chunk whose checksum is
  wrong is refused on read, so the round trip does test the checksum.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import prop_settings
from hypothesis import given
from hypothesis import strategies as st

from symctl import chunkwrite


def fletcher32_c(buf):
    """HDF5's H5_checksum_fletcher32, statement by statement."""
    data = bytes(buf)
    n = len(data) // 2
    s1 = s2 = 0
    pos = 0
    while n:
        t = min(n, 360)
        n -= t
        for _ in range(t):
            s1 += (data[pos] << 8) | data[pos + 1]
            pos += 2
            s2 += s1
        s1 = (s1 & 0xFFFF) + (s1 >> 16)
        s2 = (s2 & 0xFFFF) + (s2 >> 16)
    if len(data) % 2:
        s1 += data[pos] << 8
        s2 += s1
        s1 = (s1 & 0xFFFF) + (s1 >> 16)
        s2 = (s2 & 0xFFFF) + (s2 >> 16)
    s1 = (s1 & 0xFFFF) + (s1 >> 16)
    s2 = (s2 & 0xFFFF) + (s2 >> 16)
    return (s2 << 16) | s1


@pytest.mark.property
@prop_settings(300)
@given(st.one_of(st.binary(max_size=3000),
                 st.integers(0, 3000).map(lambda n: b"\xff" * n),
                 st.integers(0, 3000).map(lambda n: b"\x00" * n),
                 st.tuples(st.integers(0, 255), st.integers(0, 2000)).map(
                     lambda t: bytes([t[0]]) * t[1])))
def test_checksum_equals_hdf5s_routine(buf):
    assert chunkwrite.fletcher32(buf) == fletcher32_c(buf)


def test_checksum_equals_hdf5s_on_chunks_hdf5_wrote(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "h.h5"
    arrays = {"i16": rng.integers(-300, 300, (5000, 2, 2)).astype(np.int16),
              "u8": rng.integers(0, 4, 7001).astype(np.uint8),
              "f8": np.where(rng.random(3000) < 0.5, 0.0, np.inf),
              "noise": rng.integers(0, 2**31, 4001).astype(np.int32)}
    with h5py.File(path, "w") as f:
        for name, a in arrays.items():
            f.create_dataset(name, data=a, chunks=(997,) + a.shape[1:], compression="gzip",
                             compression_opts=1, shuffle=a.dtype.itemsize > 1, fletcher32=True)
    n = 0
    with h5py.File(path) as f:
        for name in arrays:
            ds = f[name]
            for i in range(ds.id.get_num_chunks()):
                off = ds.id.get_chunk_info(i).chunk_offset
                mask, raw = ds.id.read_direct_chunk(off)
                assert mask == 0
                assert chunkwrite.fletcher32(raw[:-4]) == int.from_bytes(raw[-4:], "little")
                n += 1
    assert n > 20


@st.composite
def datasets(draw):
    dtype = draw(st.sampled_from([np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16,
                                  np.float32, np.float64]))
    trailing = draw(st.sampled_from([(), (1,), (2,), (2, 2), (3, 1)]))
    n = draw(st.integers(1, 3000))
    rows = draw(st.integers(1, 700))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    shape = (n,) + trailing
    kind = draw(st.sampled_from(["smooth", "noise", "constant"]))
    if kind == "noise":
        a = rng.integers(0, 255, shape)
    elif kind == "smooth":
        a = np.cumsum(rng.integers(-1, 2, shape), axis=0)
    else:
        a = np.full(shape, 7)
    a = a.astype(dtype)
    if np.dtype(dtype).kind == "f" and draw(st.booleans()):
        a.reshape(-1)[rng.random(a.size) < 0.2] = np.inf
    return a, min(rows, n), draw(st.booleans()), draw(st.integers(1, 4)), draw(st.integers(1, 9))


@pytest.mark.property
@prop_settings(150)
@given(datasets())
def test_direct_chunks_read_back_through_hdf5(tmp_path_factory, case):
    a, rows, shuffle, threads, batch = case
    path = tmp_path_factory.mktemp("cw") / "d.h5"
    saved = chunkwrite.MAX_THREADS, chunkwrite.BATCH
    chunkwrite.MAX_THREADS, chunkwrite.BATCH = threads, batch
    try:
        with h5py.File(path, "w") as f:
            ds = f.create_dataset("d", shape=a.shape, dtype=a.dtype,
                                  chunks=(rows,) + a.shape[1:], compression="gzip",
                                  compression_opts=chunkwrite.LEVEL,
                                  shuffle=shuffle and a.dtype.itemsize > 1, fletcher32=True)
            chunkwrite.write_chunks([(ds, a, shuffle and a.dtype.itemsize > 1)])
    finally:
        chunkwrite.MAX_THREADS, chunkwrite.BATCH = saved
    with h5py.File(path) as f:
        back = f["d"][()]
    assert back.dtype == a.dtype and np.array_equal(back, a)


def test_a_wrong_checksum_is_refused(tmp_path):
    """The round trip above would not notice a wrong checksum if HDF5 did
    not check it: it does."""
    a = np.arange(5000, dtype=np.int32)
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("d", shape=a.shape, dtype=a.dtype, chunks=(1000,),
                              compression="gzip", compression_opts=1, shuffle=True,
                              fletcher32=True)
        chunkwrite.write_chunks([(ds, a, True)])
        enc = chunkwrite.encode_chunk(a[1000:2000], 4, True)
        bad = enc[:-4] + bytes([enc[-4] ^ 1]) + enc[-3:]
        ds.id.write_direct_chunk((1000,), bad, 0)
    with h5py.File(path) as f:
        assert np.array_equal(f["d"][:1000], a[:1000])
        with pytest.raises(OSError):
            f["d"][1000:2000]
