"""Evaluation protocol of paper 000 section IV, for any policy (DQN or baseline) on the same sequence.

Each vehicle gets its own env (one vehicle, no episode end inside the run) stepped for ``iterations``
steps (paper: 2000) with an abrupt jump to a very high or very low level every ``abrupt_interval``
steps. All envs of a run are stepped in lockstep so the policy sees one batch per step. Every policy
uses the same seeds, hence the same start, captures and abrupt jumps: only its own actions differ.

Metrics (issue 3 item 7), computed on the images observed after each action (t = 1..iterations):

* ``in_zone_fraction``: share of observed images with q >= 0.
* ``recovery_steps_mean``: after each abrupt change at t_c, the fewest k >= 0 with the image at
  t_c + k in the zone; a change not recovered before the next one (or the end) counts the steps it
  had and is reported in ``unrecovered``. A jump on the very last step has no time to recover and is
  left out.
* ``recovery_steps_optimal_mean``: for the same changes, the fewest actions from the jumped-to setting
  to any setting with an in-zone capture (breadth-first search over the env's moves): the oracle's
  lower bound. ``recovery_ratio`` = recovery_steps_mean / recovery_steps_optimal_mean.
* ``reversals_per_100_steps``: an increase right after a decrease or vice versa, chosen on an in-zone
  image (oscillation inside the zone), per 100 steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from pixelpilot.worlds.illumination.baselines import PolicyFn, reachable_distance, zone_sets
from pixelpilot.evaluation.rollout import rollout
from pixelpilot.worlds.illumination.env import DECREASE, INCREASE, IlluminationEnv

METRIC_KEYS = ("in_zone_fraction", "recovery_steps_mean", "recovery_steps_optimal_mean", "recovery_ratio",
               "reversals_per_100_steps")


@dataclass
class Trace:
    """One vehicle's run: index 0 is the reset observation, action t leads to observation t + 1."""

    vehicle: str
    level_index: np.ndarray   # (T+1,)
    level: np.ndarray         # (T+1,) combined level
    q: np.ndarray             # (T+1,)
    in_zone: np.ndarray       # (T+1,) bool
    abrupt: np.ndarray        # (T+1,) bool
    actions: np.ndarray       # (T,)
    optimal_distance: np.ndarray  # (S,) fewest moves from each setting to an in-zone setting
    zone_any: np.ndarray      # (S,) bool: some capture in the zone
    zone_levels: np.ndarray   # (S,) combined level per setting index


@dataclass
class Metrics:
    in_zone_fraction: float
    recovery_steps_mean: float | None
    recovery_steps_optimal_mean: float | None
    recovery_ratio: float | None
    reversals_per_100_steps: float
    changes: int = 0
    unrecovered: int = 0
    steps: int = 0
    recovery_steps: list[int] = field(default_factory=list)
    recovery_steps_optimal: list[int] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in (*METRIC_KEYS, "changes", "unrecovered", "steps")}


def recovery_counts(in_zone: np.ndarray, abrupt: np.ndarray) -> tuple[list[int], list[int], list[bool]]:
    """For each abrupt change (bool over t = 0..T): (change time, steps to the zone, recovered?)."""
    T = len(in_zone) - 1
    times = [int(t) for t in np.flatnonzero(abrupt) if t < T]
    ends = times[1:] + [T + 1]
    steps, recovered = [], []
    for tc, end in zip(times, ends):
        window = np.flatnonzero(in_zone[tc:end])
        if len(window):
            steps.append(int(window[0]))
            recovered.append(True)
        else:
            steps.append(end - tc)
            recovered.append(False)
    return times, steps, recovered


def trace_metrics(traces: Sequence[Trace]) -> Metrics:
    """Metrics pooled over one or more traces (a vehicle, or a group of vehicles).

    A vehicle without any in-zone setting has no optimal recovery: its changes count in
    ``recovery_steps_mean`` but not in the optimum or the ratio (which pairs only changes with one).
    """
    in_zone, rec, opt, paired, flips, steps, unrec = [], [], [], [], 0, 0, 0
    for tr in traces:
        in_zone.append(tr.in_zone[1:])
        times, st, ok = recovery_counts(tr.in_zone, tr.abrupt)
        rec += st
        reachable = tr.optimal_distance < 10 * len(tr.optimal_distance)
        for t, k in zip(times, st):
            if reachable[tr.level_index[t]]:
                opt.append(int(tr.optimal_distance[tr.level_index[t]]))
                paired.append(k)
        unrec += sum(not o for o in ok)
        a = tr.actions
        flip = ((a[1:] == INCREASE) & (a[:-1] == DECREASE)) | ((a[1:] == DECREASE) & (a[:-1] == INCREASE))
        flips += int((flip & tr.in_zone[1:-1]).sum())  # action t chosen on the in-zone image t
        steps += len(a)
    rec_mean = float(np.mean(rec)) if rec else None
    opt_mean = float(np.mean(opt)) if opt else None
    if not opt:
        ratio = None
    elif sum(opt) == 0:
        ratio = 1.0 if sum(paired) == 0 else None
    else:
        ratio = float(np.mean(paired)) / float(np.mean(opt))
    return Metrics(float(np.concatenate(in_zone).mean()), rec_mean, opt_mean, ratio,
                   100.0 * flips / max(steps, 1), len(rec), unrec, steps, rec, opt)


class _Recorder:
    """Level index, q and abrupt flags of every env at t = 0..T (index 0: the reset observation)."""

    def __init__(self, n: int, T: int):
        self.T = T
        self.idx = np.zeros((n, T + 1), np.int64)
        self.q = np.zeros((n, T + 1))
        self.abrupt = np.zeros((n, T + 1), bool)
        self.t = np.zeros(n, np.int64)
        self.last: list[dict] = [{} for _ in range(n)]

    def _record(self, slot: int, info: dict) -> None:
        t = self.t[slot]
        self.idx[slot, t], self.q[slot, t], self.abrupt[slot, t] = info["level_index"], info["q"], info["abrupt_change"]
        self.last[slot] = info

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        self._record(slot, info)

    def on_step(self, slot: int, episode: int, seen, action: int, reward: float, info: dict) -> None:
        self.t[slot] += 1
        self._record(slot, info)

    def on_end(self, slot: int, episode: int, info: dict) -> None:
        if self.t[slot] < self.T:
            raise RuntimeError("a protocol env ended early; build it with terminate_on_invalid=False")


def protocol_seeds(n: int, seed: int) -> list[int]:
    """The seeds of a protocol run's ``n`` envs (one sequence each)."""
    return [seed + 7919 * i for i in range(n)]


def run_protocol(envs: Sequence[IlluminationEnv], policy: PolicyFn, seed: int = 0,
                 record: Callable[[list, list[int]], Any] | None = None) -> list[Trace]:
    """Step the envs in lockstep with ``policy`` for their full episode; returns one trace per env.
    ``record(envs, seeds)``: a rollout callback that watches the run (videos of its first sequences)."""
    T = envs[0].episode_length
    if any(e.episode_length != T for e in envs):
        raise ValueError("protocol envs must share episode_length (the run length)")
    n = len(envs)
    rec = _Recorder(n, T)

    def act(obs: np.ndarray, slots: list[int], infos: list[dict]) -> np.ndarray:
        batch_info = {k: np.array([inf[k] for inf in infos]) for k in ("vehicle", "level_index", "q", "in_zone")}
        return np.asarray(policy(obs, batch_info), dtype=np.int64).reshape(len(slots))

    seeds = protocol_seeds(n, seed)
    ep = rollout(envs, act, seeds, [rec] + ([record(list(envs), seeds)] if record is not None else []))
    traces = []
    for i, e in enumerate(envs):
        d = e.data
        zone_any, _ = zone_sets(d)
        v = rec.last[i]["vehicle"]
        traces.append(Trace(d.vehicles[v], rec.idx[i], d.level[v][rec.idx[i]], rec.q[i], rec.q[i] >= 0, rec.abrupt[i],
                            ep.actions[i], reachable_distance(zone_any[v], e.step_size), zone_any[v], d.level[v]))
    return traces
