"""The eight symmetries of a square picture (the dihedral group D4) and what they do to grid moves.

Transform ``k`` in 0..7 turns an image by ``90 * (k % 4)`` degrees (``rot90``: from the rows' axis
towards the columns'), then mirrors it left to right if ``k >= 4``. :func:`dihedral` applies one per
image of a batch (numpy or torch, [..., S, S]); :func:`turn_move` says where a move (dy, dx) in image
coordinates (rows down, columns right) goes under the same transform, and
:func:`action_permutations` turns a world's list of moves into the table ``perm[k, a]``: the action
that does in the transformed picture what action ``a`` does in the original.

A world whose dynamics and rewards look the same in every turned or mirrored picture (the navigation
world's grid with walls all round does) declares its moves in ``metadata[MOVES_KEY]``: one (dy, dx)
per action, (0, 0) for an action that moves nothing. A DQN may then train on transitions turned and
mirrored (``agent.symmetry_augment``): each transition it stored stands for eight.

A world that looks the same under some of the eight only (a street scene mirrored left to right is
another street scene; turned a quarter, the sky is at the side) declares those instead, in
``metadata[SYMMETRIES_KEY]``: ``{k: (the action that a becomes, for each action a), ...}`` for each
transform ``k`` besides the identity (the drone world: ``{4: ...}``, left <-> right and rotate_left <->
rotate_right). :func:`declared_action_table` reads either declaration into an :class:`ActionTable`:
the transforms (identity first) and one row of the action table per transform. Dict observations are
turned key by key: every key must be an image, or a vector the world declares unchanged by its
transforms in ``metadata[INVARIANT_KEY]`` (the drone's rangefinder reading: a mirrored street is as far
away), which is then left as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import env_metadata

# env metadata: ((dy, dx), ...) per action, the move it makes on the picture's grid (symmetry above)
MOVES_KEY = "pixelpilot.action_moves"
# env metadata: {transform k: (image of action a, for each a), ...} for the transforms besides the
# identity under which the world looks the same (for worlds without grid moves; see above)
SYMMETRIES_KEY = "pixelpilot.action_symmetries"
# env metadata: (observation key, ...) of vectors the declared transforms leave as they are
INVARIANT_KEY = "pixelpilot.symmetry_invariant_keys"
NUM_TRANSFORMS = 8


class ActionTable(NamedTuple):
    """The transforms a world is symmetric under and what each does to its actions: ``perm[j, a]`` is
    the action that does in the picture turned by ``transforms[j]`` what ``a`` does in the original."""

    transforms: np.ndarray   # [T] int64 in 0..7, the identity (0) first
    perm: np.ndarray         # [T, n_actions] int64
    still: frozenset = frozenset()   # dict keys the transforms leave as they are (INVARIANT_KEY)


def turn(x: Any, k: int) -> Any:
    """Every image of ``x`` [..., S, S] (numpy or torch) under the one transform ``k``."""
    if isinstance(x, np.ndarray):
        y = np.rot90(x, k % 4, axes=(-2, -1))
        return np.flip(y, axis=-1) if k >= 4 else y
    import torch

    # rot90 from flips and a transpose (torch.rot90 has no ONNX export): one quarter = flip the
    # columns, then transpose; three = transpose, then flip the columns
    r = k % 4
    if r == 1:
        y = torch.flip(x, dims=(-1,)).transpose(-2, -1)
    elif r == 2:
        y = torch.flip(x, dims=(-2, -1))
    elif r == 3:
        y = torch.flip(x.transpose(-2, -1), dims=(-1,))
    else:
        y = x
    return torch.flip(y, dims=(-1,)) if k >= 4 else y


def dihedral(x: Any, k: Any, still: Any = ()) -> Any:
    """Image ``x[i]`` of a batch [N, ..., H, W] under transform ``k[i]`` (numpy array or torch tensor,
    the same kind as ``x``, or a dict of them, each turned so but the keys in ``still``, kept as they
    are); a new array, ``x`` is left as it was. Quarter turns (odd ``k % 4``) need square images."""
    if isinstance(x, dict):
        return {key: (v if key in still else dihedral(v, k)) for key, v in x.items()}
    ks = np.asarray(k.cpu().numpy() if hasattr(k, "cpu") else k).reshape(-1)   # on the host, once
    present = np.unique(ks)
    if x.shape[-1] != x.shape[-2] and (present % 2).any():
        raise ValueError(f"quarter turns need square images, got {tuple(x.shape[-2:])}")
    if isinstance(x, np.ndarray):
        out, mask = x.copy(), lambda sel: sel
    else:
        import torch

        out = x.clone()
        mask = lambda sel: torch.from_numpy(sel).to(x.device)  # noqa: E731
    for j in present:
        if j != 0:
            sel = mask(ks == j)
            out[sel] = turn(x[sel], int(j))
    return out


def turn_move(move: Sequence[int], k: int) -> tuple[int, int]:
    """Where the move (dy, dx) points in the picture turned by transform ``k``."""
    dy, dx = int(move[0]), int(move[1])
    for _ in range(k % 4):  # rot90: the pixel at (y, x) goes to (S - 1 - x, y)
        dy, dx = -dx, dy
    return (dy, -dx) if k >= 4 else (dy, dx)


def action_permutations(moves: Sequence[Sequence[int]]) -> np.ndarray:
    """[8, n_actions] int64: ``perm[k, a]`` is the action whose move is action ``a``'s move turned by
    transform ``k``. Raises ValueError when the moves are not closed under the eight transforms (a
    world with moves up and right but not down and left has no such table) or two actions share a move."""
    moves = [(int(m[0]), int(m[1])) for m in moves]
    index = {m: a for a, m in enumerate(moves)}
    if len(index) != len(moves):
        raise ValueError(f"two actions make the same move in {moves}: the turned action is ambiguous")
    perm = np.empty((NUM_TRANSFORMS, len(moves)), dtype=np.int64)
    for k in range(NUM_TRANSFORMS):
        for a, m in enumerate(moves):
            turned = turn_move(m, k)
            if turned not in index:
                raise ValueError(f"the moves {moves} are not closed under rotation and mirroring "
                                 f"({m} turns into {turned}, which no action makes)")
            perm[k, a] = index[turned]
    return perm


def declared_action_table(env: Any, setting: str, env_id: str = "the env") -> ActionTable:
    """The :class:`ActionTable` of ``env`` (single, wrapped or vector) from its declared moves (all
    eight transforms) or symmetries (those it names), checked against its spaces; a one-line
    PixelpilotError naming ``setting`` when it cannot have one."""
    import gymnasium as gym

    fix = f"set {setting}: false"
    moves = env_metadata(env, MOVES_KEY).get(MOVES_KEY)
    declared = env_metadata(env, SYMMETRIES_KEY).get(SYMMETRIES_KEY)
    if moves is None and declared is None:
        raise PixelpilotError(f"{setting}: {env_id} does not declare the moves of its actions "
                              f"(metadata[{MOVES_KEY!r}]) or its symmetries (metadata[{SYMMETRIES_KEY!r}]), "
                              f"so a turned picture has no turned action; {fix}")
    actions = getattr(env, "single_action_space", env.action_space)
    if not isinstance(actions, gym.spaces.Discrete):
        raise PixelpilotError(f"{setting} needs a Discrete action space, {env_id} has {actions}; {fix}")
    n = int(actions.n)
    if moves is not None:
        try:
            table = ActionTable(np.arange(NUM_TRANSFORMS), action_permutations(moves))
        except ValueError as exc:
            raise PixelpilotError(f"{setting}: {env_id}: {exc}; {fix}") from None
    else:
        table = _symmetry_table(declared, n, f"{setting}: {env_id}: metadata[{SYMMETRIES_KEY!r}]")
    if table.perm.shape[1] != n:
        raise PixelpilotError(f"{setting}: {env_id} declares {table.perm.shape[1]} moves for the action space "
                              f"{actions}; fix metadata[{MOVES_KEY!r}] or {fix}")
    space = getattr(env, "single_observation_space", env.observation_space)
    spaces = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"": space}
    invariant = env_metadata(env, INVARIANT_KEY).get(INVARIANT_KEY) or ()
    if isinstance(invariant, str) or not all(isinstance(k, str) for k in invariant):
        raise PixelpilotError(f"{setting}: {env_id}'s metadata[{INVARIANT_KEY!r}] must list observation keys, "
                              f"got {invariant!r}")
    still = frozenset(k for k in invariant if k in spaces and k)
    table = table._replace(still=still)
    quarter = bool((table.transforms % 2).any())
    for key, sub in spaces.items():
        what = f"{env_id}'s {key!r}" if key else env_id
        if key in still:
            continue
        if not isinstance(sub, gym.spaces.Box) or len(sub.shape) < 2:
            raise PixelpilotError(f"{setting} needs image observations (or vectors the world declares unchanged "
                                  f"by its transforms), {what} is {sub}; {fix}")
        if quarter and sub.shape[-1] != sub.shape[-2]:
            raise PixelpilotError(f"{setting} turns pictures a quarter, which needs square images; "
                                  f"{what} is {sub.shape}; {fix}")
    return table


def _symmetry_table(declared: Any, n: int, where: str) -> ActionTable:
    """The :class:`ActionTable` of a ``SYMMETRIES_KEY`` declaration (see the module's docstring)."""
    if not isinstance(declared, dict) or not declared:
        raise PixelpilotError(f"{where} must map transforms 1..7 to action tables, got {declared!r}")
    transforms, rows = [0], [list(range(n))]
    for k, row in sorted(declared.items()):
        if not isinstance(k, (int, np.integer)) or not 1 <= int(k) < NUM_TRANSFORMS:
            raise PixelpilotError(f"{where}: transform {k!r} is not one of 1..7")
        if sorted(int(a) for a in row) != list(range(n)):
            raise PixelpilotError(f"{where}: transform {k}'s table {tuple(row)} is not a permutation of the "
                                  f"{n} actions")
        transforms.append(int(k))
        rows.append([int(a) for a in row])
    return ActionTable(np.array(transforms, dtype=np.int64), np.array(rows, dtype=np.int64))


__all__ = ["INVARIANT_KEY", "MOVES_KEY", "NUM_TRANSFORMS", "SYMMETRIES_KEY", "ActionTable", "action_permutations", "declared_action_table", "dihedral", "turn", "turn_move"]
