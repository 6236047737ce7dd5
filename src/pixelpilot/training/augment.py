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

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.symmetry import MOVES_KEY, NUM_TRANSFORMS, action_permutations, dihedral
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
    fix = "set agent.symmetry_augment: false"
    moves = (getattr(envs, "metadata", None) or {}).get(MOVES_KEY)
    if moves is None:
        raise PixelpilotError(f"agent.symmetry_augment: {env_id} does not declare the moves of its actions "
                              f"(metadata[{MOVES_KEY!r}]), so a turned picture has no turned action; {fix}")
    space, n = envs.single_observation_space, envs.single_action_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) < 2 or space.shape[-1] != space.shape[-2]:
        raise PixelpilotError(f"agent.symmetry_augment needs square image observations, {env_id} has "
                              f"{space}; {fix}")
    try:
        perm = action_permutations(moves)
    except ValueError as exc:
        raise PixelpilotError(f"agent.symmetry_augment: {env_id}: {exc}; {fix}") from None
    if not isinstance(n, gym.spaces.Discrete) or perm.shape[1] != int(n.n):
        raise PixelpilotError(f"agent.symmetry_augment: {env_id} declares {perm.shape[1]} moves for the "
                              f"action space {n}; fix metadata[{MOVES_KEY!r}] or {fix}")
    return lambda batch: augment_batch(batch, perm, rng)


__all__ = ["Augment", "augment_batch", "symmetry_augment"]
