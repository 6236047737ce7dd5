"""PQN's rollout on a device batch (``env.vectorization: torch``): transitions kept as tensors where
the envs live, episodes counted there, nothing copied to the host until the rollout is full.

The batch resets with gymnasium's next-step autoreset, so step ``t``'s next observation is simply the
observation of step ``t + 1`` (an episode's true final frame; the reset frame comes one step later,
on a step that is no transition and is masked out, as :class:`~pixelpilot.training.collector.Collector`
masks it). Observations are stored once, ``[T + 1, N, ...]``: half of what a host rollout keeps
(observation and next observation). :meth:`DeviceRollout.finished` copies to the host once per rollout and
hands the finished episodes to the run loop in step order, each with the count of real transitions
up to its end (its log row's step).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.core.metrics import by_role, declared_metrics, task_reward_key
from pixelpilot.training.collector import StepResult


class DeviceRollout:
    """Up to ``num_steps`` vector steps of a device batch, as tensors on its device."""

    def __init__(self, envs, num_steps: int):
        space = envs.single_observation_space
        if not isinstance(space, gym.spaces.Box):
            raise TypeError("a device rollout keeps Box observations")
        self.envs, self.num_steps = envs, int(num_steps)
        dev, n, T = envs.device, envs.num_envs, self.num_steps
        self.device, self.num_envs = dev, n
        dtype = torch.from_numpy(np.zeros(0, space.dtype)).dtype
        self.obs = torch.zeros((T + 1, n, *space.shape), dtype=dtype, device=dev)
        self.actions = torch.zeros((T, n), dtype=torch.long, device=dev)
        self.rewards = torch.zeros((T, n), dtype=torch.float32, device=dev)
        self.terminated = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.truncated = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.valid = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.demo = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.has_demo = False
        # episodes that ended at step t (real ones) with their task return, length and success flag
        self.ended = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.ended_return = torch.zeros((T, n), dtype=torch.float64, device=dev)
        self.ended_length = torch.zeros((T, n), dtype=torch.long, device=dev)
        self.ended_success = torch.zeros((T, n), dtype=torch.bool, device=dev)
        self.prev_done = torch.zeros(n, dtype=torch.bool, device=dev)
        self.ep_return = torch.zeros(n, dtype=torch.float64, device=dev)
        self.ep_length = torch.zeros(n, dtype=torch.long, device=dev)
        self.reward_key = task_reward_key(envs)
        success = by_role(declared_metrics(envs), "success")
        self.success_key = success.key if success is not None else None
        self.current: torch.Tensor | None = None   # the observation the next step acts on
        self.host_valid = self.host_terminated = np.zeros((0, n), bool)   # set by finished()
        self.length = 0

    def reset(self, seed: int | None = None) -> torch.Tensor:
        self.current, _ = self.envs.reset(seed=seed)
        self.prev_done.zero_()
        self.ep_return.zero_()
        self.ep_length.zero_()
        self.clear()
        return self.current

    def clear(self) -> None:
        """Drop the transitions (the episodes under way go on)."""
        self.length, self.has_demo = 0, False

    def __len__(self) -> int:
        return self.length

    def step(self, actions: torch.Tensor, demo: torch.Tensor | None = None) -> None:
        """Step the batch with ``actions`` [N] (on its device) and store the transitions."""
        t = self.length
        if t >= self.num_steps:
            raise RuntimeError("the rollout is full; learn from it and clear() it first")
        if t == 0:
            self.obs[0].copy_(self.current)
        next_obs, rewards, terminated, truncated, infos = self.envs.step(actions)
        real = ~self.prev_done   # the step after an episode end only resets that env
        self.obs[t + 1].copy_(next_obs)
        self.actions[t].copy_(actions)
        self.rewards[t].copy_(rewards)
        self.terminated[t].copy_(terminated)
        self.truncated[t].copy_(truncated)
        self.valid[t].copy_(real)
        if demo is not None:
            self.demo[t].copy_(demo)
            self.has_demo = True
        else:
            self.demo[t].zero_()
        done = (terminated | truncated) & real
        task = infos.get(self.reward_key, rewards) if self.reward_key else rewards
        self.ep_return += torch.where(real, task.to(torch.float64), torch.zeros_like(self.ep_return))
        self.ep_length += real.long()
        self.ended[t] = done
        self.ended_return[t] = self.ep_return
        self.ended_length[t] = self.ep_length
        if self.success_key is not None and self.success_key in infos:
            self.ended_success[t] = infos[self.success_key]
        self.ep_return.masked_fill_(done, 0.0)
        self.ep_length.masked_fill_(done, 0)
        self.prev_done = done
        self.current = next_obs
        self.length = t + 1

    def finished(self) -> StepResult:
        """The rollout's real transitions and finished episodes, from one copy to the host (which also
        leaves the real rows' and terminations' masks in :attr:`host_valid` / :attr:`host_terminated`,
        [T, N] numpy, for the minibatches drawn there)."""
        T = self.length
        parts = (self.ended, self.ended_return, self.ended_length, self.ended_success, self.valid, self.terminated)
        ended, returns, lengths, success, valid, terminated = torch.stack(
            [x[:T].to(torch.float64) for x in parts]).cpu().numpy()
        self.host_valid, self.host_terminated = valid.astype(bool), terminated.astype(bool)
        t_idx, e_idx = np.nonzero(ended)                         # (t, env), in step order
        upto = np.cumsum(self.host_valid.sum(axis=1))            # real transitions up to each step
        flags = ([bool(x) for x in success[t_idx, e_idx]] if self.success_key is not None
                 else [None] * t_idx.size)
        return StepResult(int(upto[-1]) if T else 0, [float(x) for x in returns[t_idx, e_idx]],
                          [int(x) for x in lengths[t_idx, e_idx]], flags, vector_steps=T,
                          finished_real=[int(x) for x in upto[t_idx]])


__all__ = ["DeviceRollout"]
