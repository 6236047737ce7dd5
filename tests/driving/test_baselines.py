"""The scripted lane keeper is an upper reference: it finishes most routes without a crash; the random
policy does not."""

import numpy as np

from pixelpilot.worlds.driving.baselines import LaneKeepingController, RandomPolicy, run_episode
from pixelpilot.worlds.driving.env import DrivingEnv

# the controller reads ground truth only; small sensors keep the test fast (traffic does not depend on them)
FAST = dict(size=16, lidar_channels=1, lidar_azimuth=8)


def test_lane_keeper_completes_most_routes_without_collision():
    env = DrivingEnv(**FAST)
    runs = [run_episode(env, LaneKeepingController(), seed) for seed in range(6)]
    env.close()
    assert sum(r["collision"] for r in runs) == 0
    assert sum(r["off_road"] for r in runs) == 0
    # the others wait behind slower cars or pedestrians on crossings and run out of time
    assert sum(r["route_completion"] >= 0.99 for r in runs) >= 4
    assert np.mean([r["route_completion"] for r in runs]) >= 0.9
    assert np.mean([r["mean_speed_kmh"] for r in runs]) > 20.0


def test_random_policy_does_much_worse():
    env = DrivingEnv(**FAST)
    runs = [run_episode(env, RandomPolicy(seed), seed) for seed in range(2)]
    env.close()
    assert max(r["route_completion"] for r in runs) < 0.6
