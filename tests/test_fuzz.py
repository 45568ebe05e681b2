"""Damaged and crafted controller files never crash a command.

Mutants of small controllers (a 2-D grid with a periodic angle, the finite
system of Fig. 3, and a safety controller of each kind, with their packed
permissive input sets): random byte flips anywhere in the file, and single
dataset entries (or attributes) set to extreme values -- the type's min and
max, -1, 0, NaN, +-inf, the old value +-1.  Every command that reads a
controller (``info``, ``verify`` with its numpy and its kernel engine,
``insert-obstacle`` in both modes,
``simulate`` with and without an injected obstacle, ``recognize``,
``mission-plan``) must exit 0, 1 or 2 within 10 s on each: never 4 (an
internal error), never a signal, never a hang.

The commands run in-process in a few worker processes
(``tests/fuzz_cli.py``), each handling many files; a worker that dies or
hangs names the job it was running.
"""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from symctl import artifact
from symctl.spec import load_spec
from symctl.synthesis import synthesize

pytestmark = [pytest.mark.cli, pytest.mark.slow]

HERE = Path(__file__).resolve().parent

#: A small grid: 16 x 8 cells, 6 inputs, a periodic angle the dynamics read.
ODE = """\
symctl: 1
name: fuzz-ode
kind: ode
states:
  - {name: p, lower: 0, upper: 4, cells: 16}
  - {name: th, lower: -pi, upper: pi, cells: 8, periodic: true}
inputs:
  - {name: v, values: [-1, 0, 1]}
  - {name: w, values: [-1, 1]}
sampling_time: 0.5
dynamics:
  p: v * (1 + 0.1 * cos(th))
  th: w
disturbance: {p: 0.01}
growth_bound:
  p: {th: 0.1 * abs(v)}
target:
  - {p: [3, 4]}
obstacles:
  - {p: [1.4, 1.6], th: [0, 1]}
cost: "1 + 0.1 * p"
"""

#: The same grid as a safety game (objective: safety): permissive input sets.
SAFETY_ODE = ODE.replace("kind: ode\n", "kind: ode\nobjective: safety\n").replace(
    "target:\n  - {p: [3, 4]}\n", "safe:\n  - {p: [0.3, 3.7]}\n").replace(
    'cost: "1 + 0.1 * p"\n', "")

SAFETY_FINITE = """\
symctl: 1
name: fuzz-safety-finite
kind: finite
objective: safety
states: 8
inputs: 3
transitions:
  0: {0: [1], 1: [2], 2: [0, 3]}
  1: {0: [0], 2: [4]}
  2: {0: [2, 3], 1: [5]}
  3: {1: [0]}
  5: {0: [5, 6]}
  6: {0: [6]}
safe: [0, 1, 2, 3, 5, 6]
"""

#: Per command: CPU seconds a job may take at most (a hang or a runaway).
LIMIT_S = 10.0

#: Every mutant and every command family: the issue asks for >= 200 mutants.
MIN_MUTANTS = 200


def _extremes(a, rng):
    """Replacement values for one entry of an array of a's dtype."""
    if a.dtype.kind == "f":
        fi = np.finfo(a.dtype)
        base = [np.nan, np.inf, -np.inf, fi.min, fi.max, -1.0, 0.0]
    else:
        ii = np.iinfo(a.dtype)
        base = [ii.min, ii.max, -1, 0]
    return base + ["+1", "-1"]


def _mutate_value(path, key, value, rng):
    with h5py.File(path, "r+") as f:
        ds = f[key]
        a = ds[()]
        if a.size == 0:
            return False
        idx = tuple(rng.randrange(n) for n in a.shape)
        if value in ("+1", "-1"):
            d = 1 if value == "+1" else -1
            if a.dtype.kind == "f":
                a[idx] = a[idx] + d
            else:
                ii = np.iinfo(a.dtype)
                a[idx] = np.clip(int(a[idx]) + d, ii.min, ii.max)
        elif a.dtype.kind == "f":
            a[idx] = value
        else:  # (-1 wraps around in an unsigned type)
            a[idx] = np.array(value, dtype=np.int64).astype(a.dtype)
        ds[...] = a
    return True


#: Attribute mutations: (group, attribute, new value).
ATTRS = [
    ("/", "kind", "grid"), ("/", "format_major", 0), ("/", "format_minor", -1),
    ("/", "state_names", "[\"a\"]"), ("/", "state_names", "{not json"),
    ("/", "input_names", "[]"), ("/", "spec_text", "symctl: 1\nname: x\n"),
    ("/", "spec_text", "\x01\x02: ["), ("/controller", "value_semantics", "best"),
    ("/history", "insertions", "[1, 2]"), ("/transitions", "n_states", 7),
    ("/transitions", "n_inputs", 3), ("/transitions", "n_states", -1),
]


def make_mutants(good, out, rng, flips):
    """Write mutants of ``good`` into ``out``; returns their paths."""
    paths = []
    data = good.read_bytes()
    for i in range(flips):
        b = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            pos = rng.randrange(len(b))
            b[pos] ^= 1 << rng.randrange(8) if rng.random() < 0.5 else rng.randrange(1, 256)
        p = out / f"flip{i:03d}.h5"
        p.write_bytes(bytes(b))
        paths.append(p)
    with h5py.File(good, "r") as f:
        keys = []
        f.visititems(lambda k, o: keys.append(k) if isinstance(o, h5py.Dataset) else None)
        arrays = {k: f[k][()] for k in keys}
    for key in sorted(keys):
        for j, value in enumerate(_extremes(arrays[key], rng)):
            p = out / f"val-{key.replace('/', '.')}-{j}.h5"
            shutil.copy(good, p)
            if _mutate_value(p, key, value, rng):
                paths.append(p)
            else:
                p.unlink()
    for j, (grp, name, value) in enumerate(ATTRS):
        p = out / f"attr{j:02d}.h5"
        shutil.copy(good, p)
        with h5py.File(p, "r+") as f:
            if grp in f and (grp != "/transitions" or name in f[grp].attrs):
                f[grp].attrs[name] = value
                # as a file written before the attributes had a checksum
                del f.attrs["attrs_sha256"]
            else:
                p.unlink()
                continue
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def mutants(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    art = synthesize(load_spec(ODE))[0]
    good = d / "good.h5"
    artifact.save(good, art)
    fin = synthesize(load_spec(HERE.parent / "specs" / "fig3.yaml"))[0]
    good_fin = d / "good-finite.h5"
    artifact.save(good_fin, fin)
    rng = random.Random(20240613)
    (d / "ode").mkdir()
    (d / "finite").mkdir()
    ode = make_mutants(good, d / "ode", rng, flips=110)
    finite = make_mutants(good_fin, d / "finite", rng, flips=40)
    saf = synthesize(load_spec(SAFETY_ODE))[0]
    assert saf.safety and saf.controller.winning.any()
    good_saf = d / "good-safety.h5"
    artifact.save(good_saf, saf)
    saf_fin = synthesize(load_spec(SAFETY_FINITE))[0]
    assert saf_fin.controller.winning.any()
    good_saf_fin = d / "good-safety-finite.h5"
    artifact.save(good_saf_fin, saf_fin)
    (d / "safety").mkdir()
    (d / "safety-finite").mkdir()
    safety = make_mutants(good_saf, d / "safety", rng, flips=60)
    safety_finite = make_mutants(good_saf_fin, d / "safety-finite", rng, flips=30)
    obs = d / "obs.csv"
    obs.write_text("t,p,th\n0,0.4,-1.2\n1,0.9,-0.7\n2,,\n3,1.8,0.3\n4,2.3,0.8\n")
    assert len(ode) >= MIN_MUTANTS, len(ode)
    return {"dir": d, "good": good, "good_finite": good_fin, "ode": ode, "finite": finite,
            "obs": obs, "good_safety": good_saf, "good_safety_finite": good_saf_fin,
            "safety": safety, "safety_finite": safety_finite}


def run_jobs(jobs, tmp_path, warm=(), workers=2):
    """Run the jobs in ``workers`` processes, each after the untimed jobs
    ``warm`` (on the good files: the first run of a kernel may compile it);
    returns {id: result}.  Each worker runs its warm-ups on its own copies of
    the files named ``warm-*.h5`` (a warm-up that patches its file in place
    would otherwise change the file under the other worker's warm-ups)."""
    results, procs = {}, []
    timeout = 600 + LIMIT_S * 2 + 0.25 * len(jobs)
    for w in range(workers):
        # a job given as a list of jobs: they run in order in one worker
        part = [j for g in jobs[w::workers] for j in (g if isinstance(g, list) else [g])]
        own = {}

        def private(a, w=w, own=own):
            p = Path(a)
            if not (p.name.startswith("warm-") and p.suffix == ".h5" and p.is_file()):
                return a
            if a not in own:
                own[a] = str(p.with_name(f"w{w}-{p.name}"))
                shutil.copy(p, own[a])
            return own[a]

        warm_w = [dict(j, id=f"warm-up {j['id']}", args=[private(a) for a in j["args"]])
                  for j in warm]
        jf = tmp_path / f"jobs{w}.json"
        jf.write_text(json.dumps(warm_w + part))
        procs.append((subprocess.Popen([sys.executable, str(HERE / "fuzz_cli.py"), str(jf)],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True), part))
    for proc, part in procs:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        lines = [json.loads(ln) for ln in out.splitlines() if ln.startswith("{")]
        started = [ln["start"] for ln in lines if "start" in ln]
        done = {ln["id"]: ln for ln in lines if "id" in ln}
        hung = [s for s in started if s not in done]
        assert proc.returncode == 0, (f"worker exited with {proc.returncode} (a negative "
                                      f"code is a signal) while running {hung}: {err[-2000:]}")
        assert len(done) == len(part) + len(warm), f"worker stopped early: {hung}: {err[-2000:]}"
        for k, v in done.items():
            if k.startswith("warm-up "):
                assert v["code"] == 0, v
            else:
                results[k] = v
    return results


def check(results, allowed=(0, 1, 2)):
    counts = {}
    for v in results.values():
        counts[v["code"]] = counts.get(v["code"], 0) + 1
    print("exit codes:", counts)
    bad = {k: (v["code"], v["out"]) for k, v in results.items() if v["code"] not in allowed}
    assert not bad, f"{len(bad)} jobs exited with codes outside {allowed}: " + "; ".join(
        f"{k}: exit {c}: {o}" for k, (c, o) in list(bad.items())[:10])
    # a refusal (exit 2) is symctl's one-line message, not something else
    # that happened to exit with 2
    odd = {k: v["out"] for k, v in results.items()
           if v["code"] == 2 and not v["out"].startswith("symctl: error:")}
    assert not odd, f"exit 2 without symctl's error line: {list(odd.items())[:10]}"
    slow = {k: round(v["seconds"], 2) for k, v in results.items() if v["seconds"] > LIMIT_S}
    assert not slow, f"jobs over {LIMIT_S} s of CPU: {slow}"


def copies(paths, dst):
    dst.mkdir()
    out = []
    for p in paths:
        q = dst / p.name
        shutil.copy(p, q)
        out.append(q)
    return out


def test_fuzz_info_and_verify(mutants, tmp_path):
    files = mutants["ode"] + mutants["finite"]
    jobs = []
    for p in files:
        jobs.append({"id": f"info {p.parent.name}/{p.name}", "args": ["info", str(p), "--json"]})
        jobs.append({"id": f"verify {p.parent.name}/{p.name}", "args": ["verify", str(p), "-q"]})
        jobs.append({"id": f"verify --engine kernel {p.parent.name}/{p.name}",
                     "args": ["verify", str(p), "-q", "--engine", "kernel"]})
    res = run_jobs(jobs, tmp_path)
    check(res)
    codes = [v["code"] for v in res.values()]
    # the mutants exercise both outcomes: most are refused, some open
    assert codes.count(2) > len(files) // 2 and codes.count(0) > 10
    # both engines of verify reach the same verdict on every mutant
    differ = [p.name for p in files if res[f"verify {p.parent.name}/{p.name}"]["code"]
              != res[f"verify --engine kernel {p.parent.name}/{p.name}"]["code"]]
    assert not differ, differ


def insert_jobs(p, finite):
    if finite:
        return [["insert-obstacle", str(p), "--state", "6", "-q"]]
    return [["insert-obstacle", str(p), "--box", "p=2:2.5", "-q"],
            ["insert-obstacle", str(p), "--box", "p=0.2:0.4,th=-1:0", "--mode", "optimal", "-q"],
            ["insert-obstacle", str(p), "--box", "p=2.6:2.8", "--evaluate", "-q"]]


def test_fuzz_insert_obstacle(mutants, tmp_path):
    """Both modes (and the stopgap with re-evaluation), on files patched in
    place one insertion after the other."""
    jobs, warm = [], []
    for finite in (False, True):
        key = "finite" if finite else "ode"
        files = copies(mutants[key], tmp_path / key)
        w = tmp_path / f"warm-{key}.h5"
        shutil.copy(mutants["good_finite" if finite else "good"], w)
        warm += [{"id": " ".join(a[2:]), "args": a} for a in insert_jobs(w, finite)]
        for p in files:  # (the jobs on one file run in order in one worker)
            jobs.append([{"id": f"{' '.join(a[2:])} {key}/{p.name}", "args": a}
                         for a in insert_jobs(p, finite)])
    res = run_jobs(jobs, tmp_path, warm=warm)
    check(res)
    assert sum(v["code"] == 0 for v in res.values()) > 10


def sim_jobs(p, good, obs, inject):
    sim = ["simulate", str(p), "--from", "0.4,-1.2", "--steps", "30", "--seed", "1", "--json"]
    return [sim + (["--inject", "3:p=2:2.5"] if inject else []),
            ["recognize", str(obs), "--candidate", f"A={p}", "--candidate", f"B={good}",
             "--horizon", "40", "-q"],
            ["mission-plan", "--controller", f"A={p}", "--controller", f"B={good}",
             "--position", "0.4,-1.2", "--remaining", "A,B", "--json"]]


def test_fuzz_simulate_recognize_mission_plan(mutants, tmp_path):
    good, obs = mutants["good"], mutants["obs"]
    warm = [{"id": a[0], "args": a} for a in sim_jobs(good, good, obs, True)]
    jobs = [{"id": f"{a[0]}{' (inject)' if i % 2 else ''} {p.name}", "args": a}
            for i, p in enumerate(mutants["ode"]) for a in sim_jobs(p, good, obs, i % 2)]
    res = run_jobs(jobs, tmp_path, warm=warm)
    check(res)
    assert sum(v["code"] == 0 for v in res.values()) > 30


def test_fuzz_safety_controllers(mutants, tmp_path):
    """Every command on mutants of the two safety controllers: info, verify,
    both insertion modes (patched in place one after the other), simulate
    with and without an injection, recognize and mission-plan (which refuse
    a safety controller)."""
    good, obs = mutants["good"], mutants["obs"]
    jobs, warm = [], []
    for key, finite in (("safety", False), ("safety_finite", True)):
        files = copies(mutants[key], tmp_path / key)
        w = tmp_path / f"warm-{key}.h5"
        shutil.copy(mutants[f"good_{key}"], w)
        if finite:
            ins = [["insert-obstacle", "{p}", "--state", "1", "-q"],
                   ["insert-obstacle", "{p}", "--state", "5", "--mode", "optimal", "-q"]]
            other = []
        else:
            ins = [["insert-obstacle", "{p}", "--box", "p=2:2.5", "-q"],
                   ["insert-obstacle", "{p}", "--box", "p=0.6:0.8,th=-1:0", "--mode", "optimal",
                    "-q"]]
            other = [["simulate", "{p}", "--from", "1.875,0.3927", "--steps", "20", "--seed", "1",
                      "--json"],
                     ["simulate", "{p}", "--runs", "5", "--steps", "10", "--seed", "1",
                      "--inject", "2:p=2.6:2.8", "--json"],
                     ["recognize", str(obs), "--candidate", "A={p}", "--candidate", f"B={good}",
                      "--horizon", "20", "-q"],
                     ["mission-plan", "--controller", "A={p}", "--position", "1,0.5",
                      "--remaining", "A", "--json"]]
        cmds = [["info", "{p}", "--json"], ["verify", "{p}", "-q"],
                ["verify", "{p}", "-q", "--engine", "kernel"]] + other + ins
        warm += [{"id": f"{key} {c[0]} {i}", "args": [a.replace("{p}", str(w)) for a in c]}
                 for i, c in enumerate(cmds) if c[0] in ("simulate", "insert-obstacle")]
        for p in files:
            jobs.append([{"id": f"{c[0]} {i} {key}/{p.name}",
                          "args": [a.replace("{p}", str(p)) for a in c]}
                         for i, c in enumerate(cmds)])
    res = run_jobs(jobs, tmp_path, warm=warm)
    check(res)
    assert sum(v["code"] == 0 for v in res.values()) > 30
