"""The navigation world's shortest-path guide: optimal moves, the same on the native batch and on
single envs, and usable as a training guide."""

import gymnasium as gym
import numpy as np

import pixelpilot  # noqa: F401  (registers the worlds)
from pixelpilot.worlds.navigation.baselines import shortest_path_action, shortest_path_guide
from pixelpilot.worlds.navigation.env import MOVES4
from pixelpilot.worlds.navigation.layout import goal_distances, shortest_path

KW = dict(size=16, grid=8, obstacles=[2, 4], obstacle_cells=[1, 2], min_goal_distance=3, max_steps=32)


def test_the_action_walks_down_the_distance_field_and_stays_off_the_grid_edge():
    blocked = np.zeros((4, 4), bool)
    blocked[1, 1:3] = True
    dist = goal_distances(blocked, (2, 2), MOVES4)
    assert shortest_path_action(dist, (0, 2), MOVES4) == 3          # right, then down round the wall
    assert shortest_path_action(dist, (3, 2), MOVES4) == 0          # up into the goal
    assert shortest_path_action(np.zeros((2, 2), int), (0, 0), MOVES4) == 0   # ties: the lowest index


def test_the_guide_reaches_every_goal_in_the_fewest_moves_on_the_batch_and_on_single_envs():
    native = gym.make_vec("pixelpilot/Navigation-v0", num_envs=8, vectorization_mode="vector_entry_point", **KW)
    sync = gym.make_vec("pixelpilot/Navigation-v0", num_envs=8, vectorization_mode="sync", **KW)
    for envs in (native, sync):
        envs.reset(seed=5)
        act = shortest_path_guide(envs)
        base = envs.unwrapped
        if hasattr(base, "_blocked"):
            optimal = [shortest_path(base._blocked[i], tuple(base._pos[i]), tuple(base._goal[i])) for i in range(8)]
        else:
            optimal = [shortest_path(e.unwrapped.layout.blocked, e.unwrapped.pos, tuple(e.unwrapped.layout.goal))
                       for e in base.envs]
        steps = np.zeros(8, int)
        done = np.zeros(8, bool)
        success = np.zeros(8, bool)
        for _ in range(32):
            _, _, term, trunc, info = envs.step(act())
            steps += ~done
            success |= info["is_success"] & ~done
            done |= term | trunc
            if done.all():
                break
        assert success.all() and steps.tolist() == optimal
        envs.close()
