"""The PQN learner (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning").

No replay buffer and no target network: many envs collect a short rollout, Q(lambda) targets are
computed on it with the network as it is (``losses.q_lambda_returns``), then ``update_epochs``
passes of ``num_minibatches`` shuffled minibatches regress Q(s, a) on them. LayerNorm in the
Q-network (``network.layer_norm: true``) is what keeps this stable without a target network.
Acting, the optimizer and the weights are shared with DQN (:class:`~pixelpilot.agents.acting.QActor`).

``agent.precision: bfloat16`` runs the training forwards (acting in training, bootstrap values, updates)
under ``torch.autocast``: convolutions and matrix products in bfloat16, the weights, gradients, Adam's
state and the loss in float32. ``auto`` takes it where the device computes bfloat16 natively
(:func:`autocast_dtype`). Evaluations act through :meth:`QActor.greedy` outside it, in float32.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from pixelpilot.agents.acting import ObsTransform, QActor, UpdateInfo, to_tensor
from pixelpilot.agents.losses import margin_loss, q_lambda_returns, td_loss
from pixelpilot.core.machine import machine_facts

# CPU flags of native bfloat16 arithmetic (AVX512-BF16, AMX); without them oneDNN emulates it, slower than float32
BF16_CPU_FLAGS = ("avx512_bf16", "amx_tile")


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 natively: a CUDA device that supports it, or a CPU with the
    AVX512-BF16 or AMX instructions."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    return device.type == "cpu" and any(f in machine_facts()["cpu_flags"] for f in BF16_CPU_FLAGS)


def autocast_dtype(precision: str, native: bool) -> torch.dtype | None:
    """The dtype of the mixed-precision forwards for ``agent.precision`` (None: plain float32); ``native``:
    whether the device does bfloat16 natively (:func:`native_bf16`), which ``auto`` follows. Pure."""
    if precision == "bfloat16" or (precision == "auto" and native):
        return torch.bfloat16
    return None


class PQNLearner(QActor):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.precision = self.cfg.precision
        self.dtype = autocast_dtype(self.precision, self.precision == "auto" and native_bf16(self.device))

    def mixed(self):
        """The context of the training forwards: autocast to bfloat16 where ``agent.precision`` asks for it,
        nothing otherwise."""
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.dtype)

    @torch.inference_mode()
    def max_q(self, obs) -> torch.Tensor:
        """max_a Q(s, a) for a batch, in evaluation mode (the bootstrap values of a rollout): of the
        plain network, as DQN's targets, also where actions come from the symmetry average."""
        with self.mixed():
            return self.eval_forward(self.q, obs).max(dim=1).values.float()

    def targets(self, rewards: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor,
                episode_end: torch.Tensor) -> torch.Tensor:
        """Q(lambda) targets [T, N] of a rollout, with the config's gamma, lambda and reward scale."""
        c = self.cfg
        return q_lambda_returns(rewards * c.reward_scale, next_values, terminated, episode_end, c.gamma, c.q_lambda)

    def update(self, obs, actions: torch.Tensor, returns: torch.Tensor,
               transform: ObsTransform | None = None, demo: torch.Tensor | None = None) -> UpdateInfo:
        """One gradient step on a minibatch of (s, a, G). ``transform`` may replace the observations
        (e.g. adversarial examples); the targets stay as computed on the clean rollout. ``demo`` flags
        the rows whose action came from a guide: DQfD's margin loss applies to them
        (``agent.demo_loss_weight``), as in the DQN update."""
        if transform is not None:
            obs = transform(self.q, obs, self.observation_space)
        with self.mixed():
            q_all = self.q(to_tensor(obs, self.device))
        q_all = q_all.float()
        q_taken = q_all.gather(1, actions.view(-1, 1)).squeeze(1)
        loss, _ = td_loss(q_taken, returns, None, kind=self.cfg.loss, delta=self.cfg.huber_delta)
        c = self.cfg
        if c.demo_loss_weight > 0 and demo is not None:  # 0 on rows without demos; no demo.any(): a sync
            loss = loss + c.demo_loss_weight * margin_loss(q_all, actions, demo, c.demo_margin)
        self._step(loss)
        return UpdateInfo(loss.detach(), q_taken.detach().mean(), np.empty(0, np.float32))

    def set_learning_rate(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr


__all__ = ["PQNLearner", "autocast_dtype", "native_bf16"]
