"""The navigation world as torch tensors: many envs stepped on one device (CPU or CUDA).

Same settings, seeding, dynamics, rewards (shaping included), infos and frames as
``NavigationVectorEnv`` (tested pixel for pixel and reward for reward on CPU), with gymnasium's
next-step autoreset; takes and returns tensors on its device. ``env.vectorization: torch`` in a
config builds it on ``train.device`` (PQN's device rollout, training/pqn.py).

No host round trip per step: layouts are generated on the host (as in the numpy batch, each env
from its own generator, in the same order) but *ahead*, ``reset_queue`` per env, and uploaded with
their free-path distances; a step that resets an env takes the next layout from its queue on the
device. Every ``reset_queue`` steps the used ones are replaced (one sync and one upload), since an
env uses at most one layout per step. So a CUDA batch of thousands of envs costs a few kernel
launches per step and no synchronisation.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.core.metrics import DEVICE_BATCH_KEY
from pixelpilot.core.seeding import rngs_for
from pixelpilot.core.symmetry import MOVES_KEY
from pixelpilot.worlds.navigation.env import DECLARED, NavigationConfig
from pixelpilot.worlds.navigation.layout import AGENT_RGB, background_chw


class TorchNavigationBatch(gym.vector.VectorEnv):
    def __init__(self, num_envs: int = 1, device: str | torch.device = "cpu", reset_queue: int = 16, **kwargs):
        self.s = NavigationConfig.from_kwargs(kwargs)
        if int(reset_queue) < 1:
            raise ValueError(f"reset_queue must be >= 1, got {reset_queue}")
        spec = self.s.spec
        self.num_envs = n = int(num_envs)
        self.device = dev = torch.device(device)
        self.single_observation_space, self.single_action_space = self.s.spaces()
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, **DECLARED,
                         MOVES_KEY: self.s.declared_moves(), DEVICE_BATCH_KEY: True}
        g, hw, q = spec.grid, spec.size * spec.size, int(reset_queue)
        self.queue_len = q
        self._rngs = [np.random.default_rng() for _ in range(n)]
        # the envs' current layouts
        self._bg = torch.zeros((n, 3, hw), dtype=torch.uint8, device=dev)
        self._blocked = torch.zeros((n, g, g), dtype=torch.bool, device=dev)
        self._goal = torch.zeros((n, 2), dtype=torch.long, device=dev)
        self._seed = torch.full((n,), -1, dtype=torch.long, device=dev)
        self._dist = torch.zeros((n, g, g), dtype=torch.long, device=dev)    # free-path moves to the goal
        self._phi = torch.zeros((n, g, g), dtype=torch.float32, device=dev)  # shaping potential per cell
        # the layouts each env takes next, [N, Q, ...]; _head[i]: the first unused one of env i
        self._q = {"bg": torch.zeros((n, q, 3, hw), dtype=torch.uint8, device=dev),
                   "blocked": torch.zeros((n, q, g, g), dtype=torch.bool, device=dev),
                   "goal": torch.zeros((n, q, 2), dtype=torch.long, device=dev),
                   "start": torch.zeros((n, q, 2), dtype=torch.long, device=dev),
                   "seed": torch.zeros((n, q), dtype=torch.long, device=dev),
                   "dist": torch.zeros((n, q, g, g), dtype=torch.long, device=dev),
                   "phi": torch.zeros((n, q, g, g), dtype=torch.float32, device=dev)}
        self._head = torch.zeros(n, dtype=torch.long, device=dev)
        self._since_refill, self._filled = 0, False
        self._pos = torch.zeros((n, 2), dtype=torch.long, device=dev)
        self._t = torch.zeros(n, dtype=torch.long, device=dev)
        self._needs_reset = torch.ones(n, dtype=torch.bool, device=dev)
        self._marker = torch.as_tensor(spec.marker_pixels(), device=dev)            # [G*G, P]
        self._agent_rgb = torch.tensor(AGENT_RGB, dtype=torch.uint8, device=dev).view(1, 3, 1)
        self._moves = torch.as_tensor(self.s.moves, device=dev)
        self._rows = torch.arange(n, device=dev)

    # ------------------------------------------------------------------ layouts, ahead of time
    def _generate(self, i: int, k: int) -> dict[str, np.ndarray]:
        """Env i's next ``k`` layouts from its own generator, as arrays [k, ...]."""
        s, spec = self.s, self.s.spec
        lays = [s.next_layout(self._rngs[i]) for _ in range(k)]
        dist = np.stack([s.distances(lay) for lay in lays])
        return {"bg": np.stack([background_chw(lay, spec).reshape(3, -1) for lay in lays]),
                "blocked": np.stack([lay.blocked for lay in lays]),
                "goal": np.array([lay.goal for lay in lays], np.int64),
                "start": np.array([lay.start for lay in lays], np.int64),
                "seed": np.array([lay.seed for lay in lays], np.int64),
                "dist": dist, "phi": (s.potential(dist) if s.shaping else np.zeros(dist.shape)).astype(np.float32)}

    def _refill(self) -> None:
        """Drop each env's used layouts from the front of its queue and append as many new ones."""
        used = self._head.cpu().numpy()
        if not used.any():
            return
        q = self.queue_len
        keep = (torch.arange(q, device=self.device)[None, :] + self._head[:, None]).clamp(max=q - 1)  # [N, Q]
        for name, v in self._q.items():
            idx = keep.view(*keep.shape, *([1] * (v.dim() - 2))).expand_as(v)
            self._q[name] = torch.gather(v, 1, idx)
        for i in np.flatnonzero(used):
            new = self._generate(int(i), int(used[i]))
            for name, v in self._q.items():
                v[i, q - int(used[i]):] = torch.as_tensor(new[name], device=self.device)
        self._head.zero_()
        self._since_refill = 0

    def _take_next(self, which: torch.Tensor) -> None:
        """Envs where ``which`` is set start the next layout of their queue (no host work)."""
        h = self._head.clamp(max=self.queue_len - 1)
        w = which
        for name, cur in (("bg", self._bg), ("blocked", self._blocked), ("goal", self._goal),
                          ("seed", self._seed), ("dist", self._dist), ("phi", self._phi), ("start", self._pos)):
            nxt = self._q[name][self._rows, h]
            cur.copy_(torch.where(w.view(-1, *([1] * (cur.dim() - 1))), nxt, cur))
        self._t.masked_fill_(w, 0)
        self._head += w.long()
        self._since_refill += 1   # the most any env can have used since the last refill

    # ------------------------------------------------------------------ the gymnasium vector API
    def _render(self) -> torch.Tensor:
        g, size = self.s.spec.grid, self.s.spec.size
        obs = self._bg.clone()
        pix = self._marker[self._pos[:, 0] * g + self._pos[:, 1]]             # [N, P]
        obs.scatter_(2, pix[:, None, :].expand(-1, 3, -1), self._agent_rgb.expand(self.num_envs, 3, pix.shape[1]))
        return obs.view(self.num_envs, 3, size, size)

    def _infos(self, success: torch.Tensor, collision: torch.Tensor) -> dict:
        return {"is_success": success, "collision": collision, "layout_seed": self._seed.clone(),
                "agent": self._pos.clone(), "goal": self._goal.clone()}

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Seeds as the numpy batch (env i gets ``seed + i``); every env starts a new layout, the next
        one its generator gives (as in the numpy batch, also without a seed)."""
        if seed is not None or not self._filled:
            self._rngs = rngs_for(seed, self._rngs)
            q = self.queue_len
            for i in range(self.num_envs):
                new = self._generate(i, q)
                for name, v in self._q.items():
                    v[i] = torch.as_tensor(new[name], device=self.device)
            self._head.zero_()
            self._since_refill = 0
            self._filled = True
        elif self._since_refill >= self.queue_len:
            self._refill()
        self._take_next(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self._needs_reset.zero_()
        z = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        return self._render(), self._infos(z, z.clone())

    def step(self, actions):
        """actions [N] -> (obs [N,3,H,W] uint8, reward [N] float32, terminated, truncated, infos),
        all on the device; infos carry ``unshaped_reward`` where the world shapes its reward."""
        if self._since_refill >= self.queue_len:  # an env uses at most one queued layout per step
            self._refill()
        s, g = self.s, self.s.spec.grid
        a = torch.as_tensor(actions, device=self.device).long().view(self.num_envs)
        restart = self._needs_reset
        live = ~restart
        before = self._pos
        new = before + self._moves[a]
        off = ((new < 0) | (new >= g)).any(dim=1)
        collision = (off & live) if s.wall == "collide" else torch.zeros_like(live)
        new = torch.where(off[:, None], before, new)
        new = torch.where(live[:, None], new, before)
        hit = self._blocked[self._rows, new[:, 0], new[:, 1]]
        collision = collision | (hit & live)
        success = (new == self._goal).all(dim=1) & live & ~collision
        self._t += live.long()
        reward = torch.full((self.num_envs,), s.move_reward, dtype=torch.float32, device=self.device)
        reward = torch.where(success, torch.full_like(reward, s.goal_reward), reward)
        reward = torch.where(collision, torch.full_like(reward, s.collision_reward), reward)
        reward = torch.where(live, reward, torch.zeros_like(reward))
        terminated = success | collision
        truncated = live & ~terminated & (self._t >= s.max_steps)
        self._pos = new
        infos = self._infos(success, collision)
        if s.shaping:  # F = gamma * phi(s') - phi(s), phi = 0 at terminal states (as NavigationConfig.shaping_term)
            phi_after = torch.where(terminated, torch.zeros_like(reward), self._phi[self._rows, new[:, 0], new[:, 1]])
            f = s.shaping_gamma * phi_after - self._phi[self._rows, before[:, 0], before[:, 1]]
            infos["unshaped_reward"] = reward
            reward = reward + torch.where(live, f, torch.zeros_like(f))
        self._take_next(restart)
        self._needs_reset = terminated | truncated
        return self._render(), reward, terminated, truncated, infos

    def shortest_path_actions(self) -> torch.Tensor:
        """[N] the move of each env that lowers its free-path distance to the goal the most (ties: the
        lowest action), on the device: the ``shortest_path`` guide of this batch (baselines.py)."""
        g = self.s.spec.grid
        nxt = self._pos[:, None, :] + self._moves[None]                         # [N, A, 2]
        inside = ((nxt >= 0) & (nxt < g)).all(dim=2, keepdim=True)
        nxt = torch.where(inside, nxt, self._pos[:, None, :])
        d = self._dist[self._rows[:, None], nxt[..., 0], nxt[..., 1]]            # [N, A]
        return d.argmin(dim=1)

    def render(self):
        return self._render().permute(0, 2, 3, 1).cpu().numpy()


__all__ = ["TorchNavigationBatch"]
