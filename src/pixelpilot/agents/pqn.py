"""The PQN learner (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning").

No replay buffer and no target network: many envs collect a short rollout, Q(lambda) targets are
computed on it with the network as it is (``losses.q_lambda_returns``), then ``update_epochs``
passes of ``num_minibatches`` shuffled minibatches regress Q(s, a) on them. LayerNorm in the
Q-network (``network.layer_norm: true``) is what keeps this stable without a target network.
Acting, the optimizer and the weights are shared with DQN (:class:`~pixelpilot.agents.acting.QActor`).
"""

from __future__ import annotations

import numpy as np
import torch

from pixelpilot.agents.acting import ObsTransform, QActor, UpdateInfo, to_tensor
from pixelpilot.agents.losses import margin_loss, q_lambda_returns, td_loss


class PQNLearner(QActor):
    @torch.inference_mode()
    def max_q(self, obs) -> torch.Tensor:
        """max_a Q(s, a) for a batch, in evaluation mode (the bootstrap values of a rollout): of the
        plain network, as DQN's targets, also where actions come from the symmetry average."""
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
        q_all = self.q(to_tensor(obs, self.device))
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


__all__ = ["PQNLearner"]
