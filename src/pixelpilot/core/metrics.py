"""Metrics a world declares: which of its info keys mean what, and how episodes aggregate them.

A world puts ``metadata["pixelpilot.metrics"] = (InfoMetric(...), ...)`` on its env (and its native
batch); generic code (evaluation, the attack grid, periodic evaluation, training logs) reads the
declaration with :func:`declared_metrics` and aggregates whatever is declared, knowing no world by
name. ``metadata["pixelpilot.task_reward"]`` names an info key with the task's own reward where the
env trains on a shaped one (episode returns are then logged in the task's reward).

Reductions (over one episode's infos after each step):

- ``any``: 1 if the key was true on any step (a goal reached, a collision); the metric is the
  share of episodes;
- ``final``: the value on the episode's last step (a distance error at the end), averaged;
- ``mean``: every step's value pooled over all episodes' steps (the share of in-zone images).

``role`` tells the attack grid's failure rule what the key means: ``failure`` (an episode that
sets it has failed, e.g. a collision) or ``success`` (an episode that never sets it has failed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

METRICS_KEY = "pixelpilot.metrics"
TASK_REWARD_KEY = "pixelpilot.task_reward"
# info keys of envs whose training "episodes" are pieces of one game (Atari's episodic-life wrappers,
# EnvPool's episodic_life: a lost life ends one): whether the step ended the whole game, and the game's own
# reward before clipping. Training logs count whole games in that reward (training/collector.py).
GAME_OVER_KEY = "game_over"
GAME_REWARD_KEY = "game_reward"
# env metadata: {name: "module:factory"} of scripted policies a training run may be guided by
# (pixelpilot.training.guide); factory(vector_env) -> (() -> actions of every sub-env)
GUIDES_KEY = "pixelpilot.guides"
# env metadata: True on a vector env whose steps take and return torch tensors on its ``.device``
# (a world's torch batch, ``env.vectorization: torch``); PQN steps it with its device rollout
DEVICE_BATCH_KEY = "pixelpilot.device_batch"
# env metadata: a ShieldInfo, where the world has a shield that can override the agent's action (Driving-v0's AEB)
SHIELD_KEY = "pixelpilot.shield"


@dataclass(frozen=True)
class InfoMetric:
    key: str                                    # the info key the env reports on every step
    name: str                                   # the metric's name in metrics.json
    reduce: Literal["any", "final", "mean"] = "any"
    role: Literal["success", "failure"] | None = None
    higher_is_better: bool = True


@dataclass(frozen=True)
class ShieldInfo:
    """The info keys a world with a shield reports on every step: whether the shield overrode the
    agent (``intervened``), the agent's own action, the action executed, and the cost of the override
    (a reward <= 0 the world leaves out of its reward: a learner adds it to what it stores, so no
    evaluation figure ever includes it; training/collector.py). ``switch`` names the env kwarg that turns
    the shield on."""

    intervened: str
    agent_action: str
    executed_action: str
    cost: str
    switch: str


def env_metadata(env: Any, key: str = METRICS_KEY) -> dict:
    """The env's metadata, or its unwrapped env's where the wrapper's lacks ``key``."""
    meta = getattr(env, "metadata", None)
    if not meta or key not in meta:
        unwrapped = getattr(env, "unwrapped", None)
        meta = getattr(unwrapped, "metadata", meta) if unwrapped is not None else meta
    return meta or {}


def declared_metrics(env: Any) -> tuple[InfoMetric, ...]:
    """The metrics an env (single, wrapped or vector) declares; () for foreign envs."""
    found = env_metadata(env).get(METRICS_KEY, ())
    return tuple(m for m in found if isinstance(m, InfoMetric))


def higher_is_better(name: str, metrics: tuple[InfoMetric, ...]) -> bool:
    """Whether a larger value of the evaluation figure ``name`` is the better one: ``mean_return`` or a
    declared metric (its own rule). Raises ValueError naming the figures there are for any other name."""
    if name == "mean_return":
        return True
    for m in metrics:
        if m.name == name:
            return m.higher_is_better
    names = ", ".join(["mean_return", *(m.name for m in metrics)])
    raise ValueError(f"{name!r} is not one of this world's evaluation figures; pick one of: {names}")


def is_device_batch(env: Any) -> bool:
    return bool(env_metadata(env, DEVICE_BATCH_KEY).get(DEVICE_BATCH_KEY, False))


def declared_shield(env: Any) -> ShieldInfo | None:
    found = env_metadata(env, SHIELD_KEY).get(SHIELD_KEY)
    return found if isinstance(found, ShieldInfo) else None


def task_reward_key(env: Any) -> str | None:
    key = env_metadata(env).get(TASK_REWARD_KEY)
    return key if isinstance(key, str) else None


def by_role(metrics: tuple[InfoMetric, ...], role: str) -> InfoMetric | None:
    return next((m for m in metrics if m.role == role), None)


class EpisodeMetrics:
    """Accumulates the declared metrics of many episodes, one step's info at a time."""

    def __init__(self, metrics: tuple[InfoMetric, ...]):
        self.metrics = metrics
        self.per_episode: dict[str, list[float]] = {m.name: [] for m in metrics if m.reduce != "mean"}
        self.steps: dict[str, list[float]] = {m.name: [] for m in metrics if m.reduce == "mean"}
        self._any: dict[int, dict[str, bool]] = {}
        self._last: dict[int, dict[str, float]] = {}

    def step(self, slot: int, info: dict) -> None:
        anys = self._any.setdefault(slot, {})
        last = self._last.setdefault(slot, {})
        for m in self.metrics:
            if m.key not in info:
                continue
            v = info[m.key]
            if m.reduce == "any":
                anys[m.name] = anys.get(m.name, False) or bool(v)
            elif m.reduce == "final":
                last[m.name] = float(v)
            else:
                self.steps[m.name].append(float(v))

    def end_episode(self, slot: int) -> dict[str, float]:
        """Closes the episode in ``slot``; returns its per-episode values."""
        anys, last = self._any.pop(slot, {}), self._last.pop(slot, {})
        out: dict[str, float] = {}
        for m in self.metrics:
            if m.reduce == "any":
                out[m.name] = float(anys.get(m.name, False))
            elif m.reduce == "final" and m.name in last:
                out[m.name] = last[m.name]
            else:
                continue
            self.per_episode[m.name].append(out[m.name])
        return out

    def summary(self) -> dict[str, float]:
        out = {name: float(np.mean(v)) for name, v in self.per_episode.items() if v}
        out.update({name: float(np.mean(v)) for name, v in self.steps.items() if v})
        return out
