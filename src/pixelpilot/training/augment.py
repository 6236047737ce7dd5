"""Training on turned and mirrored transitions (``agent.symmetry_augment``; DQN's replay samples and
PQN's rollout minibatches).

Where a world declares the moves its actions make (``metadata[MOVES_KEY]``, core/symmetry.py), each
sampled transition (s, a, r, s') is replaced by (T s, perm[T, a], r, T s') for a transform T drawn
uniformly from the eight turns and mirrors of the picture (or from those the world declares, the
identity among them: the drone world's mirror), one per sample: the same transition of the
same world seen from another side, so the Q-network learns that a detour to the left of an obstacle
is the detour to the right of its mirror image. Rewards, discounts, weights and demonstration flags
are unchanged (the world's rewards do not depend on the picture's orientation, which is what
declaring the moves promises); so are PQN's Q(lambda) targets, which are values of (s, a) and hence
of (T s, perm[T, a]).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pixelpilot.core.symmetry import ActionTable, declared_action_table, dihedral
from pixelpilot.replay.buffer import Batch


def _draw(perm: np.ndarray, transforms: Any, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Row j[i] of the table and its transform k[i] for each of ``n`` samples (rows aligned with
    ``transforms``; None: all eight, row j is transform j)."""
    j = rng.integers(0, len(perm), size=n)
    return j, (j if transforms is None else np.asarray(transforms)[j])


def augment_batch(batch: Batch, perm: np.ndarray, rng: np.random.Generator, transforms: Any = None,
                  still: Any = ()) -> Batch:
    """``batch`` with sample i turned by a random transform k[i]: observations and next observations
    by :func:`dihedral`, actions by the table's row for k[i]. ``perm`` [T, n_actions] has one row per
    transform of ``transforms`` (None: the eight, in order); dict keys in ``still`` are kept as they are."""
    j, k = _draw(perm, transforms, len(batch.actions), rng)
    return batch._replace(obs=dihedral(batch.obs, k, still), next_obs=dihedral(batch.next_obs, k, still),
                          actions=perm[j, batch.actions])


def turn_samples(obs: Any, actions: Any, perm: np.ndarray, rng: np.random.Generator,
                 transforms: Any = None, still: Any = ()) -> tuple[Any, Any]:
    """Observations and actions (numpy or torch, each kept as it is given) with sample i turned by a
    random transform k[i]: for updates that need no next observation (PQN's minibatches)."""
    j, k = _draw(perm, transforms, len(actions), rng)
    if isinstance(actions, np.ndarray):
        return dihedral(obs, k, still), perm[j, actions]
    import torch

    # the table looked up where the actions are (no copy of them to the host)
    table = torch.as_tensor(perm, dtype=actions.dtype, device=actions.device)
    turned = table[torch.as_tensor(j, device=actions.device), actions]
    return dihedral(obs, k, still), turned


class Augment:
    """The world's :class:`ActionTable` and a generator: ``augment(batch)`` turns a replay batch,
    ``augment.samples(obs, actions)`` a minibatch of observations and actions."""

    def __init__(self, table: ActionTable, rng: np.random.Generator):
        self.table, self.rng = table, rng

    def __call__(self, batch: Batch) -> Batch:
        return augment_batch(batch, self.table.perm, self.rng, self.table.transforms, self.table.still)

    def samples(self, obs: Any, actions: Any) -> tuple[Any, Any]:
        return turn_samples(obs, actions, self.table.perm, self.rng, self.table.transforms, self.table.still)


def symmetry_augment(envs, rng: np.random.Generator, env_id: str = "the env") -> Augment:
    """The augmentation for ``envs`` (a vector env), or a one-line error naming what is missing."""
    return Augment(declared_action_table(envs, "agent.symmetry_augment", env_id), rng)


__all__ = ["Augment", "augment_batch", "symmetry_augment", "turn_samples"]
