"""The navigation world as torch tensors: many envs stepped on one device (CPU or CUDA).

Same settings, seeding, dynamics, rewards and frames as ``NavigationVectorEnv`` (tested pixel for
pixel on CPU). Layouts are generated on the host at resets (as in the numpy batch) and uploaded;
everything per step (moves, collisions, goals, frames) runs on the device, so a CUDA batch of
thousands of envs costs a few kernel launches per step. Returns tensors; next-step autoreset.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium.utils import seeding

from pixelpilot.worlds.navigation.env import _Settings
from pixelpilot.worlds.navigation.layout import AGENT_RGB, background_chw


class TorchNavigationBatch:
    def __init__(self, num_envs: int = 1, device: str | torch.device = "cpu", **kwargs):
        self.s = _Settings(**kwargs)
        if self.s.shaping:
            raise ValueError("TorchNavigationBatch has no reward shaping; use shaping=0 (or NavigationVectorEnv)")
        spec = self.s.spec
        self.num_envs = n = int(num_envs)
        self.device = torch.device(device)
        self.observation_space, self.action_space = self.s.spaces()
        g, hw = spec.grid, spec.size * spec.size
        dev = self.device
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self._bg = torch.zeros((n, 3, hw), dtype=torch.uint8, device=dev)
        self._blocked = torch.zeros((n, g, g), dtype=torch.bool, device=dev)
        self._goal = torch.zeros((n, 2), dtype=torch.long, device=dev)
        self._pos = torch.zeros((n, 2), dtype=torch.long, device=dev)
        self._t = torch.zeros(n, dtype=torch.long, device=dev)
        self._needs_reset = torch.ones(n, dtype=torch.bool, device=dev)
        self._marker = torch.as_tensor(spec.marker_pixels(), device=dev)            # [G*G, P]
        self._agent_rgb = torch.tensor(AGENT_RGB, dtype=torch.uint8, device=dev).view(1, 3, 1)
        self._moves = torch.as_tensor(self.s.moves, device=dev)
        self._rows = torch.arange(n, device=dev)

    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        spec = self.s.spec
        layouts = [self.s.next_layout(self._rngs[i]) for i in idx]
        t = torch.as_tensor(idx, device=self.device)
        self._bg[t] = torch.as_tensor(np.stack([background_chw(lay, spec).reshape(3, -1) for lay in layouts]),
                                      device=self.device)
        self._blocked[t] = torch.as_tensor(np.stack([lay.blocked for lay in layouts]), device=self.device)
        self._goal[t] = torch.as_tensor(np.array([lay.goal for lay in layouts]), device=self.device)
        self._pos[t] = torch.as_tensor(np.array([lay.start for lay in layouts]), device=self.device)
        self._t[t] = 0
        self._needs_reset[t] = False

    def _render(self) -> torch.Tensor:
        g, size = self.s.spec.grid, self.s.spec.size
        obs = self._bg.clone()
        pix = self._marker[self._pos[:, 0] * g + self._pos[:, 1]]             # [N, P]
        obs.scatter_(2, pix[:, None, :].expand(-1, 3, -1), self._agent_rgb.expand(self.num_envs, 3, pix.shape[1]))
        return obs.view(self.num_envs, 3, size, size)

    def reset(self, seed: int | list[int] | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self._reset_envs(np.arange(self.num_envs))
        return self._render()

    def step(self, actions: torch.Tensor):
        """actions [N] -> (obs [N,3,H,W] uint8, reward [N] float32, terminated, truncated, info)."""
        a = torch.as_tensor(actions, device=self.device).long().view(self.num_envs)
        g = self.s.spec.grid
        restart = self._needs_reset.nonzero().flatten().cpu().numpy() if bool(self._needs_reset.any()) else np.zeros(0, int)
        live = ~self._needs_reset
        new = self._pos + self._moves[a]
        off = ((new < 0) | (new >= g)).any(dim=1)
        collision = (off & live) if self.s.wall == "collide" else torch.zeros_like(live)
        new = torch.where(off[:, None], self._pos, new)
        new = torch.where(live[:, None], new, self._pos)
        self._pos = new
        hit = self._blocked[self._rows, new[:, 0], new[:, 1]]
        collision = collision | (hit & live)
        success = (new == self._goal).all(dim=1) & live & ~collision
        self._t += live.long()
        reward = torch.full((self.num_envs,), self.s.move_reward, device=self.device)
        reward = torch.where(success, torch.full_like(reward, self.s.goal_reward), reward)
        reward = torch.where(collision, torch.full_like(reward, self.s.collision_reward), reward)
        reward = torch.where(live, reward, torch.zeros_like(reward))
        terminated = success | collision
        truncated = live & ~terminated & (self._t >= self.s.max_steps)
        self._reset_envs(restart)
        self._needs_reset = terminated | truncated
        return self._render(), reward, terminated, truncated, {"is_success": success, "collision": collision}


__all__ = ["TorchNavigationBatch"]
