"""Seeds of a vector env's sub-envs, as gymnasium's SyncVectorEnv derives them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.utils import seeding


def vector_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """None -> no new seeds; an int s -> s, s+1, ..., s+n-1; a sequence -> itself (n of them)."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for {n} envs; give one seed per env or a single int")
    return seeds


def rngs_for(seed: int | Sequence[int | None] | None, rngs: list) -> list:
    """``rngs`` with the seeded sub-envs' generators replaced (None seeds keep theirs)."""
    return [seeding.np_random(s)[0] if s is not None or r is None else r
            for s, r in zip(vector_seeds(seed, len(rngs)), rngs)]
