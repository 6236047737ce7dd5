"""Crashes, the radar, the proximity lines, leaving the road and pedestrians, set up by hand."""

import numpy as np
import pytest

from pixelpilot.worlds.driving.env import DrivingEnv
from pixelpilot.worlds.driving.traffic import LaneRing, Others, Pedestrians, Traffic
from pixelpilot.worlds.driving.world import on_path, stopping_distance

QUIET = dict(size=48, lidar_channels=2, lidar_azimuth=16, curves=False, junctions=False, parked_cars=False,
             pedestrians=0, start_lane=0)


def _park_car_ahead(env, gap):
    """Puts the one traffic car in the ego's lane, its rear ``gap`` m ahead of the ego's front, standing."""
    w = env.world
    s, d, _ = w.ego_frenet
    t = w.traffic
    t.s[:] = s + 4.7 / 2 + gap + t.length / 2
    t.d[:] = d
    t.lane[:] = 0
    t.v[:] = 0.0
    t.v0[:] = 1e-3                       # wants to stand still
    t.cooldown[:] = 1e9                  # and never changes lanes (MOBIL would move it out of the ego's way)
    w._write_poses()


def test_standing_car_ahead_radar_proximity_and_crash():
    env = DrivingEnv(vehicles=1, **QUIET)
    env.reset(seed=0)
    _park_car_ahead(env, 5.0)
    _, r, term, _, info = env.step(0)    # braking with an obstacle on the centre line: +0.5 per frame
    assert info["r_proxi"] == pytest.approx(1.5) and info["r_radar"] == 0.0
    assert info["radar_m"] == pytest.approx(5.0 - 0.05, abs=0.05)   # the radar sits 5 cm ahead of the bumper
    _, r, term, _, info = env.step(1)    # driving on towards it: -0.5 per frame
    assert info["r_proxi"] == pytest.approx(-1.5)
    _park_car_ahead(env, 2.5)
    _, r, term, _, info = env.step(0)    # closer than 3 m: r_radar -1 per frame
    assert info["r_radar"] == pytest.approx(-3.0) and not term
    for _ in range(40):
        _, r, term, trunc, info = env.step(1)
        if term:
            break
    assert term and not trunc and info["collision"] and info["collided_with"] == "vehicle"
    assert info["r_col"] == 1.0 and r < -195.0
    env.close()


def test_steering_off_the_road_is_reported_and_can_end_the_episode():
    for terminate in (False, True):
        env = DrivingEnv(vehicles=0, initial_speed_kmh=30.0, terminate_off_road=terminate, **QUIET)
        env.reset(seed=0)
        offs, term = [], False
        for _ in range(30):
            _, _, term, trunc, info = env.step(5)   # 50 % right steer from the rightmost lane
            offs.append(info["off_road"])
            if term or trunc:
                break
        assert any(offs) and not offs[0]
        assert term == terminate or info["collision"]
        env.close()


def test_traffic_stops_for_a_pedestrian_in_its_lane():
    t = Traffic(1, LaneRing(d=np.array([-1.75, 1.75]), direction=np.array([1, -1]), width=3.5, ring=1000.0))
    t.s[:], t.lane[:], t.v[:], t.v0[:] = 20.0, 0, 10.0, 10.0
    t.d[:] = -1.75
    ped = Others(s=np.array([60.0]), d=np.array([-1.5]), v_along=np.zeros(1), half_len=np.full(1, 0.3),
                 half_width=np.full(1, 0.3), is_vehicle=np.zeros(1, bool), v0=np.ones(1))
    for _ in range(300):
        t.step(0.05, ped)
    assert t.v[0] < 0.05 and 60.0 - 0.3 - (t.s[0] + t.length / 2) > 1.0


def test_pedestrians_wait_for_a_near_car_then_cross():
    rng = np.random.default_rng(0)
    p = Pedestrians(1, crosswalks=np.array([100.0]), wait_d=8.0, ring=1000.0)
    p.reset(rng)
    p.s[:], p.d[:], p.target[:], p.timer[:], p.speed[:] = 100.0, -8.0, 8.0, 0.0, 1.5
    for _ in range(40):                  # a car 10 m upstream, closing: the pedestrian waits
        p.step(0.05, np.array([90.0]), np.array([1]), np.array([8.0]), rng)
    assert p.d[0] == -8.0 and not p.crossing[0]
    for _ in range(300):                 # the car is gone (far past): 16 m at 1.5 m/s, about 10.7 s
        p.step(0.05, np.array([400.0]), np.array([1]), np.array([8.0]), rng)
    assert p.d[0] == pytest.approx(8.0) and not p.crossing[0]


def test_ground_share_puts_the_ground_where_the_camera_sees_it():
    from pixelpilot.worlds.driving.env import ground_share

    h, pitch, fov = 1.6, 8.0, 90.0
    assert ground_share(h / np.tan(np.deg2rad(pitch)), h, pitch, fov) == pytest.approx(0.5)   # the optical axis
    assert ground_share(h / np.tan(np.deg2rad(pitch + fov / 2)), h, pitch, fov) == pytest.approx(0.0, abs=1e-9)
    assert ground_share(0.5, h, pitch, fov) == 0.0                                            # under the bonnet
    far = [ground_share(d, h, pitch, fov) for d in (5, 11.4, 20, 40, 1e9)]
    assert far == sorted(far) and far[-1] == pytest.approx(0.5 + 0.5 * np.tan(np.deg2rad(pitch)))  # the horizon


def test_proximity_lookahead_sees_a_car_beyond_half_the_frame_at_speed():
    """A standing car 17 m ahead is past the half-frame lines (~11 m at a 64 px frame); with a 1.5 s
    lookahead at 45 km/h (19 m) the ego driving on towards it is told so (-0.5 a frame), and so
    braking is rewarded (+0.5); without the lookahead the road looks clear (+0.25)."""
    got = {}
    for lookahead in (0.0, 1.5):
        env = DrivingEnv(vehicles=1, initial_speed_kmh=45.0, proximity_lookahead_s=lookahead,
                         **{**QUIET, "size": 64})
        env.reset(seed=0)
        _park_car_ahead(env, 17.0)
        got[lookahead] = [env.step(a)[4]["r_proxi"] for a in (1, 0)]
        env.close()
    assert got[0.0][0] == pytest.approx(0.75)
    assert got[1.5] == [pytest.approx(-1.5), pytest.approx(1.5)]
    with pytest.raises(Exception, match="proximity_lookahead_s"):
        DrivingEnv(proximity_lookahead_s=-1.0)


def test_on_path_keeps_the_corridor_of_the_arc_the_wheels_steer():
    pts = np.array([[10.0, 0.0], [10.0, 1.5], [-2.0, 0.0], [10.0, 5.0], [5.0, 0.5]])
    np.testing.assert_array_equal(on_path(pts, 0.0, 1.3), [True, False, False, False, True])
    # turning left on a 20 m radius: 10 m ahead the arc is 2.5 m to the left
    np.testing.assert_array_equal(on_path(pts, 1 / 20, 1.3), [False, True, False, False, True])


def test_stopping_distance_is_reaction_roll_plus_braking_plus_margin():
    assert stopping_distance(0.0, 6.0, 0.1, 1.5) == pytest.approx(1.5)
    v = 45 / 3.6
    assert stopping_distance(v, 6.0, 0.1, 1.5) == pytest.approx(1.5 + 0.1 * v + v * v / 12.0)


def test_path_gap_reads_the_car_ahead_and_ignores_one_in_the_next_lane():
    env = DrivingEnv(vehicles=1, aeb=True, **QUIET)
    env.reset(seed=0)
    _park_car_ahead(env, 12.0)
    assert env.world.path_gap() == pytest.approx(12.0 - 0.05, abs=0.05)   # from the radar, 5 cm ahead of the bumper
    env.world.traffic.d[:] += 3.5                                          # one lane to the left
    env.world._write_poses()
    assert env.world.path_gap() == np.inf
    env.close()


def test_emergency_braking_stops_the_car_before_a_standing_car_it_would_hit():
    """At 45 km/h towards a car standing 30 m ahead, driving on (action 1) every step: without the AEB
    the ego crashes; with it the car brakes by itself, stops short and the agent pays r_aeb per frame."""
    ends = {}
    for aeb in (False, True):
        env = DrivingEnv(vehicles=1, initial_speed_kmh=45.0, aeb=aeb, aeb_penalty=-0.5, **QUIET)
        env.reset(seed=0)
        _park_car_ahead(env, 30.0)
        braked, infos = 0, []
        for _ in range(60):
            _, r, term, trunc, info = env.step(1)
            infos.append(info)
            braked += info["aeb"]
            if term or trunc:
                break
        ends[aeb] = (info["collision"], braked, env.world.path_gap(), info["speed_kmh"])
        if aeb:
            fired = [i for i in infos if i["aeb"]]
            assert fired and all(i["r_aeb"] < 0 and i["r_aeb"] >= -1.5 for i in fired)
            assert all(i["r_aeb"] == 0.0 for i in infos if not i["aeb"])
        env.close()
    assert ends[False][0] and ends[False][1] == 0
    collided, braked, gap, kmh = ends[True]
    assert not collided and braked > 0 and 0.0 < gap < 5.0 and kmh < 5.0


def test_emergency_braking_leaves_a_clear_road_alone():
    env = DrivingEnv(vehicles=0, initial_speed_kmh=40.0, aeb=True, **QUIET)
    env.reset(seed=0)
    assert not any(env.step(1)[4]["aeb"] for _ in range(20))
    env.close()
    for bad in ({"aeb_penalty": 1.0}, {"aeb_decel": 0.0}, {"aeb": "on"}, {"aeb_margin_m": -1.0}):
        with pytest.raises(Exception, match=next(iter(bad))):
            DrivingEnv(**bad)


def test_path_curvature_is_the_bicycles_turn_per_metre():
    """The AEB's predicted arc bends as the bicycle model drives: yaw change / distance at a held wheel angle."""
    from pixelpilot.worlds.driving.vehicle import BicycleParams, EgoState, bicycle_step, path_curvature

    p = BicycleParams()
    for delta in (0.0, 0.1, -0.25):
        st = EgoState(v=10.0, delta=delta)
        nxt = bicycle_step(st, 0.0, 0.0, -delta / np.deg2rad(p.max_steer_deg), 0.01, p)   # steer holds delta
        travelled = np.hypot(nxt.x - st.x, nxt.y - st.y)
        assert (nxt.yaw - st.yaw) / travelled == pytest.approx(path_curvature(delta, p), rel=1e-3, abs=1e-12)
    assert path_curvature(0.1, p) > 0 > path_curvature(-0.1, p)   # positive wheel angle: a left turn
