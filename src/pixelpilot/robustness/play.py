"""Lockstep play under attack: the rollout engine with the attack's callbacks.

An attacked env reports ``info["attack_active"]``; deferred adversarial attacks (FGSM/PGD/transfer)
perturb the batch of the envs under attack in one gradient pass (:class:`Attacker`); a guard (the
replay/freeze detector) watches every reading and may replace actions (:class:`Guard`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core import batch as B
from pixelpilot.evaluation.rollout import Episodes, epsilon_greedy, rollout
from pixelpilot.robustness.tamper_detector import GuardedPolicy


@dataclass
class EpisodeLog:
    """Per-episode traces of one lockstep play: the engine's episodes plus the attack's traces."""

    episodes: Episodes
    active: list[np.ndarray] = field(default_factory=list)   # attack on, per agent step
    flagged: list[np.ndarray] = field(default_factory=list)  # detector fired, per agent step
    frames: list[Any] = field(default_factory=list)          # a few readings (saliency, detector fit)
    readings: list[list[Any]] = field(default_factory=list)  # every reading (record_readings=True)

    @property
    def rewards(self) -> list[np.ndarray]:
        return self.episodes.rewards

    @property
    def actions(self) -> list[np.ndarray]:
        return self.episodes.actions

    @property
    def returns(self) -> np.ndarray:
        return self.episodes.returns

    @property
    def seconds(self) -> float:
        return self.episodes.seconds


class _Traces:
    """Records, per episode, whether the attack was on and whether the guard fired at each step."""

    def __init__(self, n_episodes: int, keep_frames: int, record_readings: bool):
        self.active_now: dict[int, bool] = {}
        self.episode_of: dict[int, int] = {}
        self.active = [[] for _ in range(n_episodes)]
        self.flagged = [[] for _ in range(n_episodes)]
        self.readings: list[list[Any]] = [[] for _ in range(n_episodes)]
        self.frames: list[Any] = []
        self.keep_frames, self.record = keep_frames, record_readings
        self.flags_now: dict[int, bool] = {}

    def on_reset(self, slot: int, episode: int, obs: Any, info: dict) -> None:
        self.episode_of[slot] = episode
        self.active_now[slot] = bool(info.get("attack_active", False))

    def on_step(self, slot: int, episode: int, seen: Any, action: int, reward: float, info: dict) -> None:
        self.active[episode].append(self.active_now[slot])
        self.flagged[episode].append(self.flags_now.get(slot, False))
        if self.record:
            self.readings[episode].append(seen)
        if len(self.frames) < self.keep_frames:
            self.frames.append(seen)
        self.active_now[slot] = bool(info.get("attack_active", False))


class Attacker:
    """Perturbs the readings of the slots whose attack is on (deferred adversarial attacks)."""

    def __init__(self, attack, traces: _Traces):
        self.attack, self.traces = attack, traces

    def transform(self, slots: list[int], batch: Any) -> Any:
        rows = [j for j, s in enumerate(slots) if self.traces.active_now[s]]
        if rows:
            B.put(batch, rows, self.attack(B.take(batch, rows)))
        return batch


class Guard:
    """Feeds the detector every reading the agent sees; with ``fallback`` its alarms replace the action."""

    def __init__(self, guard: GuardedPolicy, traces: _Traces, fallback: bool):
        self.guard, self.traces, self.fallback = guard, traces, fallback

    def on_reset(self, slot: int, episode: int, obs: Any, info: dict) -> None:
        self.guard.reset(slot)

    def choose(self, slots: list[int], batch: Any, actions: np.ndarray) -> np.ndarray:
        flags = self.guard.flags(slots, [B.row(batch, j) for j in range(len(slots))])
        if self.fallback:
            actions = self.guard.apply(slots, actions, flags)
        self.guard.sent(slots, actions)
        self.traces.flags_now = {s: bool(f) for s, f in zip(slots, flags)}
        return actions


@dataclass(frozen=True)
class Recording:
    """What ``play`` keeps besides the episodes: the first ``frames`` observations of each episode, and
    every sensor reading (``readings``, for calibrating a detector)."""

    frames: int = 0
    readings: bool = False


def play(envs: list[gym.Env], policy, seeds: list[int], epsilon: float = 0.0, attacker=None,
         guard: GuardedPolicy | None = None, fallback: bool = False,
         record: Recording = Recording()) -> EpisodeLog:
    """Play one episode per env in lockstep (env i reset with ``seeds[i]``)."""
    keep_frames, record_readings = record.frames, record.readings
    traces = _Traces(len(seeds), keep_frames, record_readings)
    callbacks: list[Any] = [traces]
    if attacker is not None:
        callbacks.insert(0, Attacker(attacker, traces))
    if guard is not None:
        callbacks.append(Guard(guard, traces, fallback))
    ep = rollout(envs, epsilon_greedy(policy, epsilon, np.random.default_rng(seeds[0] if seeds else 0)), seeds,
                 callbacks)
    return EpisodeLog(ep, [np.array(a, bool) for a in traces.active], [np.array(f, bool) for f in traces.flagged],
                      traces.frames, traces.readings if record_readings else [])


__all__ = ["EpisodeLog", "Recording", "play"]
