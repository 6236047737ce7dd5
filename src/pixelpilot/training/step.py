"""One step of collect-and-learn, shared by the training loop and any extra phase (e.g. dreams).

``UpdateClock`` says when a stream of collected steps syncs the target network (every
``target_update_interval`` env steps, SB3 semantics) and when it trains (every ``train_freq``
vector steps once ``learning_starts`` transitions are in and a batch fits in the replay);
``collect_and_learn`` acts, stores the transitions and runs the training round that is due.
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
from pixelpilot.training.guide import Guide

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
        for i in range(n):
            sl = slice(i * batch_size, (i + 1) * batch_size)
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
    guided: int = 0          # sub-envs that took the guide's action this step


def collect_and_learn(learner: DQNLearner, collector: Collector, replay: ReplayBuffer, clock: UpdateClock,
                      env_steps: int, vector_steps: int, epsilon: float, rng: np.random.Generator,
                      beta: float = 1.0, transform: ObsTransform | None = None,
                      explore_only: bool = False, guide: Guide | None = None,
                      augment: Augment | None = None) -> StepOutcome:
    """Act on ``collector.obs`` (uniformly at random while ``explore_only``; each sub-env takes the
    ``guide``'s action instead with its scheduled probability), step, store, then sync the target and
    train as ``clock`` says. ``env_steps``/``vector_steps`` count before this step."""
    if explore_only:
        actions = rng.integers(0, learner.n_actions, size=collector.envs.num_envs)
    else:
        actions = learner.act(collector.obs, epsilon, rng)
    demo = None
    if guide is not None:
        actions, demo = guide.apply(actions, env_steps, rng)
    out = StepOutcome(collector.step(actions, demo), guided=0 if demo is None else int(demo.sum()))
    env_steps += out.step.n_real
    vector_steps += 1
    if clock.sync_due(env_steps):
        learner.update_target()
    if clock.train_due(env_steps, vector_steps, len(replay)):
        ac = learner.cfg
        out.updates = list(training_round(learner, replay, ac.gradient_steps, ac.batch_size, beta, transform,
                                          augment))
    return out


__all__ = ["ROUND_BYTES", "StepOutcome", "UpdateClock", "collect_and_learn", "training_round"]
