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


def margin_loss(q_all: torch.Tensor, demo_actions: torch.Tensor, is_demo: torch.Tensor,
                margin: float) -> torch.Tensor:
    """DQfD's supervised large-margin loss J_E (Hester et al. 2018, eq. 2), averaged over the whole
    batch (non-demonstration rows count 0): max_a [Q(s,a) + l(a_E, a)] - Q(s, a_E) with
    l = ``margin`` for a != a_E and 0 for a_E, on the rows where ``is_demo``."""
    penalty = torch.full_like(q_all, float(margin))
    penalty.scatter_(1, demo_actions.unsqueeze(1), 0.0)
    q_e = q_all.gather(1, demo_actions.unsqueeze(1)).squeeze(1)
    per = (q_all + penalty).max(dim=1).values - q_e
    return (per * is_demo.to(per.dtype)).mean()


def n_step_return(rewards: list[float], gamma: float) -> float:
    """Discounted sum of a reward sequence (reference helper for tests and docs)."""
    total = 0.0
    for r in reversed(rewards):
        total = r + gamma * total
    return total


def q_lambda_returns(rewards: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor,
                     episode_end: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Peng's Q(lambda) targets of a rollout [T, N] (PQN, Gallici et al. 2024), backwards in time:

        G_t = r_t + gamma * (1 - term_t) * ((1 - l_t) * v_{t+1} + l_t * G_{t+1}),
        l_t = lambda, or 0 where the episode ends at t (or t is the rollout's last step),

    with ``v_{t+1} = max_a Q(s_{t+1}, a)`` of the *true* next observation (the final one where an
    episode ends, so a truncation bootstraps from it and a termination does not bootstrap at all).
    ``episode_end`` marks terminations and truncations; the G of the next episode never leaks back.
    """
    T = rewards.shape[0]
    out = torch.empty_like(rewards)
    g = next_values[T - 1]
    for t in range(T - 1, -1, -1):
        if t == T - 1:
            mixed = next_values[t]
        else:
            l_t = torch.where(episode_end[t], torch.zeros_like(g), torch.full_like(g, lam))
            mixed = (1 - l_t) * next_values[t] + l_t * g
        g = rewards[t] + gamma * (~terminated[t]).to(rewards.dtype) * mixed
        out[t] = g
    return out
