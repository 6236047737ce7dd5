"""A baseline of the navigation world that reads its ground truth (no learner code).

:func:`shortest_path_action` takes, from a cell, the move that lowers the free-path distance to the
goal the most (BFS over the layout's free cells, :func:`~pixelpilot.worlds.navigation.layout.goal_distances`;
ties go to the lowest action index): an optimal policy for paper 001's Table 1 rewards.
:func:`shortest_path_guide` offers it as a training guide (env metadata ``pixelpilot.guides``, the
config's ``guide: {policy: shortest_path}``) for every sub-env of the native batch or of a
``SyncVectorEnv`` of single envs, or (as a tensor on its device) of the torch batch.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.navigation.layout import goal_distances


def shortest_path_action(dist: np.ndarray, pos, moves: np.ndarray) -> int:
    """The move whose next cell is nearest the goal in ``dist`` ([G, G] moves to the goal, blocked
    and unreachable cells G*G); a move off the grid leaves the agent where it is."""
    g = dist.shape[0]
    nxt = np.asarray(pos, dtype=np.int64)[None, :] + moves
    inside = ((nxt >= 0) & (nxt < g)).all(axis=1)
    nxt = np.where(inside[:, None], nxt, np.asarray(pos)[None, :])
    return int(np.argmin(dist[nxt[:, 0], nxt[:, 1]]))


def _distances(cache: dict, key, blocked: np.ndarray, goal, moves: np.ndarray) -> np.ndarray:
    if key not in cache:
        if len(cache) > 4096:
            cache.clear()
        cache[key] = goal_distances(blocked, tuple(int(x) for x in goal), moves)
    return cache[key]


def shortest_path_guide(envs) -> Callable[[], np.ndarray]:
    """Guide factory (pixelpilot.training.guide): the shortest-path move of every sub-env."""
    base = getattr(envs, "unwrapped", envs)
    if callable(getattr(base, "shortest_path_actions", None)):  # the torch batch: on its device, from its
        return base.shortest_path_actions                        # layouts' distances (torch_env.py)
    cache: dict = {}
    if hasattr(base, "_blocked"):                       # the native batch (NavigationVectorEnv)
        moves = base.s.moves

        def batch() -> np.ndarray:
            return np.array([shortest_path_action(
                _distances(cache, (int(base._seed[i]), tuple(base._goal[i]), base._blocked[i].tobytes()),
                           base._blocked[i], base._goal[i], moves), base._pos[i], moves)
                for i in range(base.num_envs)], dtype=np.int64)
        return batch
    subs = [e.unwrapped for e in getattr(base, "envs", [])]
    if not subs or not all(hasattr(e, "layout") for e in subs):
        raise PixelpilotError("the shortest_path guide reads each sub-env's layout; use env.vectorization "
                              "native or sync")

    def each() -> np.ndarray:
        return np.array([shortest_path_action(
            _distances(cache, (int(e.layout.seed), tuple(e.layout.goal), e.layout.blocked.tobytes()),
                       e.layout.blocked, e.layout.goal, e.s.moves), e.pos, e.s.moves) for e in subs], dtype=np.int64)
    return each


__all__ = ["shortest_path_action", "shortest_path_guide"]
