"""A Q-network averaged over the picture's symmetries (group averaging).

``GroupAveraged(q, perm, transforms)(x)[:, a] = mean_j q(T_j x)[:, perm[j, a]]`` with the turns and
mirrors T_j of ``transforms`` (default: all eight) and the action table ``perm`` of core/symmetry.py
(one row per transform; dict observations turned key by key, but those in ``still``, repeated as they
are): the value of action a is what the network thinks
of the same move in each of the turned pictures, averaged. The result is exactly equivariant
(turning the picture turns the greedy action with it) whatever the weights, and the network's
errors on a new layout, which differ between its turned copies, partly cancel. One forward pass on
the T x N pictures; no weights of its own, so checkpoints are the network's.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from pixelpilot.core.symmetry import NUM_TRANSFORMS, turn


class GroupAveraged(nn.Module):
    def __init__(self, q: nn.Module, perm: np.ndarray, transforms=None, still=()):
        super().__init__()
        self.q, self.still = q, frozenset(still)
        self.transforms = tuple(range(NUM_TRANSFORMS)) if transforms is None else tuple(int(k) for k in transforms)
        perm = torch.as_tensor(np.asarray(perm), dtype=torch.long)
        if perm.ndim != 2 or perm.shape[0] != len(self.transforms):
            raise ValueError(f"perm must be [{len(self.transforms)}, n_actions] (a row per transform), "
                             f"got {tuple(perm.shape)}")
        self.register_buffer("perm", perm, persistent=False)

    def forward(self, x: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        t = len(self.transforms)
        if isinstance(x, dict):
            n = next(iter(x.values())).shape[0]
            turned = {key: torch.cat([v if key in self.still else turn(v, k) for k in self.transforms])
                      for key, v in x.items()}
        else:
            n = x.shape[0]
            turned = torch.cat([turn(x, k) for k in self.transforms])
        q = self.q(turned).reshape(t, n, -1)
        index = self.perm.to(q.device)[:, None, :].expand(t, n, self.perm.shape[1])
        return q.gather(2, index).mean(0)


__all__ = ["GroupAveraged"]
