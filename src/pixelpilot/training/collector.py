"""Collects true transitions from a vector env into replay, whatever its autoreset mode.

gymnasium 1.x vector envs reset finished sub-envs either on the *next* step (the default: the step
after an episode end returns the reset observation, ignores the action, and is no transition) or
on the *same* step (the reset observation is returned at once and the true final one is in
``info["final_obs"]``). Either way, replay gets the real final observation of every episode and
never a transition that spans two episodes.

Where the world has a shield (``metadata["pixelpilot.shield"]``, Driving-v0's AEB) the stored reward
is the env's plus the step's shield cost from ``info`` (the logged returns stay the env's), and with a
``shield:`` section (:class:`~pixelpilot.config.ShieldConfig`) an overridden step is stored with the
executed action from ``info`` (``store: executed``) or the agent's own (``store: agent``), flagged as
a demonstration for the margin loss where ``margin`` says so.

Logged episodes are whole games where the env's episodes are pieces of one (Atari's episodic life:
``info["game_over"]``) and in the game's own reward where it is clipped for training
(``info["game_reward"]``): the learner sees lives and clipped rewards, the logs do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from pixelpilot.core import batch as B

from pixelpilot.config import ShieldConfig
from pixelpilot.core.metrics import (
    GAME_OVER_KEY,
    GAME_REWARD_KEY,
    by_role,
    declared_metrics,
    declared_shield,
    task_reward_key,
)
from pixelpilot.envs import autoreset_mode
from pixelpilot.replay.buffer import ReplayBuffer


def with_final_obs(next_obs, infos: dict, done: np.ndarray):
    """same_step autoreset: next_obs with the reset observation of finished envs replaced by the
    true final one from ``info["final_obs"]``."""
    final, has = infos.get("final_obs"), infos.get("_final_obs", done)
    out = B.copy(next_obs)
    for i in np.flatnonzero(has):
        B.put(out, i, final[i])
    return out


@dataclass
class StepResult:
    n_real: int                                   # transitions stored this step
    finished_returns: list[float] = field(default_factory=list)
    finished_lengths: list[int] = field(default_factory=list)
    # the world's declared success flag at the end of each finished episode, where it declares one
    finished_success: list[bool | None] = field(default_factory=list)
    vector_steps: int = 1                         # vector steps taken (a device rollout takes many at once)
    # where several vector steps are handed over at once: the transitions of this result up to and
    # including each finished episode's last step (None: all ended on its one step)
    finished_real: list[int] | None = None
    interventions: int = 0                        # of the stored transitions, the ones the world's shield overrode


def _info_values(infos, key: str, default, n: int) -> np.ndarray:
    """A vector env's per-env values of info ``key``, ``default`` where an env did not report it."""
    if not isinstance(infos, dict) or key not in infos:
        return np.full(n, default)
    values = np.asarray(infos[key])
    has = np.asarray(infos.get(f"_{key}", np.ones(n, bool)), bool)
    return np.where(has, values, default)


@dataclass(frozen=True)
class Shielded:
    """What one vector step stores where a shield may have overridden the agent."""

    actions: np.ndarray
    rewards: np.ndarray
    demo: np.ndarray | None
    intervened: np.ndarray


class Collector:
    def __init__(self, envs: gym.vector.VectorEnv, replay: ReplayBuffer, shield: ShieldConfig | None = None):
        self.envs, self.replay = envs, replay
        self.shield, self.shield_info = shield, declared_shield(envs)
        self.mode = autoreset_mode(envs)
        n = envs.num_envs
        self.obs = None
        self.prev_done = np.zeros(n, dtype=bool)
        self.ep_return = np.zeros(n, dtype=np.float64)
        self.ep_length = np.zeros(n, dtype=np.int64)
        # the task's own reward where the world trains on a shaped one; its declared success flag
        self.reward_key = task_reward_key(envs)
        success = by_role(declared_metrics(envs), "success")
        self.success_key = success.key if success is not None else None

    def reset(self, seed: int | None = None):
        self.obs, _ = self.envs.reset(seed=seed)
        self.prev_done[:] = False
        self.ep_return[:] = 0.0
        self.ep_length[:] = 0
        return self.obs

    def step(self, actions: np.ndarray, demo: np.ndarray | None = None) -> StepResult:
        """Step with ``actions`` and store the transitions (``demo``: the envs whose action came from
        a guide)."""
        next_obs, rewards, terminated, truncated, infos = self.envs.step(actions)
        done = np.logical_or(terminated, truncated)
        kept = self.shielded(actions, rewards, infos, demo)
        flags = {} if kept.demo is None else {"demo": kept.demo}   # a PQN rollout stores no guide flags
        if self.mode == "next_step":
            real = ~self.prev_done  # the step after an episode end only resets that env
            self.replay.add(self.obs, kept.actions, kept.rewards, next_obs, terminated, truncated,
                            mask=None if real.all() else real, **flags)
            done = done & real
            self.prev_done = done
        else:
            real = np.ones(len(done), dtype=bool)
            stored = with_final_obs(next_obs, infos, done) if done.any() else next_obs
            self.replay.add(self.obs, kept.actions, kept.rewards, stored, terminated, truncated, **flags)
        self.obs = next_obs
        self.ep_return += np.where(real, self._logged_reward(rewards, infos), 0.0)
        self.ep_length += real
        result = StepResult(int(real.sum()), interventions=int((kept.intervened & real).sum()))
        game_over = infos.get(GAME_OVER_KEY) if isinstance(infos, dict) else None
        if game_over is not None:   # a lost life ends an episode, not the game the logs count
            done = done & (np.asarray(game_over, bool) | np.asarray(truncated, bool))
        if done.any():
            idx = np.flatnonzero(done)
            result.finished_returns = [float(x) for x in self.ep_return[idx]]
            result.finished_lengths = [int(x) for x in self.ep_length[idx]]
            flag = infos.get(self.success_key) if self.success_key and isinstance(infos, dict) else None
            result.finished_success = ([bool(flag[i]) for i in idx] if flag is not None and np.ndim(flag) == 1
                                       else [None] * idx.size)
            self.ep_return[idx] = 0.0
            self.ep_length[idx] = 0
        return result

    def shielded(self, actions, rewards, infos, demo: np.ndarray | None) -> Shielded:
        """The actions, rewards and demonstration flags to store for one vector step: as they are where
        the world has no shield; else the reward plus the shield's cost, and (``shield:``) an overridden
        step's action the executed one or the agent's, both as the env's info reports them."""
        keys, n = self.shield_info, len(rewards)
        if keys is None:
            return Shielded(actions, rewards, demo, np.zeros(n, bool))
        hit = _info_values(infos, keys.intervened, False, n).astype(bool)
        stored_rewards = np.asarray(rewards, np.float64) + _info_values(infos, keys.cost, 0.0, n).astype(np.float64)
        if self.shield is None:
            return Shielded(actions, stored_rewards.astype(np.asarray(rewards).dtype), demo, hit)
        key = keys.executed_action if self.shield.store == "executed" else keys.agent_action
        reported = _info_values(infos, key, -1, n)
        out = np.where(hit & (reported >= 0), reported, actions).astype(np.asarray(actions).dtype)
        if self.shield.margin:
            demo = hit if demo is None else np.asarray(demo, bool) | hit
        return Shielded(out, stored_rewards.astype(np.asarray(rewards).dtype), demo, hit)

    def _logged_reward(self, rewards: np.ndarray, infos) -> np.ndarray:
        """The reward episode returns are logged in: the game's own before clipping, or the task's own
        where the world shapes its training reward (the info key it declares); replay keeps the reward
        the agent learns from."""
        if not isinstance(infos, dict):
            return rewards
        if GAME_REWARD_KEY in infos:
            return np.asarray(infos[GAME_REWARD_KEY], np.float64)
        base = infos.get(self.reward_key) if self.reward_key else None
        return rewards if base is None else base
