"""Training on turned and mirrored transitions (``agent.symmetry_augment``).

Where a world declares the moves its actions make (``metadata[MOVES_KEY]``, core/symmetry.py), each
sampled transition (s, a, r, s') is replaced by (T s, perm[T, a], r, T s') for a transform T drawn
uniformly from the eight turns and mirrors of the picture, one per sample: the same transition of the
same world seen from another side, so the Q-network learns that a detour to the left of an obstacle
is the detour to the right of its mirror image. Rewards, discounts, weights and demonstration flags
are unchanged (the world's rewards do not depend on the picture's orientation, which is what
declaring the moves promises).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pixelpilot.core.symmetry import NUM_TRANSFORMS, declared_action_table, dihedral
from pixelpilot.replay.buffer import Batch

Augment = Callable[[Batch], Batch]


def augment_batch(batch: Batch, perm: np.ndarray, rng: np.random.Generator) -> Batch:
    """``batch`` with sample i turned by a random transform k[i]: observations and next observations
    by :func:`dihedral`, actions by ``perm[k[i], a]``."""
    k = rng.integers(0, NUM_TRANSFORMS, size=len(batch.actions))
    return batch._replace(obs=dihedral(batch.obs, k), next_obs=dihedral(batch.next_obs, k),
                          actions=perm[k, batch.actions])


def symmetry_augment(envs, rng: np.random.Generator, env_id: str = "the env") -> Augment:
    """The augmentation for ``envs`` (a vector env), or a one-line error naming what is missing."""
    perm = declared_action_table(envs, "agent.symmetry_augment", env_id)
    return lambda batch: augment_batch(batch, perm, rng)


__all__ = ["Augment", "augment_batch", "symmetry_augment"]
