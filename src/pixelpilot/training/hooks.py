"""Plug-ins of the training loop, handed to :func:`pixelpilot.training.loop.train` by a task.

Training knows no attack, defense, dream or world by name; what those layers add comes in here:

- ``wrap_env(envs) -> envs``: wraps the *training* vector env (e.g. attack augmentation); periodic
  and final evaluations build their own, unwrapped envs.
- ``batch_transform``: an :data:`pixelpilot.agents.dqn.ObsTransform` applied to sampled batches
  before each update once ``batch_transform_start`` env steps have run (e.g. PGD examples).
- ``sleep``: a phase scheduler (e.g. the dream schedule) with ``due(env_steps) -> bool``,
  ``run(learner, replay, env_steps, epsilon) -> dict`` (a progress row), ``fields() -> dict``
  (added to progress and evaluation rows), ``state_dict()`` and ``load_state_dict(d)`` (saved with
  every checkpoint).
- ``replay_view(replay) -> sampler``: what DQN's updates sample from, given the real replay (an object
  with ``sample(n, beta)``, ``update_priorities`` and ``len``: e.g. real transitions mixed with
  imagined ones); the real replay's counts and contents stay the loop's.
- ``on_row(kind, row)``: called with every progress row (``kind`` "progress") and periodic
  evaluation row ("eval") as it is logged, e.g. to report it to a sweep's scheduler (Ray Tune).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym

from pixelpilot.agents.dqn import ObsTransform


class SleepHook(Protocol):
    def due(self, env_steps: int) -> bool: ...
    def run(self, learner: Any, replay: Any, env_steps: int, epsilon: float) -> dict: ...
    def fields(self) -> dict: ...
    def state_dict(self) -> dict: ...
    def load_state_dict(self, state: dict) -> None: ...


@dataclass
class TrainHooks:
    wrap_env: Callable[[gym.vector.VectorEnv], gym.vector.VectorEnv] | None = None
    batch_transform: ObsTransform | None = None
    batch_transform_start: int = 0
    sleep: SleepHook | None = None
    replay_view: Callable[[Any], Any] | None = None
    on_row: Callable[[str, dict], None] | None = None
    # the registered config sections (pixelpilot.config.SECTIONS) these hooks carry out, e.g. "defense"
    sections: frozenset[str] = frozenset()

    def transform_at(self, env_steps: int) -> ObsTransform | None:
        if self.batch_transform is None or env_steps < self.batch_transform_start:
            return None
        return self.batch_transform


NO_HOOKS = TrainHooks()
