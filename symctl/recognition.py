"""Plan recognition by planning with symbolic controllers (Section V.A).

Given observations ``o(0..T)`` of a teammate's position (with gaps) and one
controller per candidate target, each candidate gets a *virtual trajectory*:
its closed loop from the observed position, without disturbance.  A
candidate stays *consistent* while the observations lie within ``kappa`` of
its virtual trajectory (Euclidean distance between ``o(i)`` and the virtual
state ``i - i0`` steps after the recognition started at ``i0``).  When no
candidate is consistent any more, the observed agent deviates from every
plan: the recognition restarts from its current position, as in the paper.

Beside the consistency test, a posterior over the consistent candidates in
the style of Ramirez and Geffner: ``P(c | o) ~ exp(-beta * Delta_c)`` with the
cost difference ``Delta_c = E + V_c(o(i)) - V_c(o(i0))``, the cost of the best
plan for ``c`` that passes through the observations minus that of the best
plan from the start; ``E = (i - i0) * g_min`` estimates the cost spent so
far (the same for every candidate), and the value functions give the costs
by lookup.  At a restart the last posterior, mixed half and half with the
uniform distribution, becomes the prior of the new recognition (evidence
already gathered is not thrown away, but a new target can take over).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .mission import check_same_grid
from .simulation import simulate

KAPPA = 0.15
BETA = 1.0


@dataclass
class Recognition:
    """Result of :func:`recognize`.

    ``steps`` holds one dict per observation row: ``index``, ``t``,
    ``observed`` (False for a gap), ``consistent`` (names), ``posterior``
    (name -> probability), ``inferred`` (the most probable consistent
    candidate, or None), ``restarted`` (a new recognition started here),
    ``distance`` (name -> distance to its virtual trajectory).
    """

    steps: list = field(default_factory=list)
    inferred: str = None
    stable_from: int = None
    restarts: list = field(default_factory=list)

    def final(self):
        return {"inferred": self.inferred, "stable_from_index": self.stable_from,
                "restarts": self.restarts, "observations": sum(s["observed"] for s in self.steps)}


class _Virtual:
    """Virtual trajectories of every candidate from one start."""

    def __init__(self, named, specs, start, horizon):
        self.paths = {}
        for name, art in named.items():
            c = int(art.grid.locate(start[None])[0])
            if c < 0 or art.controller.input[c] == -1:
                self.paths[name] = None  # the candidate's controller cannot start here
                continue
            tr = simulate(art, specs[name], start[None], steps=horizon, disturbance="none")
            n = int(tr.steps[0])
            self.paths[name] = tr.states[: n + 1, 0]

    def at(self, name, k):
        p = self.paths[name]
        if p is None:
            return None
        return p[min(k, p.shape[0] - 1)]


class Monitor:
    """An incremental plan recognition monitor (one per observed teammate).

    Parameters
    ----------
    named : dict name -> Artifact
    specs : dict name -> OdeSpec
    kappa, beta : float
    horizon : int
    """

    def __init__(self, named, specs, kappa=KAPPA, beta=BETA, horizon=600):
        check_same_grid(named)
        self.named, self.specs = named, specs
        self.kappa, self.beta, self.horizon = kappa, beta, horizon
        self.names = list(named)
        self.gmin = min(float(a.abstraction.cost.min()) for a in named.values())
        self.grid = named[self.names[0]].grid
        self.virt = None
        self.i0 = self.o0 = self.alive = None
        self.prior = {n: 1.0 / len(self.names) for n in self.names}
        self.post = dict(self.prior)
        self.inferred = None

    def paths(self):
        """The current virtual trajectories: name -> (T, d) (None: cannot start)."""
        return {} if self.virt is None else {n: p for n, p in self.virt.paths.items()
                                              if p is not None}

    def observe(self, i, o):
        """Take the observation ``o`` (d,) at step ``i``; returns the step record."""
        names = self.names
        o = np.asarray(o, dtype=np.float64)
        step = {"restarted": False}
        dist = None
        if self.virt is not None:
            dist = {n: (float(np.linalg.norm(o - self.virt.at(n, i - self.i0)))
                        if self.virt.at(n, i - self.i0) is not None else np.inf) for n in names}
            for n in names:
                if dist[n] > self.kappa:
                    self.alive[n] = False
        if self.virt is None or not any(self.alive.values()):
            if self.virt is not None:
                self.prior = {n: 0.5 * self.post.get(n, 0.0) + 0.5 / len(names) for n in names}
            self.virt = _Virtual(self.named, self.specs, o, self.horizon)
            self.i0, self.o0 = i, o
            self.alive = {n: self.virt.paths[n] is not None for n in names}
            dist = {n: 0.0 if self.alive[n] else np.inf for n in names}
            step["restarted"] = True
        c = int(self.grid.locate(o[None])[0])
        c0 = int(self.grid.locate(self.o0[None])[0])
        delta = {}
        for n in names:
            V = self.named[n].controller.value
            if self.alive[n] and c >= 0 and c0 >= 0 and np.isfinite(V[c]):
                delta[n] = (i - self.i0) * self.gmin + V[c] - V[c0]
        if delta:
            lo = min(delta.values())
            wts = {n: self.prior[n] * np.exp(-self.beta * (d - lo)) for n, d in delta.items()}
            tot = sum(wts.values())
            self.post = {n: float(wts.get(n, 0.0) / tot) if tot > 0 else 0.0 for n in names}
            inferred = max(delta, key=lambda n: (self.post[n], -names.index(n)))
        else:
            self.post = {n: 0.0 for n in names}
            inferred = None
        step["changed"] = inferred != self.inferred
        self.inferred = inferred
        step.update(consistent=[n for n in names if self.alive[n]], posterior=dict(self.post),
                    inferred=inferred,
                    distance={n: (None if not np.isfinite(d) else d) for n, d in dist.items()})
        return step


def recognize(named, specs, observations, times=None, kappa=KAPPA, beta=BETA, horizon=600):
    """Recognize which candidate controller the observed agent follows.

    Parameters
    ----------
    named : dict name -> Artifact
        One controller per candidate target (same grid).
    specs : dict name -> OdeSpec
    observations : ndarray (T, d), float64
        ``nan`` rows are gaps (no observation).
    times : ndarray (T,), optional
    kappa, beta : float
    horizon : int
        Length of the virtual trajectories, in steps.

    Returns
    -------
    Recognition
    """
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[0] == 0:
        raise InputError("no observations")
    seen = np.all(np.isfinite(obs), axis=1)
    if not seen.any():
        raise InputError("no complete observation (every row has a gap)")
    mon = Monitor(named, specs, kappa=kappa, beta=beta, horizon=horizon)
    res = Recognition()
    history = []
    for i in range(obs.shape[0]):
        t = None if times is None or not np.isfinite(times[i]) else float(times[i])
        step = {"index": i, "t": t,
                "observed": bool(seen[i])}
        if seen[i]:
            r = mon.observe(i, obs[i])
            r.pop("changed")
            step.update(r)
            if r["restarted"]:
                res.restarts.append(i)
        else:
            last = history[-1] if history else {}
            step.update(restarted=False, consistent=last.get("consistent", []),
                        posterior=last.get("posterior", {}), inferred=last.get("inferred"),
                        distance={})
        history.append(step)
    res.steps = history
    res.inferred = history[-1]["inferred"]
    stable = None
    for s in reversed(history):
        if s["inferred"] != res.inferred:
            break
        stable = s["index"]
    res.stable_from = stable
    return res
