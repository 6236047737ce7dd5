"""``env.vectorization: envpool``: EnvPool's C++ batch of an Atari game as the run's training envs.

EnvPool (``pip install envpool``) steps many ALE games in C++ threads and does the Atari preprocessing
itself (frame skip with max-pooling, 84x84 grey, no-op starts, FIRE on reset, optional episodic life
and reward clipping); ``env.envpool_kwargs`` passes its settings, and ``replay.frame_stack`` its
``stack_num``. Its batch is a gymnasium VectorEnv with next-step autoreset (the step after an episode
end resets that env, ignores its action and is no transition), which the collector handles as it does
gymnasium's own.

Each step's infos carry the whole game's bookkeeping under the keys generic code reads
(core/metrics.py): ``game_reward`` (EnvPool's ``info["reward"]``, before clipping) and ``game_over``
(EnvPool's ``info["terminated"]``: the last life lost, or the episode cut at max_episode_steps), so
training logs count whole games in the game's own score even with episodic_life and reward_clip on.

EnvPool seeds its games when the pool is made, so the pool is made at the first ``reset(seed=...)``
(and again for another seed); the spaces come from EnvPool's spec before that.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.config import EnvConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import GAME_OVER_KEY, GAME_REWARD_KEY

# set by pixelpilot, not by env.envpool_kwargs
_OWNED = {"num_envs": "env.num_envs", "seed": "train.seed", "stack_num": "replay.frame_stack",
          "batch_size": "env.num_envs (EnvPool's synchronous mode only)", "env_type": "(gymnasium)"}


def _envpool():
    try:
        return importlib.import_module("envpool")
    except ImportError:
        raise PixelpilotError("env.vectorization=envpool needs the envpool package; pip install envpool (or "
                              "pip install 'pixelpilot[atari]'), or use env.vectorization=sync") from None


def envpool_task(env_id: str) -> str:
    """EnvPool's name for a gymnasium id (``ALE/Breakout-v5`` -> ``Breakout-v5``), or one line."""
    name = env_id.removeprefix("ALE/")
    known = _envpool().list_all_envs()
    if name not in known:
        atari = sorted(k for k in known if k.endswith("-v5"))[:6]
        raise PixelpilotError(f"env.vectorization=envpool: EnvPool has no {name!r} (from env.id={env_id!r}); give an "
                              f"id EnvPool has, e.g. ALE/{atari[0] if atari else 'Breakout-v5'}, or use "
                              "env.vectorization=sync")
    return name


class EnvPoolVectorEnv(gym.vector.VectorEnv):
    """EnvPool's batch as a gymnasium VectorEnv (next-step autoreset), whole-game infos added."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, task: str, num_envs: int, kwargs: dict[str, Any], stack: int = 1):
        self.task, self.num_envs, self.kwargs, self.stack = task, int(num_envs), dict(kwargs), int(stack)
        try:
            spec = _envpool().make_spec(task, num_envs=self.num_envs, stack_num=self.stack, **self.kwargs)
        except (TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise PixelpilotError(f"env.envpool_kwargs: EnvPool rejects {self.kwargs} for {task} ({exc}); fix "
                                  "env.envpool_kwargs") from None
        self.single_observation_space = spec.gymnasium_observation_space
        self.single_action_space = spec.gymnasium_action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.pool = None
        self.seed: int | None = None

    def _make(self, seed: int) -> None:
        if self.pool is not None:
            self.pool.close()
        self.pool = _envpool().make_gymnasium(self.task, num_envs=self.num_envs, seed=int(seed),
                                              stack_num=self.stack, **self.kwargs)
        self.seed = int(seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.pool is None or (seed is not None and seed != self.seed):
            self._make(0 if seed is None else seed)
        obs, info = self.pool.reset()
        return obs, self._game_info(info, np.zeros(self.num_envs, bool))

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.pool.step(np.asarray(actions))
        truncated = np.asarray(truncated, bool)
        return obs, reward, np.asarray(terminated, bool), truncated, self._game_info(info, truncated)

    @staticmethod
    def _game_info(info: dict, truncated: np.ndarray) -> dict:
        info = dict(info)
        info.pop("ram", None)   # 128 bytes per env per step nobody reads
        info[GAME_REWARD_KEY] = np.asarray(info["reward"], np.float64)
        info[GAME_OVER_KEY] = np.asarray(info["terminated"], bool) | truncated
        return info

    def close(self, **kwargs) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None


def make_envpool(cfg: EnvConfig, num_envs: int, evaluation: bool = False) -> EnvPoolVectorEnv:
    """The run's EnvPool batch (``evaluation`` makes no difference: evaluations play gymnasium envs)."""
    kwargs = dict(cfg.envpool_kwargs or {})
    owned = sorted(set(kwargs) & set(_OWNED))
    if owned:
        raise PixelpilotError(f"env.envpool_kwargs.{owned[0]} is set by {_OWNED[owned[0]]}; remove it from "
                              "env.envpool_kwargs")
    return EnvPoolVectorEnv(envpool_task(cfg.id), num_envs, kwargs, cfg.frame_stack)


__all__ = ["EnvPoolVectorEnv", "envpool_task", "make_envpool"]
