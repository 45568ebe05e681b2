"""symctl.threads: work split in slices over a shared pool of threads."""

import threading

import pytest
from hypothesis import given
from hypothesis import strategies as st

from symctl import threads as TH


@pytest.mark.property
@given(n=st.integers(0, 500), threads=st.integers(1, 9))
def test_parts_cover_the_range_in_order(n, threads):
    p = TH.parts(n, threads)
    assert p[0][0] == 0 and p[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(p, p[1:]))
    assert len(p) <= max(1, 4 * threads)
    assert n == 0 or all(j > i for i, j in p)


@pytest.mark.property
@given(n=st.integers(0, 300), threads=st.integers(1, 5), min_size=st.integers(1, 100))
def test_map_slices_runs_every_slice_once(n, threads, min_size):
    seen = []
    lock = threading.Lock()

    def work(i, j):
        with lock:
            seen.extend(range(i, j))
        return (i, j, threading.get_ident())

    out = TH.map_slices(work, n, threads, min_size)
    assert sorted(seen) == list(range(n))              # every index, once
    assert [o[:2] for o in out] == (TH.parts(n, threads) if len(out) > 1 else [(0, n)])
    if threads < 2 or n < max(min_size, 2):           # small: the calling thread
        assert out == [(0, n, threading.get_ident())]


def test_slices_run_on_several_threads_and_errors_reach_the_caller():
    barrier = threading.Barrier(2, timeout=10)

    def work(i, j):
        barrier.wait()          # two slices must be running at the same time
        return threading.get_ident()

    ids = TH.map_slices(work, 2, 2)
    assert len(set(ids)) == 2 and threading.get_ident() not in ids

    def bad(i, j):
        if i == 0:
            raise ValueError("slice 0")
        return i

    with pytest.raises(ValueError, match="slice 0"):
        TH.map_slices(bad, 10, 2)


def test_kernel_threads(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    assert TH.kernel_threads() == 1
    monkeypatch.setenv("NUMBA_NUM_THREADS", "99")
    assert TH.kernel_threads() == TH.MAX_THREADS
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    import os

    assert TH.kernel_threads() == max(1, min(len(os.sched_getaffinity(0)), TH.MAX_THREADS))


def test_slices_still_run_when_the_pool_refuses_new_work(monkeypatch):
    """At interpreter shutdown the pool refuses new slices (RuntimeError):
    the slices then run in the calling thread, each once."""
    class Refusing:
        def submit(self, *a):
            raise RuntimeError("cannot schedule new futures after interpreter shutdown")

    monkeypatch.setattr(TH, "_executor", lambda threads: Refusing())
    seen = []
    out = TH.map_slices(lambda i, j: seen.extend(range(i, j)) or (i, j), 50, 2)
    assert sorted(seen) == list(range(50)) and out == TH.parts(50, 2)


def test_an_error_is_raised_once_no_slice_runs():
    """A slice's error reaches the caller only when every other slice has
    either finished or been cancelled before it started: nothing writes into
    the caller's arrays after the caller sees the error."""
    import time

    started, finished = set(), set()
    lock = threading.Lock()

    def work(i, j):
        with lock:
            started.add(i)
        if i == 0:
            raise ValueError("slice 0")
        time.sleep(0.05)
        with lock:
            finished.add(i)
        return i

    with pytest.raises(ValueError, match="slice 0"):
        TH.map_slices(work, 16, 2)
    with lock:
        assert started - {0} == finished and finished
