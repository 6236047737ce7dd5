"""Baselines run through the same evaluation protocol as the DQN (paper 000 has none; issue 3 item 6).

A policy is a callable ``act(obs, info) -> actions``: ``obs`` a (B, 3, H, W) uint8 batch, ``info`` a
dict of per-env arrays from the env (``level_index``, ``vehicle``, ...), actions int64 (B,) with
0 decrease, 1 no action, 2 increase. Only the oracle reads ``info``; the others see pixels only.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Protocol, Sequence

import numpy as np

from pixelpilot.worlds.illumination.env import DECREASE, INCREASE, NO_ACTION, EnvData
from pixelpilot.worlds.illumination.quality import lightness


class PolicyFn(Protocol):
    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray: ...


def random_policy(seed: int = 0) -> PolicyFn:
    rng = np.random.default_rng(seed)
    return lambda obs, info: rng.integers(0, 3, size=len(obs))


def no_action_policy() -> PolicyFn:
    return lambda obs, info: np.full(len(obs), NO_ACTION, np.int64)


def mean_lightness_batch(obs: np.ndarray) -> np.ndarray:
    """Mean CIELAB L* (0-255) of each image of a (B, 3, H, W) batch."""
    return np.array([float(lightness(o).mean()) for o in obs])


def feedback_policy(setpoint: float, deadband: float) -> PolicyFn:
    """Classic brightness feedback: drive mean L* into [setpoint - deadband, setpoint + deadband]."""

    def act(obs: np.ndarray, info: dict) -> np.ndarray:
        m = mean_lightness_batch(obs)
        return np.where(m < setpoint - deadband, INCREASE, np.where(m > setpoint + deadband, DECREASE, NO_ACTION))

    return act


def reachable_distance(target: np.ndarray, step_size: int) -> np.ndarray:
    """Fewest actions from each setting index to any index in ``target`` (bool (S,)); moves are
    +-step_size clipped at the ends, as in the env. Unreachable: a large number (S * 10)."""
    S = len(target)
    dist = np.full(S, S * 10, np.int64)
    q = deque(int(i) for i in np.flatnonzero(target))
    dist[list(q)] = 0
    # Breadth-first search on the reversed move graph: i reaches j = clip(i +- step).
    preds: list[list[int]] = [[] for _ in range(S)]
    for i in range(S):
        for d in (-step_size, step_size):
            preds[min(max(i + d, 0), S - 1)].append(i)
    while q:
        j = q.popleft()
        for i in preds[j]:
            if dist[i] > dist[j] + 1:
                dist[i] = dist[j] + 1
                q.append(i)
    return dist


def zone_sets(data: EnvData) -> tuple[np.ndarray, np.ndarray]:
    """Per vehicle: settings where any capture is in the zone, and the oracle's target settings
    (all captures in the zone; a majority, or any, where no setting has all)."""
    zone = data.in_zone  # (V, S, C)
    any_ = zone.any(-1)
    target = zone.all(-1)
    for v in range(zone.shape[0]):
        if not target[v].any():
            target[v] = zone[v].mean(-1) > 0.5
        if not target[v].any():
            target[v] = any_[v]
    return any_, target


def oracle_policy(data: EnvData | Sequence[EnvData], step_size: int) -> PolicyFn:
    """Knows the zone: takes the action that minimises the remaining moves to a target setting.

    ``data``: the env's data, or one per batch row when each row is a different env (the protocol
    steps one env per vehicle).
    """
    datas = [data] if isinstance(data, EnvData) else list(data)
    # dist[row][vehicle] = (S,) moves to the target settings
    dist = [np.stack([reachable_distance(t, step_size) for t in zone_sets(d)[1]]) for d in datas]

    def act(obs: np.ndarray, info: dict) -> np.ndarray:
        v = np.asarray(info["vehicle"]).reshape(-1)
        s = np.asarray(info["level_index"]).reshape(-1)
        out = np.empty(len(s), np.int64)
        for i in range(len(s)):
            d = dist[i if len(dist) > 1 else 0][v[i]]
            S = len(d)
            cand = np.array([s[i], max(s[i] - step_size, 0), min(s[i] + step_size, S - 1)])
            # order: no action, decrease, increase; argmin takes the first, so ties favour no action
            out[i] = (NO_ACTION, DECREASE, INCREASE)[int(np.argmin(d[cand]))]
        return out

    return act


def tune_feedback(run: Callable[[PolicyFn], float], mean_l_in_zone: np.ndarray) -> tuple[float, float, float]:
    """Grid-search setpoint and deadband of the feedback controller on the training vehicles.

    ``run(policy)`` returns the in-zone fraction of a protocol run on training images;
    ``mean_l_in_zone`` are the mean L* of the training images that are in the zone (the candidate
    setpoints are their percentiles). Returns (setpoint, deadband, in_zone_fraction).
    """
    best = (0.0, 0.0, -1.0)
    setpoints = np.unique(np.round(np.percentile(mean_l_in_zone, np.arange(10, 91, 10)), 1))
    spread = float(np.percentile(mean_l_in_zone, 75) - np.percentile(mean_l_in_zone, 25))
    deadbands = np.unique(np.round(np.array([0.1, 0.25, 0.5, 0.75, 1.0, 1.5]) * max(spread, 1.0), 1))
    for sp in setpoints:
        for db in deadbands:
            frac = run(feedback_policy(float(sp), float(db)))
            if frac > best[2]:
                best = (float(sp), float(db), frac)
    return best
