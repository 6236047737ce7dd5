"""Training on turned and mirrored transitions (``agent.symmetry_augment``; DQN's replay samples and
PQN's rollout minibatches).

Where a world declares the moves its actions make (``metadata[MOVES_KEY]``, core/symmetry.py), each
sampled transition (s, a, r, s') is replaced by (T s, perm[T, a], r, T s') for a transform T drawn
uniformly from the eight turns and mirrors of the picture, one per sample: the same transition of the
same world seen from another side, so the Q-network learns that a detour to the left of an obstacle
is the detour to the right of its mirror image. Rewards, discounts, weights and demonstration flags
are unchanged (the world's rewards do not depend on the picture's orientation, which is what
declaring the moves promises); so are PQN's Q(lambda) targets, which are values of (s, a) and hence
of (T s, perm[T, a]).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pixelpilot.core.symmetry import NUM_TRANSFORMS, declared_action_table, dihedral
from pixelpilot.replay.buffer import Batch


def augment_batch(batch: Batch, perm: np.ndarray, rng: np.random.Generator) -> Batch:
    """``batch`` with sample i turned by a random transform k[i]: observations and next observations
    by :func:`dihedral`, actions by ``perm[k[i], a]``."""
    k = rng.integers(0, NUM_TRANSFORMS, size=len(batch.actions))
    return batch._replace(obs=dihedral(batch.obs, k), next_obs=dihedral(batch.next_obs, k),
                          actions=perm[k, batch.actions])


def turn_samples(obs: Any, actions: Any, perm: np.ndarray, rng: np.random.Generator) -> tuple[Any, Any]:
    """Observations and actions (numpy or torch, each kept as it is given) with sample i turned by a
    random transform k[i]: for updates that need no next observation (PQN's minibatches)."""
    n = len(actions)
    k = rng.integers(0, NUM_TRANSFORMS, size=n)
    if isinstance(actions, np.ndarray):
        return dihedral(obs, k), perm[k, actions]
    import torch

    # the table looked up where the actions are (no copy of them to the host)
    table = torch.as_tensor(perm, dtype=actions.dtype, device=actions.device)
    turned = table[torch.as_tensor(k, device=actions.device), actions]
    return dihedral(obs, k), turned


class Augment:
    """The world's action table and a generator: ``augment(batch)`` turns a replay batch,
    ``augment.samples(obs, actions)`` a minibatch of observations and actions."""

    def __init__(self, perm: np.ndarray, rng: np.random.Generator):
        self.perm, self.rng = perm, rng

    def __call__(self, batch: Batch) -> Batch:
        return augment_batch(batch, self.perm, self.rng)

    def samples(self, obs: Any, actions: Any) -> tuple[Any, Any]:
        return turn_samples(obs, actions, self.perm, self.rng)


def symmetry_augment(envs, rng: np.random.Generator, env_id: str = "the env") -> Augment:
    """The augmentation for ``envs`` (a vector env), or a one-line error naming what is missing."""
    return Augment(declared_action_table(envs, "agent.symmetry_augment", env_id), rng)


__all__ = ["Augment", "augment_batch", "symmetry_augment", "turn_samples"]
