"""The check every world's ``step`` makes of the action it is given: an integer of its Discrete space,
or one line naming the env, the action and the range (a negative index would otherwise wrap around a
world's table of moves and play a move nobody asked for)."""

from __future__ import annotations

import numpy as np

from pixelpilot.core.errors import PixelpilotError


def discrete_action(env: str, action, n: int) -> int:
    """``action`` as an int in 0..n-1."""
    try:
        a = int(action)
    except (TypeError, ValueError):
        a = -1
    if not 0 <= a < n or a != action:
        raise PixelpilotError(f"{env} action {action!r} is invalid; pass an integer in 0..{n - 1}")
    return a


def discrete_actions(env: str, actions, n: int, num_envs: int) -> np.ndarray:
    """A vector env's ``actions`` as ``num_envs`` int64s, each in 0..n-1."""
    bad = PixelpilotError(f"{env} actions {actions!r} are invalid; pass {num_envs} integers in 0..{n - 1}")
    try:
        given = np.asarray(actions, dtype=np.float64).reshape(num_envs)
    except (TypeError, ValueError):
        raise bad from None
    a = given.astype(np.int64)
    if not np.array_equal(a, given) or ((a < 0) | (a >= n)).any():
        raise bad
    return a


__all__ = ["discrete_action", "discrete_actions"]
