"""DQN's step in pieces: when to sync and train (``UpdateClock``), a training round, and the whole
step at once (``collect_and_learn``) for phases outside the run loop (dreams).

``UpdateClock`` says when a stream of collected steps syncs the target network (every
``target_update_interval`` env steps, SB3 semantics) and when it trains (every ``train_freq``
vector steps once ``learning_starts`` transitions are in and a batch fits in the replay);
``collect_and_learn`` acts, stores the transitions and runs the training round that is due, as
:func:`~pixelpilot.training.dqn.train_dqn` does in its loop.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from pixelpilot.agents.dqn import DQNLearner, ObsTransform, UpdateInfo
from pixelpilot.config import AgentConfig
from pixelpilot.replay.buffer import Batch, ReplayBuffer
from pixelpilot.training.augment import Augment
from pixelpilot.training.collector import Collector, StepResult
from pixelpilot.training.guide import Guide, apply_guide

ROUND_BYTES = 64 * 2**20  # observations sampled at once for one training round


def training_round(learner: DQNLearner, replay: ReplayBuffer, gradient_steps: int, batch_size: int,
                   beta: float, transform: ObsTransform | None = None,
                   augment: Augment | None = None) -> Iterator[UpdateInfo]:
    """``gradient_steps`` updates. With uniform replay the round's batches are drawn at once (i.i.d.
    draws either way) and the fixed target net is evaluated on all of them in one forward pass;
    prioritized replay samples each batch after the previous priorities were updated. ``augment``
    (optional) replaces each sampled batch before the update (training/augment.py)."""
    def draw(n: int) -> Batch:
        batch = replay.sample(n, beta=beta)
        return batch if augment is None else augment(batch)

    if learner.cfg.prioritized or gradient_steps == 1:
        for _ in range(gradient_steps):
            batch = draw(batch_size)
            info = learner.update(batch, transform=transform)
            replay.update_priorities(batch.indices, info.td_errors)
            yield info
        return
    probe = replay.sample(1)
    per_step = max(probe.nbytes, 1) * batch_size
    chunk = max(1, min(gradient_steps, ROUND_BYTES // per_step))
    done = 0
    while done < gradient_steps:
        n = min(chunk, gradient_steps - done)
        big = draw(batch_size * n)
        next_q = learner.target_values(big.next_obs)
        rows = len(big.actions) // n  # batch_size, or more where a mixed replay adds imagined rows to each batch
        for i in range(n):
            sl = slice(i * rows, (i + 1) * rows)
            yield learner.update(big.slice(sl), next_q_target=next_q[sl], transform=transform)
        done += n


@dataclass
class UpdateClock:
    agent: AgentConfig
    learning_starts: int
    target_syncs: int = 0

    def sync_due(self, env_steps: int) -> bool:
        syncs = env_steps // self.agent.target_update_interval
        if syncs > self.target_syncs:
            self.target_syncs = syncs
            return True
        return False

    def train_due(self, env_steps: int, vector_steps: int, stored: int) -> bool:
        return (env_steps >= self.learning_starts and stored >= self.agent.batch_size
                and vector_steps % self.agent.train_freq == 0)


@dataclass
class StepOutcome:
    step: StepResult
    updates: list[UpdateInfo] = field(default_factory=list)


@dataclass(frozen=True)
class Learning:
    """What a stream of collect-and-learn steps acts and learns with (one dream phase's worlds, say):
    the learner, the collector and the replay it fills, the clock of syncs and training rounds, the
    generator of random actions, and optionally a ``guide`` and an ``augment``ation of sampled batches."""

    learner: DQNLearner
    collector: Collector
    replay: ReplayBuffer
    clock: UpdateClock
    rng: np.random.Generator
    guide: Guide | None = None
    augment: Augment | None = None


@dataclass(frozen=True)
class StepAt:
    """Where one step stands: the env and vector steps counted before it, its epsilon, prioritized
    replay's ``beta``, the batch ``transform`` due, and ``explore_only`` (uniformly random actions)."""

    env_steps: int
    vector_steps: int
    epsilon: float
    beta: float = 1.0
    transform: ObsTransform | None = None
    explore_only: bool = False


def collect_and_learn(parts: Learning, at: StepAt) -> StepOutcome:
    """Act on the collector's observations (uniformly at random while ``at.explore_only``; each sub-env
    takes the guide's action instead with its scheduled probability), step, store, then sync the
    target and train as the clock says."""
    learner, rng = parts.learner, parts.rng
    if at.explore_only:
        actions = rng.integers(0, learner.n_actions, size=parts.collector.envs.num_envs)
    else:
        actions = learner.act(parts.collector.obs, at.epsilon, rng)
    actions, demo = apply_guide(parts.guide, actions, at.env_steps, rng)
    out = StepOutcome(parts.collector.step(actions, demo))
    env_steps, vector_steps = at.env_steps + out.step.n_real, at.vector_steps + 1
    if parts.clock.sync_due(env_steps):
        learner.update_target()
    if parts.clock.train_due(env_steps, vector_steps, len(parts.replay)):
        ac = learner.cfg
        out.updates = list(training_round(learner, parts.replay, ac.gradient_steps, ac.batch_size, at.beta,
                                          at.transform, parts.augment))
    return out


__all__ = ["ROUND_BYTES", "Learning", "StepAt", "StepOutcome", "UpdateClock", "collect_and_learn", "training_round"]
