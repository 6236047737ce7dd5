"""Observation batches: a numpy (or torch) array, or a dict of them (one per sensor), batch axis first.

One set of helpers instead of ``isinstance(obs, dict)`` forks wherever a batch is sliced, stacked,
copied or measured.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Obs = Any  # np.ndarray | dict[str, np.ndarray] (or torch tensors)


def is_dict(obs: Obs) -> bool:
    return isinstance(obs, dict)


def map_obs(fn: Callable[[Any], Any], obs: Obs) -> Obs:
    """``fn`` applied to the array, or to each sensor's array."""
    return {k: fn(v) for k, v in obs.items()} if isinstance(obs, dict) else fn(obs)


def batch_size(obs: Obs) -> int:
    return len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)


def stack(items: Sequence[Obs]) -> Obs:
    """A list of single observations -> one batch."""
    if isinstance(items[0], dict):
        return {k: np.stack([o[k] for o in items]) for k in items[0]}
    return np.stack(items)


def _concatenate(arrays: Sequence[Any]) -> Any:
    if isinstance(arrays[0], np.ndarray):
        return np.concatenate(arrays)
    import torch  # torch tensors (a device batch's observations)

    return torch.cat(list(arrays))


def concat(parts: Sequence[Obs]) -> Obs:
    if isinstance(parts[0], dict):
        return {k: _concatenate([p[k] for p in parts]) for k in parts[0]}
    return _concatenate(parts)


def row(obs: Obs, i: int) -> Obs:
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def take(obs: Obs, rows: Any) -> Obs:
    """Rows (an index array, list or slice) of a batch."""
    return {k: v[rows] for k, v in obs.items()} if isinstance(obs, dict) else obs[rows]


def put(obs: Obs, rows: Any, values: Obs) -> None:
    """``obs[rows] = values``, in place."""
    if isinstance(obs, dict):
        for k in obs:
            obs[k][rows] = values[k]
    else:
        obs[rows] = values


def copy(obs: Obs) -> Obs:
    return map_obs(lambda v: v.copy() if isinstance(v, np.ndarray) else v.clone(), obs)


def expand(obs: Obs) -> Obs:
    """One observation -> a batch of one."""
    return map_obs(lambda v: np.asarray(v)[None], obs)


def nbytes(obs: Obs) -> int:
    return sum(v.nbytes for v in obs.values()) if isinstance(obs, dict) else int(obs.nbytes)
