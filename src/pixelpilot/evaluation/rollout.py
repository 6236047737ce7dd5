"""The rollout engine: seeded episodes on a list of envs, stepped in lockstep.

Every place that plays whole episodes (evaluation, periodic evaluation, the attack grid, the
illumination protocol, the navigation report's trajectories) calls :func:`rollout`. Episode ``e`` is
reset with ``seeds[e]``; ``len(envs)`` slots play at once, a slot whose episode ends takes the next
seed, and one call of ``act`` chooses the actions of every live slot (one batched forward pass).
What a caller needs beyond returns, actions and the world's declared metrics comes from callbacks:

- ``on_reset(slot, episode, obs, info)``: an episode starts;
- ``transform(slots, batch) -> batch``: change the readings before the agent sees them (attacks);
- ``choose(slots, batch, actions) -> actions``: change the chosen actions (a detector's fallback);
- ``on_step(slot, episode, seen, action, reward, info)``: after each env step (``seen``: the reading
  the agent acted on);
- ``on_end(slot, episode, info)``: the episode ended (terminated or truncated).

Each is optional; callbacks run in the order given.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core import batch as B
from pixelpilot.core.metrics import EpisodeMetrics, InfoMetric, declared_metrics

# (observation batch of the live slots, their slot indices, their latest infos) -> actions
Actor = Callable[[Any, list[int], list[dict]], np.ndarray]


def epsilon_greedy(policy, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> Actor:
    """An actor from anything with ``act(batch, epsilon, rng)`` (a trained Policy, a learner)."""
    rng = rng if rng is not None else np.random.default_rng(0)

    def act(batch: Any, slots: list[int], infos: list[dict]) -> np.ndarray:
        return np.asarray(policy.act(batch, epsilon, rng))

    return act


@dataclass
class Episodes:
    """What a rollout played, per episode in seed order."""

    seeds: list[int]
    rewards: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    final_infos: list[dict] = field(default_factory=list)
    metrics: list[dict[str, float]] = field(default_factory=list)  # declared metrics, per episode
    summary: dict[str, float] = field(default_factory=dict)        # declared metrics, aggregated
    declared: tuple[InfoMetric, ...] = ()
    seconds: float = 0.0

    @property
    def returns(self) -> np.ndarray:
        return np.array([float(r.sum()) for r in self.rewards])

    @property
    def lengths(self) -> np.ndarray:
        return np.array([len(r) for r in self.rewards], np.int64)

    @property
    def steps(self) -> int:
        return int(self.lengths.sum())

    def action_distribution(self, n_actions: int) -> np.ndarray:
        acts = np.concatenate(self.actions) if self.actions else np.zeros(0, np.int64)
        return np.bincount(acts, minlength=n_actions) / max(acts.size, 1)


def _call(callbacks: Sequence[Any], name: str, *args) -> None:
    for cb in callbacks:
        fn = getattr(cb, name, None)
        if fn is not None:
            fn(*args)


def rollout(envs: Sequence[gym.Env], act: Actor, seeds: Sequence[int], callbacks: Sequence[Any] = (),
            declared: tuple[InfoMetric, ...] | None = None) -> Episodes:
    """Play one episode per seed on ``envs`` (lockstep over the live slots); see the module doc."""
    seeds = [int(s) for s in seeds]
    declared = declared_metrics(envs[0]) if declared is None else declared
    out = Episodes(seeds, declared=declared)
    n_ep = len(seeds)
    rewards: list[list[float]] = [[] for _ in range(n_ep)]
    actions: list[list[int]] = [[] for _ in range(n_ep)]
    finals: list[dict] = [{} for _ in range(n_ep)]
    per_ep: list[dict] = [{} for _ in range(n_ep)]
    agg = EpisodeMetrics(declared)
    obs: list[Any] = [None] * len(envs)
    infos: list[dict] = [{} for _ in envs]
    episode_of: dict[int, int] = {}
    next_ep = 0
    t0 = time.perf_counter()

    def start(slot: int) -> None:
        nonlocal next_ep
        e = next_ep
        next_ep += 1
        episode_of[slot] = e
        obs[slot], infos[slot] = envs[slot].reset(seed=seeds[e])
        _call(callbacks, "on_reset", slot, e, obs[slot], infos[slot])

    for slot in range(min(len(envs), n_ep)):
        start(slot)
    while episode_of:
        live = sorted(episode_of)
        batch = B.stack([obs[s] for s in live])
        for cb in callbacks:
            if hasattr(cb, "transform"):
                batch = cb.transform(live, batch)
        chosen = np.asarray(act(batch, live, [infos[s] for s in live])).reshape(len(live))
        for cb in callbacks:
            if hasattr(cb, "choose"):
                chosen = np.asarray(cb.choose(live, batch, chosen))
        for j, slot in enumerate(live):
            e, a = episode_of[slot], int(chosen[j])
            obs[slot], r, term, trunc, infos[slot] = envs[slot].step(a)
            rewards[e].append(float(r))
            actions[e].append(a)
            agg.step(slot, infos[slot])
            _call(callbacks, "on_step", slot, e, B.row(batch, j), a, float(r), infos[slot])
            if term or trunc:
                finals[e] = infos[slot]
                per_ep[e] = agg.end_episode(slot)
                _call(callbacks, "on_end", slot, e, infos[slot])
                del episode_of[slot]
                if next_ep < n_ep:
                    start(slot)
    out.seconds = time.perf_counter() - t0
    out.rewards = [np.array(r, np.float64) for r in rewards]
    out.actions = [np.array(a, np.int64) for a in actions]
    out.final_infos, out.metrics, out.summary = finals, per_ep, agg.summary()
    return out


__all__ = ["Actor", "Episodes", "epsilon_greedy", "rollout"]
