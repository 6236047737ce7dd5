"""The DQN learner: one class, variants as flags (double, dueling, prioritized, n_step).

The update reads top to bottom: targets from the pure helpers in ``losses``, a weighted loss, one
optimizer step; it returns per-sample TD errors so prioritized replay can update priorities.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.agents.acting import (
    ObsTransform,
    QActor,
    UpdateInfo,
    make_adam,
    resolve_device,
    to_tensor,
)
from pixelpilot.agents.losses import margin_loss, td_loss, td_targets
from pixelpilot.config import AgentConfig, NetworkConfig
from pixelpilot.replay.buffer import Batch


class DQNLearner(QActor):
    def __init__(self, observation_space: gym.Space, action_space: gym.Space, agent: AgentConfig,
                 network: NetworkConfig, device: torch.device | str = "cpu"):
        super().__init__(observation_space, action_space, agent, network, device)
        self.q_target = copy.deepcopy(self.q)
        self.q_target.requires_grad_(False)
        self.q_target.eval()
        self._target_params = list(self.q_target.parameters())

    # ---------------------------------------------------------------- learning
    @torch.no_grad()
    def target_values(self, next_obs: Any) -> torch.Tensor:
        """Q_target(s') for a batch; the target net is fixed during a training round, so the loop
        can evaluate it once for all of a round's batches (same math, fewer, larger matmuls)."""
        return self.q_target(to_tensor(next_obs, self.device))

    def update(self, batch: Batch, next_q_target: torch.Tensor | None = None,
               transform: ObsTransform | None = None) -> UpdateInfo:
        """One gradient step. ``transform`` (optional) replaces the batch's observations before the
        loss (e.g. by adversarial examples); the targets always use the stored next observations."""
        cfg, dev = self.cfg, self.device
        obs_np = batch.obs if transform is None else transform(self.q, batch.obs, self.observation_space)
        obs = to_tensor(obs_np, dev)
        actions = torch.from_numpy(batch.actions).to(dev)
        rewards = torch.from_numpy(batch.rewards).to(dev)
        if cfg.reward_scale != 1.0:
            rewards = rewards * cfg.reward_scale  # n-step returns are linear in the rewards: exact
        discounts = torch.from_numpy(batch.discounts).to(dev)
        with torch.no_grad():
            if next_q_target is None or cfg.double:
                next_obs = to_tensor(batch.next_obs, dev)
            if next_q_target is None:
                next_q_target = self.q_target(next_obs)
            next_q_online = self.q(next_obs) if cfg.double else None
            targets = td_targets(rewards, discounts, next_q_target, next_q_online)
        q_all = self.q(obs)
        q_taken = q_all.gather(1, actions.unsqueeze(1)).squeeze(1)
        weights = torch.from_numpy(batch.weights).to(dev) if cfg.prioritized else None
        loss, td = td_loss(q_taken, targets, weights, kind=cfg.loss, delta=cfg.huber_delta)
        if cfg.demo_loss_weight > 0 and batch.demo is not None and batch.demo.any():
            is_demo = torch.from_numpy(batch.demo).to(dev)
            loss = loss + cfg.demo_loss_weight * margin_loss(q_all, actions, is_demo, cfg.demo_margin)
        self._step(loss)
        return UpdateInfo(loss.detach(), q_taken.detach().mean(),
                          td.cpu().numpy() if cfg.prioritized else np.empty(0, np.float32))

    @torch.no_grad()
    def update_target(self) -> None:
        """Hard copy (tau = 1) or Polyak averaging target <- (1 - tau) target + tau online."""
        if self.cfg.tau >= 1.0:
            torch._foreach_copy_(self._target_params, self._params)
        else:
            torch._foreach_lerp_(self._target_params, self._params, self.cfg.tau)

    # ---------------------------------------------------------------- state
    def tensors(self) -> dict[str, torch.Tensor]:
        out = super().tensors()
        out.update({f"q_target.{k}": v for k, v in self.q_target.state_dict().items()})
        return out

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        q = {k[2:]: v for k, v in tensors.items() if k.startswith("q.")}
        qt = {k[9:]: v for k, v in tensors.items() if k.startswith("q_target.")}
        self.q.load_state_dict(q)
        self.q_target.load_state_dict(qt if qt else q)


__all__ = ["DQNLearner", "ObsTransform", "UpdateInfo", "make_adam", "resolve_device", "to_tensor"]
