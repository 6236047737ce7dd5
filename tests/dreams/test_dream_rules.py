"""A world's rules on dreamed frames (dreams/rules.py): navigation's rules give the env's own reward
and end for every move from real frames, find a real next frame right and a wrong one wrong; rollouts
with rules end where the frame goes wrong; a world without rules is refused in one line."""

from __future__ import annotations

import numpy as np
import pytest

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.dreams.imagine import Starts, imagine
from pixelpilot.dreams.rules import NavigationRules, world_rules
from pixelpilot.dreams.world_model import Prediction
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.worlds.navigation.env import NavigationEnv

KWARGS = {"size": 16, "grid": 8, "actions": 4, "obstacles": [2, 4], "obstacle_cells": [1, 2], "min_goal_distance": 3,
          "max_steps": 32, "shaping": 10.0, "shaping_gamma": 0.9}   # configs/navigation.yaml's training env


def test_navigation_rules_give_the_envs_reward_and_end_for_every_move_and_check_the_next_frame():
    rules = NavigationRules(KWARGS)
    checked = ends = 0
    for seed in range(12):
        for action in range(4):
            env = NavigationEnv(**KWARGS)
            obs, _ = env.reset(seed=seed)
            for _ in range(6):   # walk a few moves, then try each action from there
                nxt, reward, terminated, truncated, _ = env.step(action)
                out = rules(obs[None], np.array([action]), nxt[None])
                assert out.rewards[0] == pytest.approx(reward, abs=1e-4)
                assert out.terminated[0] == terminated
                assert out.valid[0]                 # the real next frame is the state the rules reach
                checked += 1
                ends += int(terminated)
                if not terminated:
                    wrong = nxt.copy()
                    wrong[2] = 0                    # the agent (blue) gone from the frame
                    assert not rules(obs[None], np.array([action]), wrong[None]).valid[0]
                    stay = obs.copy()               # the agent left where it was: wrong unless the move was blocked
                    moved = not np.array_equal(nxt, obs)
                    assert rules(obs[None], np.array([action]), stay[None]).valid[0] == (not moved)
                if terminated or truncated:
                    break
                obs = nxt
    assert checked > 150 and ends >= 10           # some of them ends


class Copying:
    """A 'world model' that predicts nothing moves (reward 0, no end): its heads are never read here."""

    def predict(self, context, actions):
        n = len(actions)
        return Prediction(context[:, -1].copy(), np.zeros(n, np.float32), np.zeros(n, bool))


def test_rollouts_under_the_rules_end_truncated_at_the_first_wrong_frame_and_take_the_rules_reward():
    env = NavigationEnv(**KWARGS)
    obs, _ = env.reset(seed=3)
    rules = NavigationRules(KWARGS)
    # which moves from the start change the frame (the copying model gets those wrong)
    moves = [a for a in range(4) if not rules(obs[None], np.array([a]), obs[None]).valid[0]]
    assert moves
    a = moves[0]
    space = env.observation_space
    dreams = ReplayBuffer(space, ReplaySettings(64, 2), verbose=False)
    start = Starts(np.stack([obs, obs]), np.stack([obs, obs])[:, None], np.array([0, 1]))
    stored = imagine(Copying(), lambda o: np.full(len(o), a), start, 5, dreams, rules)
    assert stored == 2                              # one transition each, then the wrong frame ends it
    want = rules(obs[None], np.array([a]), obs[None])
    for i in range(2):
        slot = np.flatnonzero(dreams.valid[i])
        assert len(slot) == 1 and dreams.ended[i, slot[0]] and not dreams.terminated[i, slot[0]]   # truncated
        assert dreams.rewards[i, slot[0]] == pytest.approx(want.rewards[0])


def test_a_world_without_rules_is_refused_in_one_line():
    with pytest.raises(PixelpilotError, match="CartPole-v1 declares no reward and end rules") as err:
        world_rules("CartPole-v1", {})
    assert "\n" not in str(err.value)
