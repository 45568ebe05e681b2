"""Shared oracles and generators of the symctl test suite.

Everything here is deliberately independent of the code under test: plain
Python/numpy brute force written from the documented contracts (the module
docstrings of ``symctl.abstraction``, ``symctl.solver`` and
``docs/spec-format.md``), not from the implementations.

Test modules import the helpers with ``from conftest import ...`` (pytest puts
``tests/`` on ``sys.path``; the directory has no ``__init__.py``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from symctl.abstraction import BoxAbstraction
from symctl.grid import Grid

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "specs" / "tiny"

#: hypothesis settings for tests that call numba kernels: the first call may
#: compile for seconds, so no deadline.
PROPERTY = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


def prop_settings(n, **kw):
    return settings(max_examples=n, **PROPERTY, **kw)


# ---------------------------------------------------------------- grids
def make_grid(lower, upper, counts, periodic):
    d = len(counts)
    return Grid(lower=np.asarray(lower, dtype=np.float64), upper=np.asarray(upper, dtype=np.float64),
                counts=np.asarray(counts, dtype=np.int64), periodic=np.asarray(periodic, dtype=bool),
                names=tuple(f"x{i}" for i in range(d)))


def subgrid_index(j, counts, dims):
    """Row-major index of the sub-grid over ``dims`` of per-dimension indices
    ``j`` (written from the definition, not with symctl's strides)."""
    k = 0
    for i in sorted(dims):
        k = k * int(counts[i]) + int(j[i])
    return k


def flat_index(j, counts):
    f = 0
    for i in range(len(counts)):
        f = f * int(counts[i]) + int(j[i])
    return f


# ---------------------------------------------------------------- boxes
def brute_successors(ab):
    """Explicit successor sets of a BoxAbstraction, from the definition in the
    ``symctl.abstraction`` docstring: the successor box of cell ``j`` under
    ``u`` is ``[j + off_lo, j + off_lo + ext - 1]`` per dimension (class
    ``k`` of ``j`` over ``dep_dims``), wrapped in periodic dimensions, failing
    when it leaves a non-periodic one or when ``valid`` is false.

    Returns a list (per pair ``p = x * nu + u``) of frozensets; an empty set
    is a failing pair."""
    g = ab.grid
    counts = [int(c) for c in g.counts]
    d = len(counts)
    nu = ab.n_inputs
    out = []
    for x in range(g.size):
        j = np.unravel_index(x, counts)
        k = subgrid_index(j, counts, ab.dep_dims)
        for u in range(nu):
            if not ab.valid[k, u]:
                out.append(frozenset())
                continue
            ranges, ok = [], True
            for i in range(d):
                lo = int(j[i]) + int(ab.off_lo[k, u, i])
                ex = int(ab.ext[k, u, i])
                r = list(range(lo, lo + ex))
                if g.periodic[i]:
                    r = sorted({c % counts[i] for c in r})
                elif lo < 0 or lo + ex > counts[i]:
                    ok = False
                ranges.append(r)
            if not ok:
                out.append(frozenset())
                continue
            cells = [()]
            for r in ranges:
                cells = [c + (v,) for c in cells for v in r]
            out.append(frozenset(flat_index(c, counts) for c in cells))
    return out


def brute_costs(ab):
    g = ab.grid
    counts = [int(c) for c in g.counts]
    nu = ab.n_inputs
    cost = np.empty(g.size * nu)
    for x in range(g.size):
        j = np.unravel_index(x, counts)
        k = subgrid_index(j, counts, ab.cost_dims)
        cost[x * nu:(x + 1) * nu] = ab.cost[k]
    return cost


def to_csr(lists):
    ptr = np.zeros(len(lists) + 1, dtype=np.int64)
    ptr[1:] = np.cumsum([len(s) for s in lists])
    succ = np.array([y for s in lists for y in sorted(s)], dtype=np.int64)
    return ptr, succ


@st.composite
def box_abstractions(draw, max_dims=3, max_count=6, max_inputs=3, long_dim=False):
    """Random factored box abstractions: 1-3 dims, counts 2-6, random periodic
    flags, random ``dep_dims`` and ``cost_dims`` subsets, random offset and
    extent tables (ext >= 1, capped at the count in periodic dims; offsets
    beyond the period in periodic dims), random valid flags and costs.
    ``long_dim``: one dimension that ``f`` does not read has 60-150 cells
    (rows of several 64-bit words for :mod:`symctl.rowsets`)."""
    d = draw(st.integers(1, max_dims))
    counts = [draw(st.integers(2, max_count)) for _ in range(d)]
    periodic = [draw(st.booleans()) for _ in range(d)]
    dep = sorted(draw(st.sets(st.integers(0, d - 1))))
    if long_dim:
        i = draw(st.integers(0, d - 1))
        counts[i] = draw(st.integers(60, 150))
        dep = [k for k in dep if k != i]
    cdims = sorted(draw(st.sets(st.integers(0, d - 1))))
    nu = draw(st.integers(1, max_inputs))
    max_ext = draw(st.sampled_from([1, 1, 2, 2, 3, 4]))
    p_valid = draw(st.sampled_from([1.0, 0.95, 0.7]))
    integer_cost = draw(st.booleans())
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n_class = int(np.prod([counts[i] for i in dep])) if dep else 1
    n_cc = int(np.prod([counts[i] for i in cdims])) if cdims else 1
    # "drift": every input moves by a shift per dimension plus a little noise
    # per class (like a real abstraction: chains of moves reach a target);
    # "random": offsets anywhere near the cell
    drift = draw(st.sampled_from([True, True, False]))
    off = np.empty((n_class, nu, d), dtype=np.int32)
    ext = np.empty((n_class, nu, d), dtype=np.int32)
    for i in range(d):
        n = counts[i]
        e = rng.integers(1, max_ext + 1, size=(n_class, nu))
        if periodic[i]:
            e = np.minimum(e, n)
        if drift:
            shift = rng.integers(-2, 3, size=(1, nu))
            noise = rng.choice([-1, 0, 0, 0, 1], size=(n_class, nu))
            o = shift + noise - (e - 1) // 2
            if periodic[i]:   # the same box, written several periods away
                o = o + n * rng.integers(-2, 3, size=(n_class, nu))
        elif periodic[i]:
            o = rng.integers(-2 * n, 2 * n + 1, size=(n_class, nu))
        else:
            # mostly near the cell (so that many pairs stay inside), sometimes far
            o = rng.integers(-3, 3, size=(n_class, nu)) - (e - 1) // 2
            far = rng.random((n_class, nu)) < 0.05
            o = np.where(far, rng.integers(-n - 2, n + 2, size=(n_class, nu)), o)
        off[:, :, i] = o
        ext[:, :, i] = e
    valid = rng.random((n_class, nu)) < p_valid
    if integer_cost:
        cost = rng.integers(1, 6, size=(n_cc, nu)).astype(np.float64)
    else:
        cost = rng.uniform(0.05, 3.0, size=(n_cc, nu))
    grid = make_grid(rng.uniform(-2, 0, d), rng.uniform(1, 3, d), counts, periodic)
    ab = BoxAbstraction(grid=grid, inputs=np.arange(nu, dtype=np.float64)[:, None],
                        dep_dims=np.array(dep, dtype=np.int64), off_lo=off, ext=ext,
                        valid=valid, cost_dims=np.array(cdims, dtype=np.int64), cost=cost,
                        radius=np.zeros((nu, d)))
    N = grid.size
    # targets: random cells plus, often, a slab of the grid (so that whole
    # successor boxes fit in and the winning sets are not trivial)
    p_t = draw(st.sampled_from([0.05, 0.2, 0.5]))
    p_o = draw(st.sampled_from([0.0, 0.05, 0.2]))
    target = rng.random(N) < p_t
    if draw(st.sampled_from([True, True, False])):
        i = int(rng.integers(d))
        j = grid.unravel(np.arange(N))[i]
        cut = int(rng.integers(counts[i]))
        target |= (j <= cut) if rng.random() < 0.5 else (j >= cut)
    if not target.any():
        target[rng.integers(N)] = True
    obstacle = rng.random(N) < p_o
    if N > 1 and target.all():
        target[rng.integers(N)] = False
    return ab, target, obstacle


# ---------------------------------------------------------------- solver oracles
def attractor(n, nu, lists, target, obstacle):
    """Winning set of the reach-avoid game by the classical attractor
    iteration: W = T\\H, then add x not in H with an input whose (non-empty)
    successor set lies in W, until nothing changes."""
    W = set(np.flatnonzero(np.asarray(target) & ~np.asarray(obstacle)).tolist())
    changed = True
    while changed:
        changed = False
        for x in range(n):
            if x in W or obstacle[x]:
                continue
            for u in range(nu):
                s = lists[x * nu + u]
                if s and all(y in W for y in s):
                    W.add(x)
                    changed = True
                    break
    win = np.zeros(n, dtype=bool)
    win[list(W)] = True
    return win


def check_controller(ctrl, nu, lists, cost, target, obstacle, rel=1e-12):
    """The closed-loop guarantee and the Bellman optimality of a Policy,
    checked exhaustively on explicit successor sets ``lists`` (per pair)."""
    V, inp = np.asarray(ctrl.value), np.asarray(ctrl.input)
    target = np.asarray(target, bool)
    obstacle = np.asarray(obstacle, bool)
    tgt = target & ~obstacle
    win = np.isfinite(V)
    assert not (win & obstacle).any(), "an obstacle cell is winning"
    assert np.all(V[tgt] == 0.0) and np.all(inp[tgt] == -2), "target cells must have V=0, input -2"
    assert np.array_equal(inp >= 0, win & ~tgt), "input >= 0 exactly on winning non-target cells"
    assert np.all(inp[~win] == -1), "non-winning cells must have input -1"
    assert np.all(V[win] >= 0)
    for x in np.flatnonzero(win & ~tgt):
        u = int(inp[x])
        assert 0 <= u < nu
        s = lists[x * nu + u]
        assert s, f"cell {x}: chosen input {u} is not available"
        g = cost[x * nu + u]
        tol = rel * max(1.0, abs(V[x]))
        for y in s:
            assert win[y], f"cell {x}, input {u}: successor {y} is not winning"
            assert V[x] - V[y] >= g - tol, f"cell {x}: V(x) - V({y}) = {V[x] - V[y]} < g = {g}"
        # Bellman: V(x) is attained by the chosen input and no input does better
        q = g + max(V[y] for y in s)
        assert abs(V[x] - q) <= tol, f"cell {x}: V = {V[x]} but g + max V(succ) = {q}"
        for v in range(nu):
            s2 = lists[x * nu + v]
            if s2:
                q2 = cost[x * nu + v] + max(V[y] for y in s2)
                assert q2 >= V[x] - tol, f"cell {x}: input {v} gives {q2} < V = {V[x]}"
    # a losing cell has no input whose successors are all winning
    for x in np.flatnonzero(~win & ~obstacle):
        for v in range(nu):
            s2 = lists[x * nu + v]
            assert not (s2 and all(win[y] for y in s2)), \
                f"losing cell {x} has input {v} into the winning set"


def rule_inputs(nu, lists, cost, V, target, obstacle):
    """The documented input rule, brute force from its definition: on a
    winning non-target cell, the smallest input ``u`` with a non-empty
    successor set and ``cost + max V(successors) == V(x)`` (the same float
    operations as the solver); -2 on targets, -1 elsewhere."""
    tgt = np.asarray(target, bool) & ~np.asarray(obstacle, bool)
    out = np.full(len(V), -1, dtype=np.int64)
    for x in range(len(V)):
        if tgt[x]:
            out[x] = -2
            continue
        if not np.isfinite(V[x]):
            continue
        for u in range(nu):
            s = lists[x * nu + u]
            if s and cost[x * nu + u] + max(V[y] for y in s) == V[x]:
                out[x] = u
                break
    return out



# ---------------------------------------------------------------- specs
def tiny_spec_path(name):
    return TINY / f"{name}.yaml"


@pytest.fixture(scope="session")
def tiny_abstractions():
    """Session cache: name -> (OdeSpec, BoxAbstraction) of specs/tiny/NAME.yaml."""
    from symctl.abstraction import build_abstraction
    from symctl.spec import load_spec

    cache = {}

    def get(name):
        if name not in cache:
            spec = load_spec(tiny_spec_path(name))
            cache[name] = (spec, build_abstraction(spec))
        return cache[name]

    return get


def assert_one_line_error(r, code=2, *needles):
    """A user mistake as the command line reports it: exit ``code``, exactly
    one non-empty stderr line mentioning "error" and each needle, no
    traceback, nothing on stdout (``r``: a ``subprocess.run`` result)."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1, f"expected one line on stderr, got:\n{r.stderr}"
    assert "error" in lines[0].lower(), lines[0]
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    assert r.stdout == "", r.stdout


def is_root():
    return hasattr(os, "geteuid") and os.geteuid() == 0


def planned(case):
    """``(spec, plan)`` of a random block case ``(spec text, blocks)``; a
    case whose grid is too small for that many blocks is rejected
    (``hypothesis.assume``: not counted as a passing example; the error
    itself is checked in tests/test_blocks.py).  Any other input error is
    raised."""
    from hypothesis import assume

    from symctl import blocks as BL
    from symctl.errors import InputError
    from symctl.spec import load_spec

    text, nb = case
    spec = load_spec(text)
    try:
        return spec, BL.plan_blocks(spec, nb)
    except InputError as e:
        if "cannot cut the grid" not in str(e):
            raise
        assume(False)


#: The kernel backends a solver test runs with: numba's JIT kernels and the
#: ahead-of-time compiled ones (symctl.kernels.compiled).
BACKENDS = ("jit", "aot")


def require_aot():
    """Skip unless the ahead-of-time kernels are usable; under
    ``SYMCTL_REQUIRE_AOT=1`` (``make test`` where a C compiler is) fail."""
    from symctl.kernels import compiled

    ok, why = compiled.status()
    if not ok:
        if os.environ.get("SYMCTL_REQUIRE_AOT") == "1":
            pytest.fail(f"the ahead-of-time kernels are required here but {why}")
        pytest.skip(f"ahead-of-time kernels: {why}")


class kernel_backend:
    """Context manager: run the solvers with one backend of
    :data:`BACKENDS`.  ``"aot"`` checks on exit that the compiled kernels
    ran; where they are not built it skips, or fails under
    ``SYMCTL_REQUIRE_AOT=1`` (``make test`` sets it where a C compiler is)."""

    def __init__(self, name):
        from symctl.kernels import compiled

        self.name, self.compiled = name, compiled

    def __enter__(self):
        c = self.compiled
        if self.name == "jit":
            self.ctx = c.disabled()
            self.ctx.__enter__()
            return self
        require_aot()
        assert c.allowed(), "the ahead-of-time kernels are built but not allowed"
        self.before = c.CALLS["aot"]
        return self

    def __exit__(self, *exc):
        if self.name == "jit":
            return self.ctx.__exit__(*exc)
        if exc[0] is None:
            assert self.compiled.CALLS["aot"] > self.before, "no compiled kernel ran"
        return False


def interrupt_run(args, busy_cpu=1.0, children=0, children_cpu=0.0, timeout=600):
    """Run the command ``args`` (a list) in a process group of its own, press
    Ctrl-C once it is busy (SIGINT to the whole group, as a terminal sends
    it to its foreground job: the command and every process it started),
    and return ``(returncode, stderr, seconds from SIGINT to exit, pids of
    its process tree still alive afterwards)``.

    *Busy*: the command's own CPU time has passed ``busy_cpu`` seconds (past
    the imports, inside the work), at least ``children`` processes of its
    tree exist and their CPU time adds up to ``children_cpu`` seconds.  It
    fails if the command is not busy within ``timeout`` seconds or ends
    first.  SIGINT is restored to its default for the command (a background
    job's shell ignores it, and Python then never raises KeyboardInterrupt)
    by a small exec wrapper.  The tree is found by an environment marker;
    whatever of it is left at the end is killed."""
    import signal
    import subprocess
    import sys
    import tempfile
    import time
    import uuid

    mark = uuid.uuid4().hex
    env = dict(os.environ, SYMCTL_TEST_MARK=mark)

    def tree():
        out = []
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                with open(f"/proc/{d}/environ", "rb") as f:
                    if f"SYMCTL_TEST_MARK={mark}".encode() in f.read().split(b"\0"):
                        out.append(int(d))
            except OSError:
                pass
        return out

    def cpu(pid):
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    wrap = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
            "os.execvp(sys.argv[1], sys.argv[1:])")
    with tempfile.TemporaryFile("w+") as errf:
        p = subprocess.Popen([sys.executable, "-c", wrap, *map(str, args)], env=env,
                             stdout=subprocess.DEVNULL, stderr=errf, text=True,
                             start_new_session=True)
        try:
            t_end = time.monotonic() + timeout
            busy = False
            while time.monotonic() < t_end and p.poll() is None:
                kids = [q for q in tree() if q != p.pid]
                if (cpu(p.pid) >= busy_cpu and len(kids) >= children
                        and sum(cpu(q) for q in kids) >= children_cpu):
                    busy = True
                    break
                time.sleep(0.02)
            assert p.poll() is None, "the command ended before it could be interrupted"
            assert busy, f"the command was not busy within {timeout} s"
            os.killpg(p.pid, signal.SIGINT)
            t0 = time.monotonic()
            p.wait(timeout=timeout)
            took = time.monotonic() - t0
            left = []
            for _ in range(100):  # (a LocalCluster's processes take a moment to go)
                left = [q for q in tree() if q != p.pid]
                if not left:
                    break
                time.sleep(0.05)
        finally:
            for q in tree():
                try:
                    os.kill(q, signal.SIGKILL)
                except OSError:
                    pass
        errf.seek(0)
        err = errf.read()
    return p.returncode, err, took, left
