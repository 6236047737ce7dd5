"""Pure TD-target and loss functions. The learner's update calls these and nothing else."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def td_targets(rewards: torch.Tensor, discounts: torch.Tensor, next_q_target: torch.Tensor,
               next_q_online: torch.Tensor | None = None) -> torch.Tensor:
    """y = R + discount * Q_target(s', a*), with a* = argmax Q_online(s') for Double DQN
    (van Hasselt et al. 2016) and a* = argmax Q_target(s') otherwise.

    ``rewards`` holds the (n-step) discounted return R, ``discounts`` holds gamma^n for transitions
    that bootstrap and 0 where the episode terminated (truncation bootstraps).
    """
    selector = next_q_online if next_q_online is not None else next_q_target
    best = selector.argmax(dim=1, keepdim=True)
    next_v = next_q_target.gather(1, best).squeeze(1)
    return rewards + discounts * next_v


def td_loss(q_taken: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor | None = None,
            kind: str = "huber", delta: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean (importance-weighted) loss and the per-sample TD errors (for priorities)."""
    td = targets - q_taken
    if kind == "huber":
        per = F.huber_loss(q_taken, targets, reduction="none", delta=delta)
    elif kind == "mse":
        per = td.pow(2)
    else:
        raise ValueError(f"unknown loss {kind!r}")
    if weights is not None:
        per = per * weights
    return per.mean(), td.detach()


def n_step_return(rewards: list[float], gamma: float) -> float:
    """Discounted sum of a reward sequence (reference helper for tests and docs)."""
    total = 0.0
    for r in reversed(rewards):
        total = r + gamma * total
    return total
