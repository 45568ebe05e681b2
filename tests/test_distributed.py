"""Synthesis and Monte Carlo on a real dask.distributed LocalCluster of two
worker processes (started and stopped by this module).

Oracles: the in-process solver (values bit for bit, inputs cell by cell:
both follow the documented input rule), ``symctl verify``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")


from symctl import artifact  # noqa: E402
from symctl import distributed as SD  # noqa: E402
from symctl.errors import ClusterError  # noqa: E402
from symctl.insertion import insert, obstacle_cells  # noqa: E402
from symctl.spec import load_spec, parse_boxes  # noqa: E402
from symctl.synthesis import synthesize  # noqa: E402
from symctl.verification import verify  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SYMCTL = os.path.join(os.path.dirname(sys.executable), "symctl")
SCOTS = os.path.join(ROOT, "tests", "specs", "scots-vehicle.yaml")
TIMEOUT = 600


@pytest.fixture(scope="module")
def client():
    import dask

    SD.warm_kernels()
    # as symctl's own local clusters (SD.LOCAL_CONFIG): a worker that fetches
    # data from a killed one gives up after seconds, not after Dask's
    # default 30 s connect timeout
    with dask.config.set(SD.LOCAL_CONFIG), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=":0", silence_logs=logging.ERROR,
                                     memory_limit=0, env={"NUMBA_NUM_THREADS": "1"}) as cl, \
            distributed.Client(cl) as c:
        c.wait_for_workers(2, timeout=120)
        pids = c.run(os.getpid)
        assert len(set(pids.values())) == 2  # two worker processes
        yield c


def _inprocess(path, tmp_path):
    spec = load_spec(path)
    art, rep = synthesize(spec)
    return spec, art, rep


def _check_file(out, art):
    got = artifact.load(out)
    np.testing.assert_array_equal(got.controller.value, art.controller.value)
    np.testing.assert_array_equal(got.controller.input, art.controller.input)
    assert np.array_equal(got.target, art.target) and np.array_equal(got.obstacle, art.obstacle)
    if art.abstraction is not None:
        for k in ("off_lo", "ext", "valid", "cost", "radius", "inputs", "dep_dims", "cost_dims"):
            np.testing.assert_array_equal(getattr(got.abstraction, k), getattr(art.abstraction, k))
    rep = verify(got)
    assert rep.ok
    return got


@pytest.mark.slow
@pytest.mark.parametrize("nb", [3])
def test_scots_maze_equals_inprocess(client, tmp_path, nb):
    spec, art, srep = _inprocess(SCOTS, tmp_path)
    out = str(tmp_path / "maze.h5")
    d = SD.synthesize_blocks(spec, client, out, n_blocks=nb)
    assert d["winning_cells"] == srep.winning_cells and d["transitions"] == srep.transitions
    r = d["distributed"]
    assert r["blocks"] == nb and r["rounds"] >= 1 and r["boundary_cells"] > 0
    assert r["bytes_exchanged"] > 0
    got = _check_file(out, art)
    # insert-obstacle works on the distributed file as on the in-process
    # controller (the same patched controller, cell by cell), and verify
    # passes after it
    import copy

    boxes = parse_boxes([{"x1": [5, 5.4], "x2": [5, 5.4]}], list(art.state_names))
    for mode in ("stopgap", "optimal"):
        a = artifact.load(out)
        rep = insert(a, obstacle_cells(a, boxes), mode)
        ref = copy.deepcopy(art)
        insert(ref, obstacle_cells(ref, boxes), mode)
        assert rep.newly_forbidden > 0
        np.testing.assert_array_equal(a.controller.value, ref.controller.value)
        np.testing.assert_array_equal(a.controller.input, ref.controller.input)
        assert verify(a).ok
    assert got.n_cells == 91035


@pytest.mark.slow
def test_uav_spec_equals_inprocess(client, tmp_path):
    spec, art, _ = _inprocess(os.path.join(ROOT, "specs", "uav", "a3.yaml"), tmp_path)
    out = str(tmp_path / "a3.h5")
    SD.synthesize_blocks(spec, client, out, n_blocks=2)
    _check_file(out, art)


@pytest.mark.slow
def test_vehicle_reduced_equals_inprocess(client, tmp_path):
    path = os.path.join(ROOT, "specs", "tiny", "vehicle-reduced.yaml")
    spec, art, _ = _inprocess(path, tmp_path)
    out = str(tmp_path / "vr.h5")
    SD.synthesize_blocks(spec, client, out, n_blocks=2)
    _check_file(out, art)


def test_finite_spec_on_the_cluster(client, tmp_path):
    spec = load_spec(os.path.join(ROOT, "specs", "fig3.yaml"))
    art, _ = synthesize(spec)
    out = str(tmp_path / "fig3.h5")
    SD.synthesize_blocks(spec, client, out, n_blocks=3)
    got = artifact.load(out)
    np.testing.assert_array_equal(got.controller.value, art.controller.value)
    np.testing.assert_array_equal(got.controller.input, art.controller.input)
    assert verify(got).ok


def test_worker_killed_mid_solve_gives_the_same_controller(client, tmp_path):
    spec = load_spec(os.path.join(ROOT, "specs", "tiny", "demo.yaml"))
    art, _ = synthesize(spec)
    out = str(tmp_path / "demo.h5")
    killed = []

    def progress(phase, done, total):
        # SIGKILL one worker process after round 3 (the nanny restarts it;
        # Dask recomputes the lost block states from their lineage)
        if phase == "rounds" and done == 3 and not killed:
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    d = SD.synthesize_blocks(spec, client, out, n_blocks=4, progress=progress)
    assert killed and d["distributed"]["rounds"] > 3
    got = artifact.load(out)
    np.testing.assert_array_equal(got.controller.value, art.controller.value)
    np.testing.assert_array_equal(got.controller.input, art.controller.input)
    client.wait_for_workers(2, timeout=120)


def test_lost_cluster_leaves_the_output_untouched(tmp_path):
    import dask

    spec = load_spec(os.path.join(ROOT, "specs", "tiny", "demo.yaml"))
    out = tmp_path / "demo.h5"
    out.write_bytes(b"the old controller")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with SD.cluster(workers=2) as c:
            def progress(phase, done, total):
                if phase == "rounds" and done == 2:
                    # (while a round task runs: Dask recomputes the lost
                    # states of idle workers from their lineage instead)
                    t_end = time.monotonic() + 5
                    while not any(c.processing().values()) and time.monotonic() < t_end:
                        time.sleep(0.001)
                    for pid in c.run(os.getpid).values():
                        os.kill(pid, signal.SIGKILL)

            try:
                SD.synthesize_blocks(spec, c, str(out), n_blocks=4, progress=progress)
            except ClusterError as e:
                assert "workers died" in str(e) or "cluster failed" in str(e), str(e)
                failed = True
            else:
                failed = False
    if failed:
        # the clear message, and OUT as it was
        assert out.read_bytes() == b"the old controller"
    else:
        # Dask recomputed what the workers held: then the controller is the
        # in-process one
        art, _ = synthesize(spec)
        _check_file(str(out), art)
    assert [p.name for p in tmp_path.iterdir()] == ["demo.h5"]


@pytest.mark.slow
def test_local_cluster_logs_stay_off_the_terminal(tmp_path):
    # Dask's own messages on a local cluster (e.g. the traceback of a
    # worker's heartbeat that meets the scheduler already closed, logged at
    # ERROR while the cluster shuts down) are not the user's business: the
    # worker processes write to the command's stderr.
    script = tmp_path / "logs.py"
    script.write_text(
        "import logging, sys\n"
        "from symctl import distributed as SD\n"
        "def shout():\n"
        "    logging.getLogger('distributed.worker').error('MARKER-worker')\n"
        "    logging.getLogger('distributed.nanny').error('MARKER-nanny')\n"
        "if __name__ == '__main__':\n"
        "    with SD.cluster(workers=1) as c:\n"
        "        c.run(shout)\n"
        "        logging.getLogger('distributed.scheduler').error('MARKER-scheduler')\n"
        "    print('done')\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=TIMEOUT, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == "done", r.stderr
    assert "MARKER" not in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr


@pytest.mark.slow
def test_local_workers_ignore_ctrl_c_restarted_ones_too():
    # a terminal's Ctrl-C reaches every process of the command: the local
    # workers ignore it (the command stops them), also a worker that its
    # nanny restarted after it died
    def sigint():
        import signal

        return signal.getsignal(signal.SIGINT) == signal.SIG_IGN

    with SD.cluster(workers=2) as c:
        c.wait_for_workers(2, timeout=120)
        assert list(c.run(sigint).values()) == [True, True]
        for pid in c.run(os.getpid).values():
            os.kill(pid, signal.SIGKILL)
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            try:
                got = c.run(sigint)
            except Exception:  # (a worker that is going away)
                got = {}
            if len(got) == 2:
                break
            time.sleep(0.2)
        assert list(got.values()) == [True, True], got


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(ClusterError, match="cannot reach the dask scheduler"):
        with SD.cluster(scheduler="tcp://127.0.0.1:9", connect_timeout=2):
            pass


# ------------------------------------------------------------------ the CLI
def _run(*args, timeout=TIMEOUT, env=None):
    return subprocess.run([SYMCTL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT,
                          env=None if env is None else dict(os.environ, **env))


def _imported(stderr):
    """Top-level packages in a ``PYTHONPROFILEIMPORTTIME=1`` report."""
    return {ln.split("|")[-1].strip().split(".")[0] for ln in stderr.splitlines()
            if ln.startswith("import time:") and "|" in ln}


@pytest.mark.cli
def test_cli_several_specs_on_a_cluster(tmp_path):
    specs = [os.path.join(ROOT, "specs", "uav", f"{t}.yaml") for t in ("a1", "a2")]
    specs.append(os.path.join(ROOT, "specs", "fig3.yaml"))
    r = _run("synthesize", *specs, "-o", f"{tmp_path}/out/", "--workers", "2", "--json", "-q")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert sorted(d["spec"] for d in lines) == ["fig3", "uav-a1", "uav-a2"]
    for name in ("a1", "a2", "fig3"):
        p = tmp_path / "out" / f"{name}.h5"
        a = artifact.load(p)
        ref, _ = synthesize(load_spec(specs[("a1", "a2", "fig3").index(name)]))
        np.testing.assert_array_equal(a.controller.value, ref.controller.value)
        np.testing.assert_array_equal(a.controller.input, ref.controller.input)  # in-process
    assert _run("verify", tmp_path / "out" / "a1.h5", "-q").returncode == 0


@pytest.mark.cli
def test_cli_blocks_json_and_verify(client, tmp_path):
    # on the module's cluster through --scheduler (the tests above start a
    # local cluster with --workers)
    out = tmp_path / "m.h5"
    r = _run("synthesize", "specs/tiny/demo.yaml", "-o", out, "--scheduler",
             client.scheduler.address, "--cut", "x3",
             "--json", "-q", env={"PYTHONPROFILEIMPORTTIME": "1"})
    assert r.returncode == 0, r.stderr
    # the client only plans, schedules and writes: the workers run the kernels
    mods = _imported(r.stderr)
    assert "distributed" in mods and "numba" not in mods
    d = json.loads(r.stdout)
    assert d["distributed"]["cut"] == "x3:2" and d["workers"] == 2
    for k in ("rounds", "boundary_cells", "bytes_exchanged", "work"):
        assert k in d["distributed"]
    assert _run("verify", out, "-q").returncode == 0
    r = _run("insert-obstacle", out, "--box", "x1=3:3.4,x2=3:3.4", "-q")
    assert r.returncode == 0, r.stderr
    assert _run("verify", out, "-q").returncode == 0


@pytest.mark.cli
def test_cli_bad_distributed_options(tmp_path):
    r = _run("synthesize", "specs/tiny/demo.yaml", "-o", tmp_path / "x.h5", "--cut", "q9",
             "--blocks", "2")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown state 'q9'" in r.stderr
    r = _run("synthesize", "specs/tiny/demo.yaml", "-o", tmp_path / "x.h5", "--workers", "2",
             "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2 and "not both" in r.stderr
    r = _run("simulate", "x.h5", "--from", "1,1", "--workers", "2")
    assert r.returncode == 2 and "apply to --runs" in r.stderr
    # a scheduler file that is not there is named as such (not as an address)
    r = _run("synthesize", "specs/tiny/demo.yaml", "-o", tmp_path / "x.h5", "--scheduler",
             tmp_path / "sched.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "no such scheduler file" in r.stderr and "tcp://HOST:PORT" in r.stderr
    # a cut that cannot be made is an input error before any worker starts
    # (PYTHONPROFILEIMPORTTIME: the command never imports distributed), and
    # --blocks that disagrees with the pieces of --cut is named, not ignored
    for args, msg in [(("--blocks", "100000"), "cannot cut the grid"),
                      (("--cut", "x1=99"), "does not cut the grid"),
                      (("--blocks", "8", "--cut", "x1:3"), "--blocks 8 disagrees with --cut"),
                      (("--blocks", "2", "--cut", "x1=2/4"), "--blocks 2 disagrees")]:
        r = _run("synthesize", "specs/tiny/demo.yaml", "-o", tmp_path / "x.h5", "--workers", "2",
                 *args, env={"PYTHONPROFILEIMPORTTIME": "1"})
        lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("import time:")]
        assert r.returncode == 2 and len(lines) == 1 and msg in lines[0], r.stderr[-2000:]
        assert "distributed" not in _imported(r.stderr)
    assert not list(tmp_path.iterdir())


@pytest.mark.cli
def test_cli_simulate_batches_equal_in_process(client, tmp_path):
    out = tmp_path / "a1.h5"
    assert _run("synthesize", "specs/uav/a1.yaml", "-o", out, "-q").returncode == 0
    args = ["simulate", out, "--runs", "300", "--seed", "7", "--batch-size", "100"]
    a = _run(*args, "-o", tmp_path / "a.csv")
    b = _run(*args, "--workers", "2", "-o", tmp_path / "b.csv")
    assert a.returncode == 0 and b.returncode == 0, b.stderr
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    j = _run(*args, "--scheduler", client.scheduler.address, "--json")
    assert json.loads(j.stdout)["runs"] == 300


@pytest.mark.cli
def test_cli_simulate_batches_with_noise_and_injections(client, tmp_path):
    # every option of simulate together with batches: the measurement noise
    # (a controller with a measurement error) and an obstacle injected
    # mid-run (each batch patches its own copy; on a worker after the
    # warm-up): the same runs in-process and on the cluster
    out = tmp_path / "noisy.h5"
    assert _run("synthesize", "specs/tiny/noisy-corridor.yaml", "-o", out, "-q").returncode == 0
    args = ["simulate", out, "--runs", "60", "--seed", "3", "--batch-size", "25", "--steps", "40",
            "--measurement-noise", "worst-corner", "--inject", "4:x1=0.5:0.9,x2=0.5:0.9"]
    a = _run(*args, "-o", tmp_path / "a.csv")
    b = _run(*args, "--scheduler", client.scheduler.address, "-o", tmp_path / "b.csv")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    text = (tmp_path / "a.csv").read_text()
    assert text == (tmp_path / "b.csv").read_text()
    assert "measured_x1" in text.splitlines()[0] and ",injected" in text
    j = json.loads(_run(*args, "--scheduler", client.scheduler.address, "--json").stdout)
    assert j["runs"] == 60 and j["insertions"] and j["insertions"][0]["latency_ms"] > 0


def test_simulate_batches_function(client, tmp_path):
    from symctl.simulation import batches, concat, simulate, winning_starts

    spec = load_spec(os.path.join(ROOT, "specs", "tiny", "uav-small.yaml"))
    art, _ = synthesize(spec)
    p = str(tmp_path / "u.h5")
    artifact.save(p, art)
    X0 = winning_starts(art, 50, seed=1)
    parts = batches(X0, 16, seed=5)
    assert [x.shape[0] for x, _ in parts] == [16, 16, 16, 2]
    trs = SD.simulate_batches(client, p, parts, 100, "random", (), None)
    loc = [simulate(art, spec, x, steps=100, seed=s) for x, s in parts]
    a, b = concat(trs), concat(loc)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.outcome == b.outcome


def test_no_dask_import_without_distributed_options():
    code = ("import sys; from symctl.cli import main; "
            "import symctl.blocks, symctl.synthesis; "
            "assert 'distributed' not in sys.modules and 'dask' not in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for args in (["--help"], ["--version"], ["synthesize", "--help"]):
        r = subprocess.run([SYMCTL, *args], capture_output=True, text=True,
                           env=dict(os.environ, PYTHONPROFILEIMPORTTIME="1"))
        assert r.returncode == 0
        assert "distributed" not in _imported(r.stderr)



# ------------------------------------------------------------------ the Python API
def test_api_on_the_cluster_equals_the_command_line(client, tmp_path):
    # symctl.synthesize(client=...) and symctl.synthesize_files write the
    # same datasets as `symctl synthesize --blocks` (one process, blocks one
    # after another), which equal the in-process controller; the API
    # returns the command's JSON report (timings aside)
    import symctl

    path = os.path.join(ROOT, "specs", "tiny", "uav-small.yaml")
    _, ref, _ = _inprocess(path, tmp_path)
    cli_out = tmp_path / "cli.h5"
    r = _run("synthesize", path, "-o", cli_out, "--blocks", "3", "--json", "-q")
    assert r.returncode == 0, r.stderr
    d_cli = json.loads(r.stdout)
    c = symctl.synthesize(path, tmp_path / "api.h5", client=client, blocks=3)
    _check_file(tmp_path / "api.h5", ref)
    got_cli = _check_file(cli_out, ref)
    np.testing.assert_array_equal(c.value, got_cli.controller.value)
    np.testing.assert_array_equal(c.input, got_cli.controller.input)
    d_api = c.synthesis_report
    for k in ("spec", "cells", "inputs", "transitions", "winning_cells", "target_cells"):
        assert d_api[k] == d_cli[k], k
    assert d_api["distributed"]["blocks"] == d_cli["distributed"]["blocks"] == 3
    reps = symctl.synthesize_files([path, os.path.join(ROOT, "specs", "uav", "a1.yaml")],
                                   tmp_path / "dir", client=client)
    assert [x["spec"] for x in reps] == ["uav-small", "uav-a1"]
    assert (tmp_path / "dir" / "uav-small.h5").exists() and (tmp_path / "dir" / "a1.h5").exists()
    _check_file(tmp_path / "dir" / "uav-small.h5", ref)


def test_api_simulate_batches_on_the_cluster(client, tmp_path):
    import symctl

    path = os.path.join(ROOT, "specs", "tiny", "uav-small.yaml")
    p = tmp_path / "u.h5"
    symctl.synthesize(path, p)
    a = symctl.simulate(p, runs=40, seed=2, batch_size=15, steps=80)
    b = symctl.simulate(p, runs=40, seed=2, batch_size=15, steps=80, client=client)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.report == b.report
    # without the trajectories, on the cluster: the same runs, the same report
    c = symctl.simulate(p, runs=40, seed=2, batch_size=15, steps=80, client=client,
                        trajectories=False)
    assert c.states is None and c.report == a.report
    np.testing.assert_array_equal(c.steps, a.steps)
    r = _run("simulate", p, "--runs", "40", "--seed", "2", "--batch-size", "15", "--steps", "80",
             "--json")
    assert r.returncode == 0 and json.loads(r.stdout) == dict(a.report)
    with pytest.raises(symctl.InputError, match="Monte Carlo"):
        symctl.simulate(p, [0.5, 0.5, 0.5], batch_size=4)


def test_workers_load_a_replaced_controller_file_again(client, tmp_path):
    # a worker keeps the controller file it loaded for simulate batches while
    # the file stays the same; an in-place patch (a new file renamed over
    # it) must be seen by the next Monte Carlo on the same cluster
    import symctl

    path = os.path.join(ROOT, "specs", "tiny", "uav-small.yaml")
    p = tmp_path / "u.h5"
    symctl.synthesize(path, p)
    before = symctl.simulate(p, runs=30, seed=4, batch_size=10, steps=80, client=client)
    symctl.insert_obstacle(p, ["px=0.4:1.4,py=0.4:1.4,pz=-0.2:1.8"], mode="optimal")
    local = symctl.simulate(p, runs=30, seed=4, batch_size=10, steps=80)
    after = symctl.simulate(p, runs=30, seed=4, batch_size=10, steps=80, client=client)
    assert not np.array_equal(before.inputs, local.inputs, equal_nan=True)  # (the patch matters)
    np.testing.assert_array_equal(after.states, local.states)
    np.testing.assert_array_equal(after.inputs, local.inputs)


def _datasets(path):
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset)
                     else None)
    return out


def _same_datasets(a, b):
    got, want = _datasets(a), _datasets(b)
    assert sorted(got) == sorted(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


def test_safety_game_on_the_cluster(client, tmp_path):
    # the permissive controller of a safety game, solved in blocks on the
    # workers: the same file datasets as in-process, bit for bit
    spec, art, srep = _inprocess(os.path.join(ROOT, "specs", "tiny", "dcdc-small.yaml"), tmp_path)
    ref = str(tmp_path / "ref.h5")
    artifact.save(ref, art)
    out = str(tmp_path / "dcdc.h5")
    d = SD.synthesize_blocks(spec, client, out, n_blocks=3)
    _same_datasets(out, ref)
    want = srep.as_dict()
    for k in ("objective", "winning_cells", "safe_cells", "allowed_pairs", "transitions"):
        assert d[k] == want[k], k
    r = d["distributed"]
    assert r["blocks"] == 3 and r["rounds"] > 1 and r["cells_exchanged"] > 0
    got = artifact.load(out)
    assert np.array_equal(got.controller.allowed, art.controller.allowed)
    assert verify(got).ok


def test_worker_killed_mid_safety_solve_gives_the_same_controller(client, tmp_path):
    spec, art, _ = _inprocess(os.path.join(ROOT, "specs", "tiny", "dcdc-small.yaml"), tmp_path)
    out = str(tmp_path / "dcdc.h5")
    killed = []

    def progress(phase, done, total):
        # as for reach-avoid: SIGKILL one worker after round 3; the block
        # states are rebuilt from their lineage (start, then every round)
        if phase == "rounds" and done == 3 and not killed:
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    d = SD.synthesize_blocks(spec, client, out, n_blocks=8, progress=progress)
    assert killed and d["distributed"]["rounds"] > 3
    got = artifact.load(out)
    assert np.array_equal(got.controller.allowed, art.controller.allowed)
    assert verify(got).ok
    client.wait_for_workers(2, timeout=120)


@pytest.mark.cli
def test_cli_safety_game_in_blocks(tmp_path):
    a, b = tmp_path / "blocks.h5", tmp_path / "ref.h5"
    r = _run("synthesize", "specs/tiny/dcdc-small.yaml", "-o", a, "--blocks", "3", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    r = _run("synthesize", "specs/tiny/dcdc-small.yaml", "-o", b, "--json")
    assert r.returncode == 0, r.stderr
    ref = json.loads(r.stdout)
    assert d["distributed"]["blocks"] == 3
    for k in ("objective", "winning_cells", "safe_cells", "allowed_pairs", "obstacle_cells"):
        assert d[k] == ref[k], k
    _same_datasets(a, b)
    assert _run("verify", a, "-q").returncode == 0


def test_workers_run_the_compiled_kernels_without_numba(tmp_path):
    """Where the ahead-of-time compiled kernels are usable (they release the
    GIL), a worker runs them and never imports numba: a reach-avoid grid,
    a finite system and a safety game solved in blocks on two fresh worker
    processes, with the same controllers as in-process."""
    import dask

    from symctl.kernels import compiled

    if not compiled.releases_gil():
        if os.environ.get("SYMCTL_REQUIRE_AOT") == "1":
            pytest.fail("the ahead-of-time kernels are required here")
        pytest.skip("no ahead-of-time kernels that release the GIL")
    with dask.config.set(SD.LOCAL_CONFIG), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=":0", silence_logs=logging.ERROR,
                                     memory_limit=0) as cl, \
            distributed.Client(cl) as c:
        c.wait_for_workers(2, timeout=120)
        for name, nb in (("specs/tiny/demo.yaml", 2), ("specs/fig3.yaml", 3),
                         ("specs/tiny/dcdc-small.yaml", 3)):
            spec = load_spec(os.path.join(ROOT, name))
            art, _ = synthesize(spec)
            out = str(tmp_path / (os.path.basename(name) + ".h5"))
            SD.synthesize_blocks(spec, c, out, n_blocks=nb)
            got = artifact.load(out)
            np.testing.assert_array_equal(got.controller.value, art.controller.value)
            if art.controller.input is not None and not getattr(art, "safety", False):
                np.testing.assert_array_equal(got.controller.input, art.controller.input)
        loaded = c.run(lambda: sorted(m for m in sys.modules if m.split(".")[0] in
                                      ("numba", "llvmlite")))
        assert all(not mods for mods in loaded.values()), loaded
        # (and they did run block kernels: the compiled ones, on both workers)
        calls = c.run(lambda: sys.modules["symctl.kernels.compiled"].CALLS["aot"]
                      if "symctl.kernels.compiled" in sys.modules else 0)
        assert len(calls) == 2 and all(n > 0 for n in calls.values()), calls


@pytest.mark.cli
@pytest.mark.slow
def test_the_documented_cluster_recipe(tmp_path):
    """docs/distributed.md, "Cluster of machines", on this machine: a
    scheduler and two workers started by Dask's own commands, the kernels
    check, then synthesize and simulate through the scheduler file.  The
    results equal the in-process runs, and the cluster, which symctl did
    not start, is still up afterwards."""
    dask_cmd = os.path.join(os.path.dirname(sys.executable), "dask")
    sched = tmp_path / "sched.json"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    procs = []
    try:
        procs.append(subprocess.Popen(
            [dask_cmd, "scheduler", "--port", "0", "--dashboard-address", ":0",
             "--scheduler-file", str(sched)], env=env, cwd=tmp_path,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(600):
            if sched.exists() and sched.stat().st_size:
                break
            assert procs[0].poll() is None, "dask scheduler exited"
            time.sleep(0.1)
        r = subprocess.run([sys.executable, "-m", "symctl.kernels.compiled"], env=env,
                           capture_output=True, text=True)
        if r.returncode != 0:
            r = subprocess.run([sys.executable, "-m", "symctl.distributed", "--warm"], env=env,
                               capture_output=True, text=True, timeout=TIMEOUT)
        assert r.returncode == 0, r.stdout + r.stderr
        procs.append(subprocess.Popen(
            [dask_cmd, "worker", "--scheduler-file", str(sched), "--nworkers", "2",
             "--nthreads", "1", "--memory-limit", "0"], env=env, cwd=tmp_path,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(scheduler_file=str(sched), timeout=30) as c:
            c.wait_for_workers(2, timeout=120)
        out = tmp_path / "demo.h5"
        r = _run("synthesize", "specs/tiny/demo.yaml", "-o", out, "--scheduler", sched,
                 "--blocks", "4", "--json", "-q")
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert d["workers"] == 2 and d["distributed"]["blocks"] == 4
        spec = load_spec(os.path.join(ROOT, "specs", "tiny", "demo.yaml"))
        art, _ = synthesize(spec)
        _check_file(out, art)
        args = ["simulate", out, "--runs", "40", "--seed", "2", "--batch-size", "15"]
        a = _run(*args, "-o", tmp_path / "a.csv")
        b = _run(*args, "--scheduler", sched, "-o", tmp_path / "b.csv")
        assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
        assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
        # symctl closed its clients and left the cluster running
        assert all(p.poll() is None for p in procs)
        with distributed.Client(scheduler_file=str(sched), timeout=30) as c:
            assert len(c.scheduler_info()["workers"]) == 2
        # the scheduler lost in the middle of the rounds: one clear error, no
        # log lines or tracebacks of Dask's client before it, nothing written
        script = tmp_path / "lose.py"
        script.write_text(
            "import os, signal, sys\n"
            "import symctl\n"
            "from symctl.errors import ClusterError\n"
            "def progress(phase, done, total):\n"
            "    if phase == 'rounds' and done == 2:\n"
            "        os.kill(int(sys.argv[1]), signal.SIGKILL)\n"
            "try:\n"
            "    symctl.synthesize_files(['specs/tiny/demo.yaml'], sys.argv[3], blocks=4,\n"
            "                            scheduler=sys.argv[2], progress=progress)\n"
            "except ClusterError as e:\n"
            "    print('ClusterError:', e)\n")
        lost = tmp_path / "lost" / "demo.h5"
        lost.parent.mkdir()
        r = subprocess.run([sys.executable, str(script), str(procs[0].pid), str(sched),
                            str(lost)], capture_output=True, text=True, timeout=TIMEOUT,
                           cwd=ROOT, env=env)
        assert r.returncode == 0, r.stderr
        assert "lost the connection to the Dask scheduler" in r.stdout, r.stdout + r.stderr
        assert "Traceback" not in r.stderr and "ERROR" not in r.stderr, r.stderr
        assert not list(lost.parent.iterdir())
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.cli
def test_ctrl_c_on_a_local_cluster(tmp_path):
    # Ctrl-C while the blocks run (SIGINT to the whole process group, as a
    # terminal sends it: the workers get it too): exit 130 within seconds
    # with one line (no report of Dask's pending gathers, no worker's own
    # KeyboardInterrupt traceback), the old output untouched, and no
    # worker process left behind.  The workers' CPU time (their imports
    # and block set-up take about 1.2 s each) says the rounds have begun.
    from conftest import interrupt_run

    out = tmp_path / "r.h5"
    out.write_bytes(b"the old controller")
    rc, err, took, left = interrupt_run(
        [SYMCTL, "synthesize", "specs/vehicle.yaml", "-o", str(out), "--workers", "2", "-q"],
        busy_cpu=1.0, children=2, children_cpu=4.0)
    assert rc == 130 and err == "symctl: interrupted\n", err
    assert took < 15.0
    assert out.read_bytes() == b"the old controller"
    assert [p.name for p in tmp_path.iterdir()] == ["r.h5"]
    assert not left, left
