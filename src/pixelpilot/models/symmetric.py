"""A Q-network averaged over the picture's eight symmetries (group averaging).

``GroupAveraged(q, perm)(x)[:, a] = mean_k q(T_k x)[:, perm[k, a]]`` with the turns and mirrors T_k
and the action table ``perm`` of core/symmetry.py: the value of action a is what the network thinks
of the same move in each of the eight turned pictures, averaged. The result is exactly equivariant
(turning the picture turns the greedy action with it) whatever the weights, and the network's
errors on a new layout, which differ between its turned copies, partly cancel. One forward pass on
the 8N pictures; no weights of its own, so checkpoints are the network's.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from pixelpilot.core.symmetry import NUM_TRANSFORMS, turn


class GroupAveraged(nn.Module):
    def __init__(self, q: nn.Module, perm: np.ndarray):
        super().__init__()
        self.q = q
        perm = torch.as_tensor(np.asarray(perm), dtype=torch.long)
        if perm.ndim != 2 or perm.shape[0] != NUM_TRANSFORMS:
            raise ValueError(f"perm must be [{NUM_TRANSFORMS}, n_actions], got {tuple(perm.shape)}")
        self.register_buffer("perm", perm, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        q = self.q(torch.cat([turn(x, k) for k in range(NUM_TRANSFORMS)])).reshape(NUM_TRANSFORMS, n, -1)
        index = self.perm.to(q.device)[:, None, :].expand(NUM_TRANSFORMS, n, self.perm.shape[1])
        return q.gather(2, index).mean(0)


__all__ = ["GroupAveraged"]
