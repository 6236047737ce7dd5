"""Robot-v0: the paper's speed rules, gap keeping, the stop rule and its measurements, boxes
from the segmentation render at known positions, the env's checks."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot  # noqa: F401  (registers the envs)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.robot.env import RobotEnv
from pixelpilot.worlds.driving.traffic import IDMParams
from pixelpilot.worlds.robot.motion import (DECELERATE, FORWARD, LEFT, RIGHT, STOP, MotionParams, MotionState,
                                            apply_action, lane_change_safe, lateral_step, longitudinal_accel,
                                            min_stopping_distance, speed_step)
from pixelpilot.worlds.robot.rig import box_heatmap, boxes_from_instances
from pixelpilot.worlds.robot.world import scenario_for_seed

SMALL = dict(cameras=2, camera_width=64, camera_height=32, obs_width=32, obs_height=16, vehicles=2, pedestrians=1)
KINDS = ("hard_brake", "cut_in", "free")


def seeds_of(kind, n):
    return [s for s in range(200) if scenario_for_seed(s, KINDS, 3, 16).kind == kind][:n]


def test_set_speed_moves_5_kmh_per_action_and_stays_in_30_80():
    p = MotionParams()
    st = MotionState(v=50 / 3.6, v_set=50 / 3.6, lane=1)
    seen = []
    for a in [FORWARD] * 8 + [DECELERATE] * 14 + [FORWARD]:
        st = apply_action(st, a, 3, p)
        seen.append(round(st.v_set * 3.6, 6))
    assert seen == [55, 60, 65, 70, 75, 80, 80, 80, 75, 70, 65, 60, 55, 50, 45, 40, 35, 30, 30, 30, 30, 30, 35]
    assert apply_action(st, LEFT, 3, p).lane == 2 and apply_action(st, RIGHT, 3, p).lane == 0
    assert apply_action(MotionState(0, 10, 2), LEFT, 3, p).lane == 2          # no lane beyond the leftmost


def test_stop_brakes_at_the_limit_until_standing_and_forward_does_not_cancel_it():
    p = MotionParams(a_max=6.0)
    st = apply_action(MotionState(v=20.0, v_set=20.0, lane=0), STOP, 2, p)
    dist, dt = 0.0, 0.05
    while st.v > 0:
        st = apply_action(st, FORWARD, 2, p)                                   # still stopping while moving
        assert st.stopping
        a = longitudinal_accel(st, np.inf, 0.0, p)
        assert a == -6.0
        v = speed_step(st, a, dt)
        dist += v * dt
        st.v = v
    assert dist == pytest.approx(float(min_stopping_distance(20.0, 6.0)), rel=0.03)  # 33.3 m
    assert not apply_action(st, FORWARD, 2, p).stopping                      # standing: forward releases


def test_gap_keeping_behind_a_slower_robot_holds_a_safe_gap():
    p = MotionParams()
    st = MotionState(v=80 / 3.6, v_set=80 / 3.6, lane=0)
    gap, v_lead, dt = 60.0, 40 / 3.6, 0.05
    gaps = []
    for _ in range(int(40 / dt)):
        a = longitudinal_accel(st, gap, v_lead, p)
        assert a >= -p.a_max
        st.v = speed_step(st, a, dt)
        gap += (v_lead - st.v) * dt
        gaps.append(gap)
    assert min(gaps) > p.idm.s0                          # never closer than the jam distance
    assert st.v == pytest.approx(v_lead, abs=0.3)        # follows the leader's speed
    assert gaps[-1] == pytest.approx(p.idm.s0 + v_lead * p.idm.time_gap, abs=2.0)   # IDM's gap s0 + v T


def test_lane_changes_need_speed_a_standing_robot_does_not_slide_sideways():
    p, dt = MotionParams(), 0.05
    assert lateral_step(0.0, 3.5, 0.0, dt, p) == 0.0                                   # standing: no move
    assert lateral_step(0.0, 3.5, 30 / 3.6, dt, p) == pytest.approx(p.lateral_speed * dt)   # 30 km/h: full rate
    slow = lateral_step(0.0, -3.5, 1.0, dt, p)                                      # 1 m/s: the heading limit
    assert slow == pytest.approx(-np.tan(np.radians(p.max_heading_deg)) * dt)
    assert lateral_step(3.49, 3.5, 20.0, dt, p) == pytest.approx(0.01)               # never past the lane
    # in the world: stopped, then asked to change lanes, the robot stays in its lane until it moves
    env = RobotEnv(**{**SMALL, "vehicles": 1}, scenarios=["free"], lanes_forward=3, lane_change_check=False)
    env.reset(seed=0, options={"scenario_seed": 3})
    for _ in range(40):
        env.step(STOP)
    w = env.world
    assert w.motion.v == 0.0
    d0, lane0 = w.ego_frenet[1], w.motion.lane
    env.step(LEFT if lane0 < 2 else RIGHT)
    for _ in range(5):
        env.step(STOP)
    assert w.motion.lane != lane0                          # the change is asked for ...
    assert w.ego_frenet[1] == pytest.approx(d0, abs=1e-9)  # ... and waits: no sideways slide at 0 km/h
    env.close()


def test_env_speed_follows_the_set_speed_within_30_80():
    env = RobotEnv(**{**SMALL, "vehicles": 1}, scenarios=["free"], lanes_forward=2, max_frames=1000,
                        route_length=800.0)
    env.reset(seed=0, options={"scenario_seed": 3})
    t = env.world.traffic                                     # the one other robot: far behind, oncoming lane
    t.lane[0], t.d[0], t.s[0], t.cooldown[0] = 2, t.lane_d[2], np.mod(env.world.ego_frenet[0] - 150, t.ring), 1e9
    start = env.world.motion.v_set * 3.6
    speeds, plan = [], [(DECELERATE, 2), (FORWARD, 5), (DECELERATE, 1)]
    expected = start
    for action, presses in plan:
        for _ in range(presses):
            _, _, _, _, info = env.step(action)
            expected = float(np.clip(expected + (5 if action == FORWARD else -5), 30, 80))
            assert info["set_speed_kmh"] == pytest.approx(expected)
        for _ in range(45):                                   # left in the leftmost lane changes nothing
            _, _, _, _, info = env.step(LEFT)
            speeds.append(info["speed_kmh"])
        assert info["speed_kmh"] == pytest.approx(expected, abs=0.5)
    env.close()
    assert all(30 - 1e-6 <= s <= 80 + 1e-6 for s in speeds)


def test_hard_brake_ahead_triggers_the_stop_rule_and_the_distances_are_physical():
    env = RobotEnv(**SMALL)
    found = 0
    for seed in seeds_of("hard_brake", 4):
        env.reset(seed=0, options={"scenario_seed": seed})
        for _ in range(120):
            _, _, term, trunc, info = env.step(FORWARD)
            assert not info["collision"]
            if "braking_distance_m" in info:
                v = info["brake_speed_kmh"] / 3.6
                assert info["brake_speed_kmh"] <= info["hazard_speed_kmh"] + 1e-6
                assert info["braking_distance_m"] >= 0.97 * float(min_stopping_distance(v, 6.0))
                assert info["braking_distance_m"] <= 1.25 * float(min_stopping_distance(v, 6.0)) + 1.0
                assert info["total_stopping_distance_m"] >= info["braking_distance_m"] - 0.5
                found += 1
            if term or trunc:
                break
    env.close()
    assert found >= 3


def test_boxes_from_segmentation_match_objects_at_known_positions():
    env = RobotEnv(cameras=2, camera_width=160, camera_height=80, camera_spacing_deg=0.001, vehicles=1,
                        pedestrians=1, parked_cars=False, curves=False)
    env.reset(seed=0, options={"scenario_seed": 3})
    w = env.world
    # move every actor away, then a pedestrian 12 m ahead of the ego on the camera axis and a robot 25 m
    # ahead 3 m to the left
    d, m = w.data, w.model
    d.mocap_pos[:] = (0, 0, -50)
    yaw, (x, y) = w.ego.yaw, (w.ego.x, w.ego.y)
    fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    cam_x = 0.2 * 4.7
    ped = np.array([x, y]) + fwd * (cam_x + 12.0)
    car = np.array([x, y]) + fwd * (cam_x + 25.0) + left * 3.0
    d.mocap_pos[w.ped_mocap[0]] = (*ped, 0)
    d.mocap_pos[w.car_mocap[0]] = (*car, 0)
    d.mocap_quat[w.car_mocap[0]] = (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))
    mujoco.mj_kinematics(m, d)
    boxes, labels = w.rig[0].boxes(d)
    assert sorted(labels.tolist()) == [1, 2]                   # a person and a robot, nothing else
    f = 40 / np.tan(np.deg2rad(45.0) / 2)                      # focal length in pixels (fovy 45, H 80)
    pb, rb = boxes[labels == 1][0], boxes[labels == 2][0]
    assert pb[0] <= 80 <= pb[2]                                # the person straddles the image centre
    assert (pb[3] - pb[1]) == pytest.approx(f * 1.76 / 12.0, rel=0.25)   # 1.76 m tall at 12 m
    u_car = 80 - f * 3.0 / 25.0                                # 3 m left at 25 m
    assert rb[0] <= u_car <= rb[2]
    env.close()


def test_boxes_from_instances_and_heatmap_exact():
    inst = np.zeros((6, 8), np.int64)
    cls = np.zeros((6, 8), np.int64)
    inst[1:4, 2:5], cls[1:4, 2:5] = 7, 2
    inst[5, 7], cls[5, 7] = 9, 1                               # one pixel: too small to label
    boxes, labels = boxes_from_instances(inst, cls, min_pixels=4, min_side=2)
    assert boxes.tolist() == [[2, 1, 5, 4]] and labels.tolist() == [2]
    heat = box_heatmap(boxes, np.array([0.5]), (6, 8), (3, 4))
    assert heat.tolist() == [[0, 128, 128, 0], [0, 128, 128, 0], [0, 0, 0, 0]]


def test_check_env_and_bad_kwargs():
    env = gym.make("pixelpilot/Robot-v0", **SMALL)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (4, 16, 64) and env.observation_space.contains(obs)
    env.close()
    with pytest.raises(PixelpilotError, match="no argument 'camras'"):
        RobotEnv(camras=8)
    with pytest.raises(PixelpilotError, match="stop_rule"):
        RobotEnv(stop_rule="sometimes")


def test_a_crash_reports_where_the_other_robot_was():
    # a robot alongside in the next lane, and the ego changes lanes into it
    env = RobotEnv(**{**SMALL, "vehicles": 1}, scenarios=["free"], lanes_forward=3, stop_rule="agent",
                        parked_cars=False, lane_change_check=False)
    env.reset(seed=0, options={"scenario_seed": 3})
    w, t = env.world, env.world.traffic
    lane = w.motion.lane
    other = lane + 1 if lane < 2 else lane - 1
    t.lane[0], t.d[0], t.s[0], t.cooldown[0] = other, t.lane_d[other], w.ego_frenet[0] + 0.5, 1e9
    t.v[0] = t.v0[0] = w.motion.v
    info = {}
    for i in range(60):
        _, _, term, trunc, info = env.step((LEFT if other > lane else RIGHT) if i == 0 else FORWARD)
        if term or trunc:
            break
    env.close()
    assert info["collision"] and info["collided_with"] == "vehicle"
    assert abs(info["other_ahead_m"]) < 2.0                                   # alongside, not ahead or behind
    assert np.sign(info["other_lateral_m"]) == (1 if other > lane else -1)    # on the side it moved to
    assert 1.0 < abs(info["other_lateral_m"]) < 3.5 and info["other_speed_kmh"] > 10


def test_lane_change_safety_mobil_criterion_by_hand():
    p, idm, L = MotionParams(), IDMParams(), 4.5
    v = 10 / 3.6
    assert lane_change_safe([], [], [], v, v, L, p, idm)                              # empty lane
    assert not lane_change_safe([1.0], [v], [v], v, v, L, p, idm)                     # alongside: no room
    assert not lane_change_safe([-(L + 1.5)], [v], [v], v, v, L, p, idm)              # 1.5 m bumper gap < 2 m
    # a robot 20 m behind at 50 km/h, the robot at 10 km/h: IDM makes the follower brake at
    # a = 1.5 (1 - (v_f/v0)^4 - (s*/15.5)^2), s* = 2 + 13.9 * 1.5 + 13.9 * 11.1 / (2 sqrt 3) = 67.4 m: -28, clipped to -8
    vf = 50 / 3.6
    s_star = 2.0 + vf * 1.5 + vf * (vf - v) / (2 * np.sqrt(1.5 * 2.0))
    assert idm.a_max * (1 - 1 - (s_star / (20 - L)) ** 2) < -idm.b_max
    assert not lane_change_safe([-20.0], [vf], [vf], v, v, L, p, idm)
    assert lane_change_safe([-80.0], [vf], [vf], v, v, L, p, idm)                      # far enough behind
    assert lane_change_safe([-20.0], [v], [v], v, v, L, p, idm)                        # same speed, 15.5 m gap
    # the robot itself: 12 m behind a standing robot at 50 km/h would need more than b_safe
    assert not lane_change_safe([12.0], [0.0], [v], vf, vf, L, p, idm)
    assert lane_change_safe([12.0], [0.0], [v], vf, vf, L, MotionParams(b_safe=10.0), idm)


def test_a_lane_change_into_a_robot_alongside_is_called_off():
    # the staged side crash above with the check on (the default): the robot stays in its lane
    for check in (True, False):
        env = RobotEnv(**{**SMALL, "vehicles": 1}, scenarios=["free"], lanes_forward=3, stop_rule="agent",
                            parked_cars=False, lane_change_check=check)
        env.reset(seed=0, options={"scenario_seed": 3})
        w, t = env.world, env.world.traffic
        lane, d0 = w.motion.lane, w.ego_frenet[1]
        other = lane + 1 if lane < 2 else lane - 1
        t.lane[0], t.d[0], t.s[0], t.cooldown[0] = other, t.lane_d[other], w.ego_frenet[0] + 0.5, 1e9
        t.v[0] = t.v0[0] = w.motion.v
        collided = False
        for i in range(30):
            _, _, term, trunc, info = env.step((LEFT if other > lane else RIGHT) if i == 0 else FORWARD)
            collided = collided or info["collision"]
            if term or trunc:
                break
        if check:
            assert not collided and w.motion.lane == lane and w.ego_frenet[1] == pytest.approx(d0, abs=0.05)
        else:
            assert collided
        env.close()


def test_the_other_robots_look_like_robots_one_object_each_with_the_cars_contact_box():
    from pixelpilot.worlds.robot.rig import geom_instances

    looks = {}
    for look in ("robot", "car"):
        env = RobotEnv(**{**SMALL, "vehicles": 2}, traffic_look=look)
        env.reset(seed=0)
        m = env.world.model
        cls, inst = geom_instances(m)
        parts = {}
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if name.startswith("car_") and name.endswith("0"):
                parts[name] = (int(cls[g + 1]), int(inst[g + 1]), int(m.geom_conaffinity[g]),
                               tuple(np.round(m.geom_rgba[g, :3], 2)))
        looks[look] = parts
        env.close()
    robot = looks["robot"]
    assert {"car_body0", "car_mast0", "car_head0", "car_wheelfl0"} <= robot.keys() and "car_cabin0" not in robot
    assert {(c, i) for c, i, _, _ in robot.values()} == {(2, 1000)}          # every part: robot 0
    assert [n for n, p in robot.items() if p[2]] == ["car_body0"]            # only the deck collides
    assert robot["car_body0"][3] != looks["car"]["car_body0"][3]             # not a car's colour
    with pytest.raises(PixelpilotError, match="traffic_look"):
        RobotEnv(traffic_look="truck")
