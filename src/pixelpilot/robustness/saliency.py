"""Saliency: where the Q-network looks (Simonyan et al. 2014, gradient of the greedy Q-value).

For each frame, |d max_a Q(s, a) / d s| with s the image scaled to [0, 1] as the network sees it,
maximised over channels (and stacked frames), then averaged over the frames given and normalised to
peak 1 over all sensors together (so the maps of two sensors compare). Paper 004 argues sensor
dependence from attack outcomes; for single-camera agents this map is the complementary view of
which pixels drive the decision.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch


def saliency_maps(net: torch.nn.Module, batch: Any, space: gym.Space) -> dict[str | None, np.ndarray]:
    """Per image key (None for a plain image observation): an [H, W] map in [0, 1]."""
    device = next(net.parameters()).device
    is_dict = isinstance(space, gym.spaces.Dict)
    items = dict(batch) if is_dict else {None: batch}
    spaces = dict(space.spaces) if is_dict else {None: space}
    inputs: dict[Any, torch.Tensor] = {}
    for k, v in items.items():
        t = torch.as_tensor(np.ascontiguousarray(v), device=device)
        if spaces[k].dtype == np.uint8:
            t = (t.float() / 255.0).requires_grad_(True)
        inputs[k] = t
    was_training = net.training
    net.eval()
    try:
        with torch.enable_grad():
            q = net(inputs if is_dict else inputs[None])
            q.max(dim=1).values.sum().backward()
    finally:
        net.train(was_training)
        net.zero_grad(set_to_none=True)
    out: dict[str | None, np.ndarray] = {}
    for k, t in inputs.items():
        if t.grad is None or spaces[k].dtype != np.uint8:
            continue
        g = t.grad.abs().detach().cpu().numpy()  # [B, (K,) C, H, W]
        out[k] = g.reshape(g.shape[0], -1, *g.shape[-2:]).max(axis=1).mean(axis=0)
    peak = max((float(g.max()) for g in out.values()), default=0.0)
    return {k: g / peak for k, g in out.items()} if peak > 0 else out


def gradient_share(net: torch.nn.Module, batch: Any, space: gym.Space) -> dict[str, float]:
    """For dict observations: each sensor's share of the total |gradient| mass of the greedy Q
    (how much the decision moves per unit change of each sensor)."""
    if not isinstance(space, gym.spaces.Dict):
        return {}
    device = next(net.parameters()).device
    inputs = {}
    for k, v in batch.items():
        t = torch.as_tensor(np.ascontiguousarray(v), device=device).float()
        if space.spaces[k].dtype == np.uint8:
            t = t / 255.0
        inputs[k] = t.requires_grad_(True)
    was_training = net.training
    net.eval()
    try:
        with torch.enable_grad():
            net(inputs).max(dim=1).values.sum().backward()
    finally:
        net.train(was_training)
        net.zero_grad(set_to_none=True)
    mass = {k: float(t.grad.abs().sum()) if t.grad is not None else 0.0 for k, t in inputs.items()}
    total = sum(mass.values()) or 1.0
    return {k: v / total for k, v in mass.items()}
