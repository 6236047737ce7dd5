"""A world's own reward and end rules applied to dreamed frames (``dream.outcomes: world``), for the
worlds that declare them: the learned frame model draws the next frame, the rules give the reward and
the termination of the move, and check the drawn frame against where the rules put the agent.

The learned heads (dreams/world_model.py) must learn a -300 crash and a +25 goal from a few hundred
rows, and read them off a dreamed frame; in navigation they do worse than predicting the mean reward
(docs/experiments/learners.md). A world whose frame shows its whole state can instead state its rules
on the frame: navigation's frame is its layout (paper 001, section 3), parsed by colour as the layout
dreams parse theirs (dreams/parse.py). The rules are the env's own (``NavigationConfig``: Table 1
rewards, the wall rule, the shaping term of the training env's kwargs), not a second copy of them.

A dreamed transition is ``valid`` when its next frame shows the state the rules reach: a frame that
has lost its agent or goal, or moved the agent elsewhere, is the model erring; its rollout ends there
(truncated), so dreams last only as long as the model stays right. An end (crash or goal) is valid
whatever the frame shows: nothing is bootstrapped from it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.dreams.parse import parse_frame
from pixelpilot.worlds.navigation.env import NavigationConfig
from pixelpilot.worlds.navigation.layout import goal_distances


class Outcomes(NamedTuple):
    rewards: np.ndarray      # float32 [B]: the world's reward for the move
    terminated: np.ndarray   # bool [B]
    valid: np.ndarray        # bool [B]: the dreamed next frame shows the state the rules reach


Rules = Callable[[np.ndarray, np.ndarray, np.ndarray], Outcomes]   # frames, actions, next frames -> Outcomes


class NavigationRules:
    """``pixelpilot/Navigation-v0``'s step rules on parsed frames (worlds/navigation/env.py ``step``)."""

    def __init__(self, kwargs: dict):
        self.s = NavigationConfig.from_kwargs(dict(kwargs))
        self.spec = self.s.spec

    def __call__(self, frames: np.ndarray, actions: np.ndarray, next_frames: np.ndarray) -> Outcomes:
        n = len(actions)
        rewards, terminated, valid = np.zeros(n, np.float32), np.zeros(n, bool), np.zeros(n, bool)
        g = self.spec.grid
        for i in range(n):
            now = parse_frame(frames[i], self.spec)
            if not now.ok:   # a start that does not parse (a dreamed frame gone wrong): no move to score
                continue
            lay = now.layout
            (r0, c0), (dr, dc) = lay.start, self.s.moves[int(actions[i])]
            r, c = r0 + int(dr), c0 + int(dc)
            collision = False
            if not (0 <= r < g and 0 <= c < g):
                collision = self.s.wall == "collide"
                r, c = r0, c0
            collision = collision or bool(lay.blocked[r, c])
            success = not collision and (r, c) == tuple(lay.goal)
            base = self.s.collision_reward if collision else self.s.goal_reward if success else self.s.move_reward
            terminated[i] = collision or success
            rewards[i] = base
            if self.s.shaping:
                d = goal_distances(lay.blocked, tuple(lay.goal), self.s.moves)
                rewards[i] = base + float(self.s.shaping_term(d[r0, c0], d[r, c], terminated[i]))
            if terminated[i]:
                valid[i] = True
                continue
            nxt = parse_frame(next_frames[i], self.spec)
            valid[i] = nxt.ok and nxt.layout.start == (r, c) and nxt.layout.goal == lay.goal
        return Outcomes(rewards, terminated, valid)


# env id -> its rules, built from the training env's kwargs
WORLD_RULES: dict[str, Callable[[dict], Rules]] = {"pixelpilot/Navigation-v0": NavigationRules}


def world_rules(env_id: str, kwargs: dict) -> Rules:
    """The rules ``env_id`` declares, or one line saying which worlds declare them."""
    if env_id not in WORLD_RULES:
        raise PixelpilotError(f"dream.outcomes=world: {env_id} declares no reward and end rules (worlds that do: "
                              f"{', '.join(WORLD_RULES)}); use dream.outcomes=learned")
    return WORLD_RULES[env_id](kwargs)


__all__ = ["NavigationRules", "Outcomes", "Rules", "WORLD_RULES", "world_rules"]
