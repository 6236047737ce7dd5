"""The DQN learner: one class, variants as flags (double, dueling, prioritized, n_step).

The update reads top to bottom: targets from the pure helpers in ``losses``, a weighted loss, one
optimizer step; it returns per-sample TD errors so prioritized replay can update priorities.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from pixelpilot.agents.losses import td_loss, td_targets
from pixelpilot.config import AgentConfig, NetworkConfig
from pixelpilot.core.batch import batch_size, map_obs
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.models import build_q_network
from pixelpilot.replay.buffer import Batch

# (online Q-network, observation batch, observation space) -> observation batch of the same shape:
# e.g. adversarial examples for robust training (pixelpilot.robustness.defenses).
ObsTransform = Callable[[nn.Module, Any, gym.Space], Any]


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise PixelpilotError("train.device=cuda but no CUDA device is available; use --device cpu or auto")
    return torch.device(name)


def to_tensor(obs: Any, device: torch.device) -> Any:
    """numpy (or dict of numpy) -> torch on ``device``; uint8 stays uint8 (the network scales it)."""
    def one(x: Any) -> torch.Tensor:
        t = torch.as_tensor(np.ascontiguousarray(x))
        return t.to(device, non_blocking=True) if t.device != device else t

    return map_obs(one, obs)


def make_adam(params, lr: float, eps: float) -> torch.optim.Optimizer:
    """Adam with the fused kernel where torch has one (3x faster steps on CPU than foreach)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, eps=eps, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr, eps=eps)


@dataclass
class UpdateInfo:
    loss: torch.Tensor       # scalar, detached
    mean_q: torch.Tensor     # scalar, detached
    td_errors: np.ndarray    # [B]


class DQNLearner:
    def __init__(self, observation_space: gym.Space, action_space: gym.Space, agent: AgentConfig,
                 network: NetworkConfig, device: torch.device | str = "cpu"):
        self.cfg = agent
        self.observation_space = observation_space
        self.device = torch.device(device)
        if self.device.type == "cpu":
            # Adam's second moments decay into denormal floats, which run ~5x slower on x86 CPUs;
            # flushing them to zero changes no result that matters and keeps updates fast.
            torch.set_flush_denormal(True)
        self.n_actions = int(action_space.n)
        self.q = build_q_network(observation_space, action_space, network, dueling=agent.dueling).to(self.device)
        self.q_target = copy.deepcopy(self.q)
        self.q_target.requires_grad_(False)
        self.q_target.eval()
        self.optimizer = make_adam(self.q.parameters(), agent.learning_rate, agent.adam_eps)
        # Only networks with dropout/batch-norm need switching to eval mode for acting.
        self._mode_sensitive = any(isinstance(m, (nn.Dropout, nn.modules.batchnorm._BatchNorm))
                                   for m in self.q.modules())
        self._params = list(self.q.parameters())
        self._target_params = list(self.q_target.parameters())
        self.num_updates = 0

    # ---------------------------------------------------------------- acting
    @torch.inference_mode()
    def q_values(self, obs: Any) -> torch.Tensor:
        if not self._mode_sensitive:
            return self.q(to_tensor(obs, self.device))
        self.q.eval()
        try:
            return self.q(to_tensor(obs, self.device))
        finally:
            self.q.train()

    def greedy(self, obs: Any) -> np.ndarray:
        return self.q_values(obs).argmax(dim=1).cpu().numpy()

    def act(self, obs: Any, epsilon: float, rng: np.random.Generator) -> np.ndarray:
        """Epsilon-greedy actions for a whole batch of envs in one forward pass."""
        n = batch_size(obs)
        explore = rng.random(n) < epsilon
        random_actions = rng.integers(0, self.n_actions, size=n)
        if explore.all():
            return random_actions  # no forward pass needed
        return np.where(explore, random_actions, self.greedy(obs))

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
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm, foreach=True)
        self.optimizer.step()
        self.num_updates += 1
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
        out = {f"q.{k}": v for k, v in self.q.state_dict().items()}
        out.update({f"q_target.{k}": v for k, v in self.q_target.state_dict().items()})
        return out

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        q = {k[2:]: v for k, v in tensors.items() if k.startswith("q.")}
        qt = {k[9:]: v for k, v in tensors.items() if k.startswith("q_target.")}
        self.q.load_state_dict(q)
        self.q_target.load_state_dict(qt if qt else q)
