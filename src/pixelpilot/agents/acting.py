"""What every Q-learner shares: the device, the online Q-network and its optimizer, batched
epsilon-greedy acting, and the weights as a flat tensor dict. ``DQNLearner`` (dqn.py) and
``PQNLearner`` (pqn.py) add their own updates."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from pixelpilot.config import AgentConfig, NetworkConfig
from pixelpilot.core.batch import batch_size, map_obs, take
from pixelpilot.core.errors import ConfigError, PixelpilotError
from pixelpilot.core.symmetry import ActionTable
from pixelpilot.models import GroupAveraged, build_q_network
from pixelpilot.replay.buffer import available_memory_bytes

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
        if isinstance(x, torch.Tensor):  # a device batch's observations: moved only if elsewhere
            return x if x.device == device else x.to(device, non_blocking=True)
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


# float32 bytes per parameter a learner holds: online and target weights, the gradient, Adam's two moments
BYTES_PER_PARAMETER = 4 * 5


def check_network_fits(observation_space: gym.Space, action_space: gym.Space, network: NetworkConfig,
                       dueling: bool, max_fraction: float = 0.8) -> None:
    """Count the Q-network's parameters on torch's meta device (no memory) and refuse one whose weights,
    target, gradient and optimizer state cannot fit in the memory available, as the replay buffer does,
    before the allocation fails or the machine swaps."""
    try:
        with torch.device("meta"):
            probe = build_q_network(observation_space, action_space, network, dueling=dueling)
    except PixelpilotError:
        raise
    except Exception:  # a plug-in that cannot be built on the meta device: the real build checks it
        return
    n = sum(p.numel() for p in probe.parameters())
    need, avail = n * BYTES_PER_PARAMETER, available_memory_bytes()
    if need > max_fraction * avail:
        raise ConfigError(f"network: {n:,} parameters need {need / 2**30:,.1f} GiB (weights, target, gradients and "
                          f"Adam's state) but {avail / 2**30:,.1f} GiB is available; make network.hidden_sizes, "
                          "fc_size or filters smaller")


@dataclass
class UpdateInfo:
    loss: torch.Tensor       # scalar, detached
    mean_q: torch.Tensor     # scalar, detached
    td_errors: np.ndarray    # [B]


class QActor:
    """The online Q-network, its optimizer and acting; subclasses add the update."""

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
        check_network_fits(observation_space, action_space, network, agent.dueling)
        self.q = build_q_network(observation_space, action_space, network, dueling=agent.dueling).to(self.device)
        self.optimizer = make_adam(self.q.parameters(), agent.learning_rate, agent.adam_eps)
        # Only networks with dropout/batch-norm need switching to eval mode for acting.
        self._mode_sensitive = any(isinstance(m, (nn.Dropout, nn.modules.batchnorm._BatchNorm))
                                   for m in self.q.modules())
        self._params = list(self.q.parameters())
        self.num_updates = 0
        self.acting_q: nn.Module = self.q  # the network the actions come from (see average_over_symmetries)

    def average_over_symmetries(self, table: ActionTable) -> None:
        """Act on Q-values averaged over the picture's turns and mirrors the world declares
        (``agent.symmetry_average``; models/symmetric.py); ``table`` is the world's action table
        (core/symmetry.py). Updates and targets still use the plain network."""
        self.acting_q = GroupAveraged(self.q, table.perm, table.transforms, table.still).to(self.device)

    @torch.inference_mode()
    def q_values(self, obs: Any) -> torch.Tensor:
        """Q-values of the network the actions come from, in evaluation mode."""
        return self.eval_forward(self.acting_q, obs)

    def eval_forward(self, net: nn.Module, obs: Any) -> torch.Tensor:
        """``net`` (the Q-network or a wrapper of it) on a batch, with dropout and batch-norm in
        evaluation mode."""
        if not self._mode_sensitive:
            return net(to_tensor(obs, self.device))
        self.q.eval()
        try:
            return net(to_tensor(obs, self.device))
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
        if not explore.any():
            return self.greedy(obs)
        greedy = np.flatnonzero(~explore)  # the network only sees the envs that do not explore
        random_actions[greedy] = self.greedy(take(obs, greedy))
        return random_actions

    def act_tensor(self, obs: Any, epsilon: float) -> torch.Tensor:
        """Epsilon-greedy actions [N] for a batch of tensors, on the network's device, drawn with torch's
        generator there: no host round trip (PQN's device rollout). On an accelerator every env's
        Q-values are computed (picking the greedy rows would wait on the device); on the CPU only the
        rows that do not explore, as :meth:`act` does."""
        n = batch_size(obs)
        random_actions = torch.randint(0, self.n_actions, (n,), device=self.device)
        if epsilon >= 1.0:
            return random_actions
        if epsilon <= 0.0:
            return self.q_values(obs).argmax(dim=1)
        explore = torch.rand(n, device=self.device) < epsilon
        if self.device.type == "cpu":
            rows = (~explore).nonzero().squeeze(1)
            if rows.numel():
                random_actions[rows] = self.q_values(take(obs, rows)).argmax(dim=1)
            return random_actions
        return torch.where(explore, random_actions, self.q_values(obs).argmax(dim=1))

    def _step(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self._params, self.cfg.max_grad_norm, foreach=True)
        self.optimizer.step()
        self.num_updates += 1

    def tensors(self) -> dict[str, torch.Tensor]:
        return {f"q.{k}": v for k, v in self.q.state_dict().items()}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        self.q.load_state_dict({k[2:]: v for k, v in tensors.items() if k.startswith("q.")})


__all__ = ["ObsTransform", "QActor", "UpdateInfo", "make_adam", "resolve_device", "to_tensor"]
