"""What a world model reads from the real replay: the transitions at slots, with the k frames that end at
each (the world model's context), and the runs of consecutive transitions that k-step errors need.

The replay stores each frame once per slot (replay/buffer.py); a stacked observation (K, C, H, W) is
K slots, so the world model works on single frames (C, H, W) whatever the agent's ``frame_stack``.
A context window that reaches back past its episode's first frame repeats that first frame (as a
frame stack padded with its reset frame does). One slot in ``HOLD_OUT`` (by flat slot index) is never
trained on: the held-out transitions that the model's errors are measured on.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.dreams.world_model import ModelBatch
from pixelpilot.replay.buffer import ReplayBuffer

HOLD_OUT = 10  # every 10th slot is held out of the world model's training


def frame_shape(space: gym.Space, frame_stack: int) -> tuple[int, int, int]:
    """One frame's (C, H, W) of a uint8 image observation, or one line saying why dreams cannot draw it."""
    if isinstance(space, gym.spaces.Dict):
        raise PixelpilotError("dream: the world model draws one uint8 image observation; this env's is a Dict "
                              f"({', '.join(space.spaces)}): a joint model over its keys is not built; remove dream:")
    shape = tuple(space.shape or ())
    if frame_stack > 1:
        shape = shape[1:]
    if not isinstance(space, gym.spaces.Box) or space.dtype != np.uint8 or len(shape) != 3:
        raise PixelpilotError(f"dream: the world model draws uint8 (C, H, W) images; this env's observation is "
                              f"{space}: use an image observation (e.g. a render wrapper) or remove dream:")
    return shape  # type: ignore[return-value]


def _frames(replay: ReplayBuffer, e: np.ndarray, s: np.ndarray) -> np.ndarray:
    return replay.frames[next(iter(replay.frames))][e, s % replay.L]


def context_slots(replay: ReplayBuffer, e: np.ndarray, s: np.ndarray, k: int) -> np.ndarray:
    """[B, k] slots of the k frames ending at slot ``s`` (oldest first), clamped at the episode's first
    frame: a slot before ``s`` belongs to the episode while it holds a transition that did not end it."""
    slots = np.repeat(s[:, None], k, axis=1)
    cur = s.copy()
    for j in range(k - 2, -1, -1):
        prev = (cur - 1) % replay.L
        inside = replay.valid[e, prev] & ~replay.ended[e, prev]
        cur = np.where(inside, prev, cur)
        slots[:, j] = cur
    return slots


def model_batch(replay: ReplayBuffer, flat: np.ndarray, k: int) -> ModelBatch:
    """The world model's view of the transitions at flat slot indices ``flat`` (all valid)."""
    e, s = np.divmod(np.asarray(flat, dtype=np.int64), replay.L)
    ctx = _frames(replay, e[:, None], context_slots(replay, e, s, k))
    return ModelBatch(ctx, replay.actions[e, s].astype(np.int64), replay.rewards[e, s].astype(np.float32),
                      replay.terminated[e, s].copy(), _frames(replay, e, s + 1))


def split_slots(replay: ReplayBuffer) -> tuple[np.ndarray, np.ndarray]:
    """The flat indices of the valid transitions: (trained on, held out)."""
    flat = replay.valid_indices()
    held = flat % HOLD_OUT == 0
    return flat[~held], flat[held]


def runs_from(replay: ReplayBuffer, flat: np.ndarray, steps: int) -> np.ndarray:
    """Of ``flat``, the transitions followed by ``steps - 1`` more of the same episode (``steps``
    consecutive real transitions, none but the last may end it)."""
    e, s = np.divmod(np.asarray(flat, dtype=np.int64), replay.L)
    ok = np.ones(len(flat), dtype=bool)
    for j in range(steps):
        sj = (s + j) % replay.L
        ok &= replay.valid[e, sj]
        if j < steps - 1:
            ok &= ~replay.ended[e, sj]
    return flat[ok]


__all__ = ["HOLD_OUT", "context_slots", "frame_shape", "model_batch", "runs_from", "split_slots"]
