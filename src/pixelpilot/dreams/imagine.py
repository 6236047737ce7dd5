"""Learning in imagination: rollouts of the learner's own epsilon-greedy policy inside a world model,
started from real states, stored in a replay of their own; and the mix of real and imagined
transitions that each DQN update samples.

An imagined rollout starts from a real transition's state (its stacked observation and the world
model's k context frames), then for ``horizon`` steps: act epsilon-greedily, predict the next frame,
reward and termination, store the transition. A rollout that the model ends (predicted termination)
stops there; the others end truncated at the horizon (so their last transition bootstraps). With a
world's ``rules`` (dreams/rules.py) the reward and the end are the world's, and a rollout whose
dreamed frame leaves the state the rules reach ends there, truncated. The imagined replay has one stream per rollout; nothing imagined is ever stored in the real replay.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pixelpilot.core import batch as B
from pixelpilot.dreams.frames import context_slots
from pixelpilot.dreams.rules import Rules
from pixelpilot.dreams.world_model import WorldModel
from pixelpilot.replay.buffer import Batch, ReplayBuffer

Act = Callable[[np.ndarray], np.ndarray]  # stacked observations [B, ...] -> actions [B]


@dataclass(frozen=True)
class Starts:
    """Where imagined rollouts start: the agent's observations [B, (K,) C, H, W], the world model's
    context [B, k, C, H, W], and the flat replay slots they came from."""

    obs: np.ndarray
    context: np.ndarray
    slots: np.ndarray


def starts_from(replay: ReplayBuffer, n: int, k: int) -> Starts:
    """``n`` real states drawn uniformly from the replay's transitions."""
    flat = replay.sample(n).indices
    e, s = np.divmod(flat, replay.L)
    frames = replay.frames[next(iter(replay.frames))]
    return Starts(replay.batch_at(flat).obs, frames[e[:, None], context_slots(replay, e, s, k)], flat)


def push(stack: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """A frame stack [B, K, ...] with its oldest frame dropped and ``frame`` [B, ...] added."""
    return np.concatenate([stack[:, 1:], frame[:, None]], axis=1)


def imagine(model: WorldModel, act: Act, start: Starts, horizon: int, dreams: ReplayBuffer,
            rules: Rules | None = None) -> int:
    """Roll ``start`` forward ``horizon`` steps under ``act`` in ``model`` into ``dreams`` (one stream
    per rollout; ``dreams.num_envs == len(start.slots)``); the imagined transitions stored. ``rules``:
    the world's reward and ends in place of the model's heads, and where the dreamed frame is wrong
    the rollout's end (truncated)."""
    stacked = start.obs.ndim == 5
    obs, context = start.obs, start.context
    alive = np.ones(len(start.slots), dtype=bool)
    stored = 0
    for t in range(horizon):
        actions = act(obs)
        pred = model.predict(context, actions)
        next_obs = push(obs, pred.next_frame) if stacked else pred.next_frame
        rewards, ended, valid = pred.rewards, pred.terminated, np.ones(len(actions), dtype=bool)
        if rules is not None:   # the world's outcomes of the moves still alive
            rewards, ended = np.zeros_like(pred.rewards), np.zeros_like(pred.terminated)
            live = np.flatnonzero(alive)
            rewards[live], ended[live], valid[live] = rules(context[live, -1], actions[live], pred.next_frame[live])
        term = ended & alive
        trunc = alive & ~term & ((t == horizon - 1) | ~valid)
        dreams.add(obs, actions, rewards, next_obs, term, trunc, mask=alive)
        stored += int(alive.sum())
        alive &= ~term & ~trunc
        if not alive.any():
            break
        obs, context = next_obs, push(context, pred.next_frame)
    return stored


class MixedReplay:
    """What a DQN update samples from while it dreams: each draw of ``n`` real transitions gets
    ``round(dream_ratio * n)`` imagined ones added (none until the imagined replay holds that many),
    so the real part of every batch is what a real-only run would draw. A draw of several batches at
    once (``n`` a multiple of ``batch_size``: a training round's) interleaves them batch by batch, so
    each slice of ``len // n * batch_size`` rows holds its batch's real and imagined rows. Counts
    (``len``) are the real replay's."""

    def __init__(self, real: ReplayBuffer, dreams: Callable[[], ReplayBuffer | None], dream_ratio: float,
                 batch_size: int):
        self.real, self.dreams, self.dream_ratio, self.batch_size = real, dreams, dream_ratio, batch_size
        self.imagined_sampled = 0

    def __len__(self) -> int:
        return len(self.real)

    def sample(self, n: int, beta: float = 1.0) -> Batch:
        batch = self.real.sample(n, beta=beta)
        whole = n % self.batch_size == 0
        chunks = n // self.batch_size if whole else 1
        m = chunks * int(round(self.dream_ratio * self.batch_size)) if whole else int(round(self.dream_ratio * n))
        dreams = self.dreams()
        if dreams is None or m == 0 or len(dreams) < m:
            return batch
        self.imagined_sampled += m
        both = concat_batches(batch, dreams.sample(m))
        return both if chunks == 1 else take_rows(both, interleaved(n, m, chunks))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Uniform replay only (dream: refuses agent.prioritized): nothing to update."""


def interleaved(n: int, m: int, chunks: int) -> np.ndarray:
    """Row order that puts real rows [0, n) and imagined rows [n, n + m) in ``chunks`` equal batches."""
    real, dream = np.arange(n).reshape(chunks, -1), n + np.arange(m).reshape(chunks, -1)
    return np.concatenate([real, dream], axis=1).ravel()


def take_rows(b: Batch, rows: np.ndarray) -> Batch:
    return Batch(B.take(b.obs, rows), b.actions[rows], b.rewards[rows], b.discounts[rows], B.take(b.next_obs, rows),
                 b.weights[rows], b.indices[rows], None if b.demo is None else b.demo[rows])


def concat_batches(a: Batch, b: Batch) -> Batch:
    """``a``'s rows then ``b``'s; ``b``'s slot indices are -1 (they index no real slot)."""
    demo = None if a.demo is None else np.concatenate([a.demo, np.zeros(len(b.actions), dtype=bool)])
    return Batch(B.concat([a.obs, b.obs]), np.concatenate([a.actions, b.actions]),
                 np.concatenate([a.rewards, b.rewards]), np.concatenate([a.discounts, b.discounts]),
                 B.concat([a.next_obs, b.next_obs]), np.concatenate([a.weights, b.weights]),
                 np.concatenate([a.indices, np.full(len(b.actions), -1, dtype=np.int64)]), demo)


__all__ = ["Act", "MixedReplay", "Starts", "concat_batches", "imagine", "interleaved", "push", "starts_from",
           "take_rows"]
