"""IDM and MOBIL: hand-computed accelerations, a safe gap behind a braking leader, lane changes only
into free lanes."""

import numpy as np
import pytest

from pixelpilot.worlds.driving.traffic import (IDMParams, LaneRing, MOBILParams, Others, Traffic, idm_acceleration,
                                            lane_neighbours, lane_occupancy, mobil_accept, mobil_gain)

P = IDMParams()  # a_max 1.5, b 2.0, T 1.5, s0 2, delta 4


def test_idm_hand_values():
    # free road at the desired speed: no acceleration; standing: full acceleration
    assert idm_acceleration(10.0, 10.0, np.inf, 0.0, P) == pytest.approx(0.0)
    assert idm_acceleration(0.0, 10.0, np.inf, 0.0, P) == pytest.approx(1.5)
    # same speed as the leader at gap s0 + v T = 17 m: s* = 17, free term 1 - (10/20)^4 = 0.9375
    assert idm_acceleration(10.0, 20.0, 17.0, 10.0, P) == pytest.approx(1.5 * (0.9375 - 1.0))
    # closing at 5 m/s, gap 20: s* = 2 + 15 + 10*5 / (2 sqrt(3)) = 31.4338; a = 1.5 (0.9375 - (s*/20)^2)
    s_star = 2 + 15 + 50 / (2 * np.sqrt(3.0))
    assert idm_acceleration(10.0, 20.0, 20.0, 5.0, P) == pytest.approx(1.5 * (0.9375 - (s_star / 20) ** 2))
    # overlapping: the hardest braking
    assert idm_acceleration(10.0, 20.0, -1.0, 0.0, P) == pytest.approx(-P.b_max)


def test_idm_keeps_a_safe_gap_behind_a_braking_leader():
    dt, v0 = 0.05, 15.0
    xl, vl = 40.0, 15.0                  # leader ahead (bumper gap below)
    xf, vf = 0.0, 15.0
    length = 4.5
    gaps = []
    for k in range(600):                 # 30 s: the leader brakes at 6 m/s^2 from t = 2 s to a stop
        al = -6.0 if k * dt >= 2.0 else 0.0
        gap = xl - xf - length
        af = float(idm_acceleration(vf, v0, gap, vl, P))
        vl = max(0.0, vl + al * dt)
        vf = max(0.0, vf + af * dt)
        xl += vl * dt
        xf += vf * dt
        gaps.append(xl - xf - length)
    assert min(gaps) > 1.0               # never closer than 1 m
    assert vf < 0.05                     # stopped behind it
    assert gaps[-1] == pytest.approx(P.s0, abs=0.3)   # at the jam distance s0


def _others(s=(), d=(), v=()):
    n = len(s)
    return Others(s=np.array(s, float), d=np.array(d, float), v_along=np.array(v, float),
                  half_len=np.full(n, 2.35), half_width=np.full(n, 0.925), is_vehicle=np.ones(n, bool),
                  v0=np.full(n, 10.0))


def _two_lane_traffic(s, lanes, v, v0, decision_interval=0.0):
    # MOBIL decides every frame here (interval 0), so that no frame of a test goes unchecked
    t = Traffic(len(s), LaneRing(d=np.array([-5.25, -1.75]), direction=np.array([1, 1]), width=3.5, ring=1000.0),
                mobil=MOBILParams(decision_interval=decision_interval))
    t.s, t.lane = np.array(s, float), np.array(lanes)
    t.d = t.lane_d[t.lane].copy()
    t.v, t.v0 = np.array(v, float), np.array(v0, float)
    t.cooldown[:] = 0.0
    return t


def test_traffic_follower_stops_behind_a_stopping_leader():
    # the leader wants 0.1 m/s and brakes; the follower (same lane, 25 m behind) must not run into it
    t = _two_lane_traffic([25.0, 0.0], [0, 0], [12.0, 12.0], [0.1, 12.0])
    t.lane_dir = np.array([1, -1])       # the other lane runs the other way: no lane change possible
    gaps = []
    for _ in range(400):
        t.step(0.05, _others())
        gaps.append(t.s[0] - t.s[1] - t.length)
    assert min(gaps) > 1.0 and t.v[1] < 0.1 and t.lane[1] == 0


def test_mobil_overtakes_a_slow_leader_into_a_free_lane():
    t = _two_lane_traffic([15.0, 0.0], [0, 0], [3.0, 10.0], [3.0, 14.0])
    for _ in range(10):
        t.step(0.05, _others())
    assert t.lane[1] == 1                # the fast car moved out behind the slow one


def test_mobil_does_not_change_into_an_occupied_lane():
    # same as above, but a car drives alongside in lane 1 at the same speed
    t = _two_lane_traffic([15.0, 0.0, 0.5], [0, 0, 1], [3.0, 10.0, 10.0], [3.0, 14.0, 10.0])
    lanes = []
    for _ in range(10):
        t.step(0.05, _others())
        lanes.append(t.lane[1])
    assert all(lane == 0 for lane in lanes)


def test_mobil_respects_the_ego_alongside():
    t = _two_lane_traffic([15.0, 0.0], [0, 0], [3.0, 10.0], [3.0, 14.0])
    for _ in range(10):
        t.step(0.05, _others(s=[0.5], d=[-1.75], v=[10.0]))
    assert t.lane[1] == 0


def test_mobil_decides_every_decision_interval_and_on_the_first_step(monkeypatch):
    t = _two_lane_traffic([15.0, 0.0], [0, 0], [3.0, 10.0], [3.0, 14.0], decision_interval=0.5)
    calls, real = [], t._lane_choice

    def counting(*args):
        calls.append(step)
        return real(*args)

    monkeypatch.setattr(t, "_lane_choice", counting)
    for step in range(25):             # 0.05 s frames: decisions at 0, 0.5 and 1.0 s
        t.step(0.05, _others())
    assert calls == [0, 10, 20]
    assert t.lane[1] == 1              # the first decision already moved the fast car out


def test_mobil_pure_functions():
    gain = mobil_gain(a_self=-1.0, a_self_new=0.5, a_new_f=0.2, a_new_f_new=-0.4, a_old_f=-0.5, a_old_f_new=0.1,
                      politeness=0.5)
    assert gain == pytest.approx(1.5 + 0.5 * (-0.6 + 0.6))
    p = MOBILParams(threshold=0.2, b_safe=3.0)
    ok = mobil_accept(np.array([1.5, 1.5, 1.5, 0.1]), np.array([-1.0, -3.5, -1.0, -1.0]),
                      np.array([10.0, 10.0, 1.0, 10.0]), np.array([10.0, 10.0, 10.0, 10.0]), p, s_min=2.0)
    assert ok.tolist() == [True, False, False, False]    # ok / unsafe follower / no room / too little gain


def test_lane_neighbours_on_a_ring():
    lane_d = np.array([-1.75, 1.75])
    s = np.array([5.0, 95.0, 50.0])
    d = np.array([-1.75, -1.75, 1.75])
    occ = lane_occupancy(d, np.full(3, 0.9), lane_d, 3.5)
    lead_gap, lead_idx, fol_gap, fol_idx = lane_neighbours(s, np.array([1, 1, 1]), np.full(3, 2.0), occ,
                                                           np.ones(3, bool), ring=100.0)
    # car 0 at s = 5 is 10 m ahead of car 1 (s = 95) across the ring's seam
    assert lead_idx[1, 0] == 0 and lead_gap[1, 0] == pytest.approx(10.0 - 4.0)
    assert fol_idx[0, 0] == 1 and fol_gap[0, 0] == pytest.approx(6.0)
    assert lead_idx[0, 1] == 2 and lead_gap[0, 1] == pytest.approx(45.0 - 4.0)
