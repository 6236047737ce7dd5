"""Driving-v0: gymnasium's checker, spaces, the r_speed polynomial on a straight drive, determinism,
declared metrics and one-line argument errors."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds  # noqa: F401  (registers the envs)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import declared_metrics
from pixelpilot.worlds.driving.env import REWARD_TERMS, DrivingEnv, speed_reward

SMALL = dict(size=32, lidar_channels=4, lidar_azimuth=90)


@pytest.mark.parametrize("flat", [False, True])
def test_check_env(flat):
    env = gym.make("pixelpilot/Driving-v0", flat=flat, render_mode="rgb_array", **SMALL)
    check_env(env.unwrapped)
    env.reset(seed=0)
    assert env.render().shape == (256, 256, 3)
    env.close()


def test_spaces_and_infos():
    env = DrivingEnv(**SMALL)
    obs, info = env.reset(seed=0)
    assert env.action_space.n == 6
    assert obs["lidar"].shape == (3, 32, 32) and obs["camera"].shape == (9, 32, 32)
    assert obs["lidar"].dtype == np.uint8 and obs["camera"].dtype == np.uint8
    obs, r, term, trunc, info = env.step(1)
    for key in ("collision", "off_road", "speed_kmh", "route_completion", *REWARD_TERMS):
        assert key in info
    total = -200 * info["r_col"] + sum(info[k] for k in REWARD_TERMS[1:])
    assert r == pytest.approx(total)
    names = {m.name for m in declared_metrics(env)}
    assert names == {"collision_rate", "off_road_rate", "mean_speed_kmh", "route_completion", "aeb_step_share"}
    flat = DrivingEnv(flat=True, **SMALL)
    fobs, _ = flat.reset(seed=0)
    assert fobs.shape == (12, 32, 32)
    np.testing.assert_array_equal(fobs[:3], DrivingEnv(**SMALL).reset(seed=0)[0]["lidar"])   # LiDAR first
    env.close()
    flat.close()


def test_speed_polynomial_peaks_near_34_kmh():
    v = np.linspace(0, 80, 8001)
    assert v[np.argmax(speed_reward(v))] == pytest.approx(34.3, abs=0.05)
    assert speed_reward(0.0) == -1.0
    assert speed_reward(34.3) == pytest.approx(-0.0017 * 34.3 ** 2 + 0.1167 * 34.3 - 1)


def test_a_speed_limit_bends_r_speed_down_above_it_and_leaves_it_below():
    v = np.linspace(0, 80, 801)
    paper = speed_reward(v)
    capped = speed_reward(v, 30.0, 0.2)
    below = v <= 30.0
    np.testing.assert_array_equal(capped[below], paper[below])
    at = -0.0017 * 900 + 0.1167 * 30 - 1
    assert speed_reward(45.0, 30.0, 0.2) == pytest.approx(at - 0.2 * 15)
    assert np.all(np.diff(capped[~below]) < 0)               # only falls above the limit
    assert np.all(capped[~below] < paper[~below])            # and always pays less than the paper there
    assert speed_reward(45.0) > 0.8                          # the paper's polynomial pays for speeding


def test_the_speed_limit_reaches_the_step_reward():
    common = dict(size=32, lidar_channels=2, lidar_azimuth=16, curves=False, junctions=False, parked_cars=False,
                  vehicles=0, pedestrians=0, initial_speed_kmh=45.0, start_lane=0)
    paper, limited = DrivingEnv(**common), DrivingEnv(**common, speed_limit_kmh=34.3)
    paper.reset(seed=1)
    limited.reset(seed=1)
    _, _, _, _, ip = paper.step(1)
    _, _, _, _, il = limited.step(1)
    assert ip["speed_kmh"] == pytest.approx(il["speed_kmh"])
    assert ip["r_speed"] > 2.0 and il["r_speed"] < -1.0      # three frames at ~45 km/h: +0.8 each vs < -1
    for e in (paper, limited):
        e.close()


def test_straight_drive_earns_r_speed_as_the_polynomial_says():
    env = DrivingEnv(size=32, lidar_channels=2, lidar_azimuth=16, curves=False, junctions=False,
                     parked_cars=False, vehicles=0, pedestrians=0, initial_speed_kmh=20.0, start_lane=0)
    _, info = env.reset(seed=1)
    dt = 0.05
    v = 20.0 / 3.6
    for _ in range(3):               # the reset holds still: no throttle, no brake, rolling and drag
        v = v + dt * (-0.1 - 0.0022 * v * v)
    assert info["speed_kmh"] == pytest.approx(v * 3.6)
    for _ in range(6):
        _, r, term, trunc, info = env.step(1)  # 60 % throttle, no steer
        expected = 0.0
        for _ in range(3):
            v = v + dt * (3.5 * 0.6 - 0.1 - 0.0022 * v * v)
            kmh = 3.6 * v
            expected += -0.0017 * kmh ** 2 + 0.1167 * kmh - 1
        assert info["r_speed"] == pytest.approx(expected, rel=1e-9)
        assert info["speed_kmh"] == pytest.approx(v * 3.6)
        assert info["r_steer"] == 0.0 and info["r_cont"] == pytest.approx(0.3) and info["r_col"] == 0.0
        assert info["r_proxi"] == pytest.approx(0.75)    # the road ahead is clear: +0.25 per frame
        assert not term and not info["off_road"]
    _, r, _, _, info = env.step(4)   # 50 % left steer
    assert info["r_steer"] == pytest.approx(-3 * 0.25)
    env.close()


def test_same_seed_same_observations_other_seed_other_road():
    a, b = DrivingEnv(**SMALL), DrivingEnv(**SMALL)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for action in (1, 1, 2, 0, 5, 1):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        oa, ra, *_ = a.step(action)
        ob, rb, *_ = b.step(action)
        assert ra == rb
    oc, _ = DrivingEnv(**SMALL).reset(seed=8)
    assert not np.array_equal(oc["camera"], a.reset(seed=7)[0]["camera"])
    a.close()
    b.close()


@pytest.mark.parametrize("camera", ["semantic", "rgb"])
def test_lidar_on_a_worker_thread_gives_the_same_observations(camera):
    """The scan runs beside the render by default; in turn (``lidar_thread=False``) every frame is the same."""
    kw = dict(SMALL, camera=camera, lidar_noise=0.1)
    a, b = DrivingEnv(**kw), DrivingEnv(**kw, lidar_thread=False)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    for action in (1, 1, 3, 1, 0, 4, 1):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        oa, ra, *_ = a.step(action)
        ob, rb, *_ = b.step(action)
        assert ra == rb
    assert oa["lidar"].any()
    a.close()
    b.close()


def test_speedometer_adds_the_ego_speed_as_a_key():
    env = DrivingEnv(**SMALL, speedometer=True)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=2)
    assert set(obs) == {"lidar", "camera", "speed"} and obs["speed"].dtype == np.float32
    for _ in range(8):
        obs, _, _, _, info = env.step(1)
    assert info["speed_kmh"] > 5.0
    assert obs["speed"][0] == pytest.approx(info["speed_kmh"] / 100.0, rel=1e-6)
    env.close()


def test_episode_truncates_at_500_frames():
    env = DrivingEnv(size=16, lidar_channels=1, lidar_azimuth=8, vehicles=0, pedestrians=0, max_frames=12)
    env.reset(seed=0)
    ends = [env.step(0)[3] for _ in range(4)]
    assert ends == [False, False, False, True]   # 4 steps x 3 frames = 12 frames
    with pytest.raises(gym.error.ResetNeeded):
        env.step(0)
    env.close()


@pytest.mark.parametrize("kwargs, name", [
    ({"sizee": 64}, "sizee"),
    ({"size": 8}, "size"),
    ({"camera": "depth"}, "camera"),
    ({"vehicles": -1}, "vehicles"),
    ({"lidar_range": 0}, "lidar_range"),
    ({"start_lane": 2, "lanes_forward": 2}, "start_lane"),
    ({"flat": "yes"}, "flat"),
    ({"lidar_thread": 1}, "lidar_thread"),
    ({"speedometer": True, "flat": True}, "speedometer"),
    # the AEB's settings (issue 43): a bad one is refused before any scene is built
    ({"aeb": "yes"}, "aeb"),
    ({"aeb_penalty": 1.0}, "aeb_penalty"),
    ({"aeb_penalty": True}, "aeb_penalty"),
    ({"aeb_decel": 0.0}, "aeb_decel"),
    ({"aeb_range": -5.0}, "aeb_range"),
    ({"aeb_reaction_s": -0.1}, "aeb_reaction_s"),
    ({"aeb_margin_m": -1.0}, "aeb_margin_m"),
    ({"aeb_penalti": -1.0}, "aeb_penalti"),
])
def test_bad_kwargs_are_one_line_errors(kwargs, name):
    with pytest.raises(PixelpilotError) as err:
        gym.make("pixelpilot/Driving-v0", **kwargs)
    msg = str(err.value)
    assert name in msg and "\n" not in msg and ("pass" in msg or "use one of" in msg)


def test_traffic_does_not_depend_on_the_sensors():
    """The world's motion has its own generator: the same seed drives the same traffic at any resolution."""
    a = DrivingEnv(size=32, lidar_channels=4, lidar_azimuth=90)
    b = DrivingEnv(size=16, lidar_channels=1, lidar_azimuth=8, lidar_noise=0.5, camera="rgb")
    a.reset(seed=3)
    b.reset(seed=3)
    for action in (1, 1, 1, 3, 1, 0, 1, 2):
        ia, ib = a.step(action)[4], b.step(action)[4]
        assert ia["speed_kmh"] == ib["speed_kmh"] and ia["route_completion"] == ib["route_completion"]
    np.testing.assert_array_equal(a.world.traffic.s, b.world.traffic.s)
    np.testing.assert_array_equal(a.world.pedestrians.d, b.world.pedestrians.d)
    a.close()
    b.close()


def test_reaching_the_route_end_truncates_with_success():
    env = DrivingEnv(size=16, lidar_channels=1, lidar_azimuth=8, vehicles=0, pedestrians=0, curves=False,
                     route_length=6.0, initial_speed_kmh=36.0)
    env.reset(seed=0)
    done = []
    for _ in range(10):
        _, _, term, trunc, info = env.step(1)
        done.append((term, trunc, info["is_success"]))
        if term or trunc:
            break
    # at 10 m/s (a little more under throttle) the reset's 3 frames coast 1.5 m, each step adds >= 1.5 m:
    # the 6 m are done after the third step, not before
    assert done[-1] == (False, True, True) and info["route_completion"] == 1.0 and len(done) == 3
    env.close()


def test_progress_off_the_road_does_not_count_toward_the_route():
    env = DrivingEnv(size=16, lidar_channels=1, lidar_azimuth=8, vehicles=0, pedestrians=0, curves=False,
                     junctions=False, parked_cars=False, route_length=200.0, initial_speed_kmh=30.0)
    env.reset(seed=0)
    seen_off, frozen, moved_off = False, None, 0.0
    for k in range(60):
        action = 5 if k < 4 else 2 if k < 7 else 1   # swerve right, turn back a little, drive on beside the road
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
        if info["off_road"]:
            if not seen_off:
                seen_off, frozen, s0 = True, info["route_completion"], env.world.ego_frenet[0]
            else:
                assert info["route_completion"] == frozen     # no credit while off the carriageway
                moved_off = env.world.ego_frenet[0] - s0
                assert not info["is_success"]
    assert seen_off and moved_off > 3.0                      # it did drive on along the road, off it
    env.close()
