"""Traffic that moves: IDM car following, MOBIL lane changes and pedestrians on crossings, in numpy.

Every actor lives in road coordinates (arc length ``s``, lateral offset ``d``); the road's lanes form
a ring of length ``ring`` (a car leaving the road's end comes back at its start), so gaps are
measured modulo the ring. An actor occupies every lane its footprint overlaps (a car changing lanes
occupies both, a pedestrian on the carriageway the lane under it), and a car follows the nearest actor
ahead in any lane it occupies or is changing into. Neighbours are found for all actors at once from
(A x A) matrices of along-road distances: there is no Python loop over cars.

- IDM (Treiber, Hennecke and Helbing 2000): a = a_max (1 - (v/v0)^delta - (s*/gap)^2) with
  s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b))), clipped to [-b_max, a_max].
- MOBIL (Kesting, Treiber and Helbing 2007), symmetric form: change lanes if
  a~_self - a_self + p (a~_new_follower - a_new_follower + a~_old_follower - a_old_follower) > threshold,
  the new follower brakes no harder than b_safe, and the target lane has room (bumper gaps >= s0 to
  the new leader and follower): a car never changes into an occupied stretch of lane.
- Pedestrians wait on the pavement at a crossing and step onto it when no vehicle (the ego included)
  is within 15 m or 4 s upstream in any lane; they walk across at their own speed and wait again on
  the far side. Traffic treats a pedestrian on the carriageway as a standing obstacle; the ego has to
  brake by itself.

The same functions serve any world with lanes (the mobile-robot scenario reuses them for corridors).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True)
class IDMParams:
    a_max: float = 1.5          # m/s^2
    b_comf: float = 2.0         # m/s^2
    time_gap: float = 1.5       # s
    s0: float = 2.0             # m, jam distance
    delta: float = 4.0
    b_max: float = 8.0          # m/s^2, the hardest braking a car can do


@dataclass(frozen=True)
class MOBILParams:
    politeness: float = 0.3
    threshold: float = 0.2      # m/s^2 of gain needed to change
    b_safe: float = 3.0         # m/s^2 the new follower may be made to brake at most
    delay: float = 1.0          # s between the end of one change and the start of the next
    lateral_speed: float = 1.0  # m/s while changing
    # s between MOBIL's decisions (all cars at once; IDM still runs every frame). highway-env's cars decide
    # every 1 s (IDMVehicle.LANE_CHANGE_DELAY); every frame (0) cost ~0.4 ms of a 20 Hz frame's ~4 ms
    decision_interval: float = 0.5


def idm_acceleration(v, v0, gap, v_lead, p: IDMParams = IDMParams()) -> np.ndarray:
    """IDM acceleration of cars at speed v (desired v0) with a bumper gap to a leader at v_lead;
    gap = inf: free road."""
    v = np.asarray(v, dtype=np.float64)
    gap = np.asarray(gap, dtype=np.float64)
    dv = v - np.asarray(v_lead, dtype=np.float64)
    s_star = p.s0 + np.maximum(0.0, v * p.time_gap + v * dv / (2.0 * np.sqrt(p.a_max * p.b_comf)))
    free = 1.0 - (v / np.asarray(v0, dtype=np.float64)) ** p.delta
    finite = np.isfinite(gap)
    inter = np.where(finite, (s_star / np.maximum(np.where(finite, gap, 1.0), 1e-2)) ** 2, 0.0)
    return np.clip(p.a_max * (free - inter), -p.b_max, p.a_max)


def mobil_gain(a_self, a_self_new, a_new_f, a_new_f_new, a_old_f, a_old_f_new, politeness: float):
    """MOBIL incentive: own gain plus ``politeness`` times both followers' gains."""
    return (a_self_new - a_self) + politeness * ((a_new_f_new - a_new_f) + (a_old_f_new - a_old_f))


def mobil_accept(gain, a_new_f_new, gap_new_lead, gap_new_follow, p: MOBILParams, s_min: float):
    """Incentive above threshold, safe for the new follower, and room in the target lane."""
    return (gain > p.threshold) & (a_new_f_new >= -p.b_safe) & (gap_new_lead > s_min) & (gap_new_follow > s_min)


def lane_occupancy(d, half_width, lane_d, lane_width: float, margin: float = 0.2) -> np.ndarray:
    """(A, lanes) True where an actor's footprint overlaps a lane by more than ``margin``."""
    d = np.asarray(d, dtype=np.float64)
    return np.abs(d[:, None] - lane_d[None, :]) < lane_width / 2 + np.asarray(half_width)[:, None] - margin


def lane_neighbours(s, direction, half_len, occ, follower_ok, ring: float):
    """Leaders and followers of every actor in every lane.

    Returns (lead_gap, lead_idx, follow_gap, follow_idx), each (A, lanes): bumper-to-bumper gaps along
    the row actor's direction of travel to the nearest actor ahead (behind) that occupies the lane;
    inf and -1 where none is within half the ring. Only actors with ``follower_ok`` count as followers.
    """
    s = np.asarray(s, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    a = len(s)
    diff = s[None, :] - s[:, None]
    ahead = np.mod(direction[:, None] * diff, ring)
    behind = np.mod(-direction[:, None] * diff, ring)
    not_self = ~np.eye(a, dtype=bool)
    lengths = half_len[:, None] + half_len[None, :]
    lead = np.where(not_self & (ahead < ring / 2), ahead - lengths, np.inf)
    follow = np.where(not_self & (behind < ring / 2) & follower_ok[None, :], behind - lengths, np.inf)
    lead_l = np.where(occ[None, :, :], lead[:, :, None], np.inf)        # (A, A, lanes)
    follow_l = np.where(occ[None, :, :], follow[:, :, None], np.inf)
    lead_idx = np.argmin(lead_l, axis=1)
    follow_idx = np.argmin(follow_l, axis=1)
    lead_gap = np.take_along_axis(lead_l, lead_idx[:, None, :], 1)[:, 0]
    follow_gap = np.take_along_axis(follow_l, follow_idx[:, None, :], 1)[:, 0]
    lead_idx = np.where(np.isfinite(lead_gap), lead_idx, -1)
    follow_idx = np.where(np.isfinite(follow_gap), follow_idx, -1)
    return lead_gap, lead_idx, follow_gap, follow_idx


@dataclass
class Others:
    """Actors traffic reacts to but does not move: the ego and the pedestrians."""

    s: np.ndarray
    d: np.ndarray
    v_along: np.ndarray     # speed along +s
    half_len: np.ndarray
    half_width: np.ndarray
    is_vehicle: np.ndarray  # vehicles can be followers (the ego); pedestrians cannot
    v0: np.ndarray          # desired speed used to predict a vehicle's IDM reaction (MOBIL)


class _Actors(NamedTuple):
    """Traffic cars (first) and the others, in the arrays the neighbour search takes."""

    s: np.ndarray
    d: np.ndarray
    v_along: np.ndarray
    speed: np.ndarray
    half_len: np.ndarray
    half_width: np.ndarray
    is_vehicle: np.ndarray
    v0: np.ndarray
    direction: np.ndarray


@dataclass(frozen=True)
class LaneRing:
    """The lanes the cars drive on: each lane's lateral offset ``d`` (m, + left) and direction (+1 along
    the road, -1 against it), the lane width, and the ring's length (m; cars wrap around it)."""

    d: np.ndarray
    direction: np.ndarray
    width: float
    ring: float


class Traffic:
    """``n`` cars on the lanes of a road ring, stepped together."""

    def __init__(self, n: int, lanes: LaneRing, idm: IDMParams = IDMParams(),
                 mobil: MOBILParams = MOBILParams(), length: float = 4.5, width: float = 1.9,
                 speed_range_kmh=(25.0, 40.0)):
        self.n = int(n)
        self.lane_d = np.asarray(lanes.d, dtype=np.float64)
        self.lane_dir = np.asarray(lanes.direction, dtype=np.int64)
        self.lane_width, self.ring = float(lanes.width), float(lanes.ring)
        self.idm, self.mobil = idm, mobil
        self.length, self.width = float(length), float(width)
        self.speed_range = tuple(v / 3.6 for v in speed_range_kmh)
        z = np.zeros(self.n)
        self.s, self.d, self.v, self.v0, self.cooldown, self.d_dot = z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self.lane = np.zeros(self.n, dtype=np.int64)
        self.accel = z.copy()
        self._since_decision = np.inf       # s since MOBIL last ran: the first step decides

    @property
    def direction(self) -> np.ndarray:
        return self.lane_dir[self.lane]

    def reset(self, rng: np.random.Generator, keep_clear_s: float, keep_clear: tuple[float, float] = (-15.0, 30.0),
              spacing: float = 18.0) -> None:
        """Cars in free slots of ``spacing`` metres per lane, none in [keep_clear_s + a, keep_clear_s + b]."""
        nl = len(self.lane_d)
        slots = np.arange(0.0, self.ring - spacing / 2, spacing)
        rel = np.mod(slots - keep_clear_s + self.ring / 2, self.ring) - self.ring / 2
        free = slots[(rel < keep_clear[0]) | (rel > keep_clear[1])]
        cells = np.stack(np.meshgrid(np.arange(nl), np.arange(len(free)), indexing="ij"), -1).reshape(-1, 2)
        pick = rng.choice(len(cells), size=min(self.n, len(cells)), replace=False)
        lanes, idx = cells[pick, 0], cells[pick, 1]
        self.lane[: len(pick)] = lanes
        self.s[: len(pick)] = free[idx] + rng.uniform(-2.0, 2.0, len(pick))
        self.d[:] = self.lane_d[self.lane]
        self.v0[:] = rng.uniform(*self.speed_range, self.n)
        self.v[:] = self.v0 * rng.uniform(0.6, 1.0, self.n)
        self.cooldown[:] = rng.uniform(0.0, self.mobil.delay, self.n)
        self.d_dot[:] = 0.0
        self.accel[:] = 0.0
        self._since_decision = np.inf

    def _actors(self, others: Others) -> _Actors:
        n, direction = self.n, self.direction
        v_along = np.concatenate([direction * self.v, others.v_along])
        return _Actors(
            s=np.concatenate([self.s, others.s]), d=np.concatenate([self.d, others.d]), v_along=v_along,
            speed=np.abs(v_along), half_len=np.concatenate([np.full(n, self.length / 2), others.half_len]),
            half_width=np.concatenate([np.full(n, self.width / 2), others.half_width]),
            is_vehicle=np.concatenate([np.ones(n, dtype=bool), others.is_vehicle]),
            v0=np.maximum(np.concatenate([self.v0, others.v0]), 0.1),
            direction=np.concatenate([direction, np.ones(len(others.s), dtype=np.int64)]))

    def _lead_speed(self, act: _Actors, idx: np.ndarray, row_dir: np.ndarray) -> np.ndarray:
        """Speed of actors ``idx`` (-1: none) along the direction ``row_dir``."""
        return np.where(idx >= 0, act.v_along[np.maximum(idx, 0)] * row_dir, 0.0)

    def _follow(self, act: _Actors, nb: tuple) -> np.ndarray:
        """IDM acceleration of every vehicle actor behind its nearest leader in any lane it occupies
        (cars also in the lane they are changing into); 0 for pedestrians."""
        lead_gap, lead_idx, _, _ = nb
        own = lane_occupancy(act.d, act.half_width, self.lane_d, self.lane_width)
        own[np.arange(self.n), self.lane] = True
        gaps = np.where(own, lead_gap, np.inf)
        rows = np.arange(len(act.s))
        lane = np.argmin(gaps, axis=1)
        gap = gaps[rows, lane]
        idx = np.where(np.isfinite(gap), lead_idx[rows, lane], -1)
        acc = idm_acceleration(act.speed, act.v0, gap, self._lead_speed(act, idx, act.direction), self.idm)
        return np.where(act.is_vehicle, acc, 0.0)

    def _lane_choice(self, act: _Actors, nb: tuple, a_all: np.ndarray) -> np.ndarray:
        """MOBIL for the cars not changing lanes and past their cooldown: the lane each car drives in next."""
        lead_gap, lead_idx, fol_gap, fol_idx = nb
        n, nl, direction = self.n, len(self.lane_d), self.direction
        rows, lane, acc = np.arange(n), self.lane, a_all[:n]
        ready = (np.abs(self.d - self.lane_d[lane]) < 1e-6) & (self.cooldown <= 0.0)
        # the old follower's acceleration if this car left: it would follow this car's leader
        of, of_gap = fol_idx[rows, lane], fol_gap[rows, lane]
        of_c = np.maximum(of, 0)
        a_of = np.where(of >= 0, a_all[of_c], 0.0)
        a_of_new = np.where(of >= 0, idm_acceleration(
            act.speed[of_c], act.v0[of_c], of_gap + self.length + lead_gap[rows, lane],
            self._lead_speed(act, lead_idx[rows, lane], act.direction[of_c]), self.idm), 0.0)
        best_gain, best_lane = np.full(n, -np.inf), lane.copy()
        for side in (-1, 1):                                  # two candidate lanes, vectorised over cars
            cand = np.clip(lane + side, 0, nl - 1)
            ok = ready & (lane + side >= 0) & (lane + side < nl) & (self.lane_dir[cand] == direction)
            new_gap, new_idx = lead_gap[rows, cand], lead_idx[rows, cand]
            a_self_new = idm_acceleration(self.v, self.v0, new_gap, self._lead_speed(act, new_idx, direction),
                                          self.idm)
            nf, nf_gap = fol_idx[rows, cand], fol_gap[rows, cand]
            nf_c = np.maximum(nf, 0)
            a_nf = np.where(nf >= 0, a_all[nf_c], 0.0)
            a_nf_new = np.where(nf >= 0, idm_acceleration(act.speed[nf_c], act.v0[nf_c], nf_gap,
                                                          self.v * act.direction[nf_c] * direction, self.idm), 0.0)
            gain = mobil_gain(acc, a_self_new, a_nf, a_nf_new, a_of, a_of_new, self.mobil.politeness)
            accept = ok & mobil_accept(gain, a_nf_new, new_gap, np.where(nf >= 0, nf_gap, np.inf), self.mobil,
                                       self.idm.s0)
            better = accept & (gain > best_gain)
            best_gain = np.where(better, gain, best_gain)
            best_lane = np.where(better, cand, best_lane)
        return best_lane

    def step(self, dt: float, others: Others) -> None:
        """Advance ``dt`` seconds: IDM accelerations and MOBIL decisions from the current state, then
        integrate (speed first) and move changing cars sideways at ``lateral_speed``."""
        if self.n == 0:
            return
        act = self._actors(others)
        occ = lane_occupancy(act.d, act.half_width, self.lane_d, self.lane_width)
        nb = lane_neighbours(act.s, act.direction, act.half_len, occ, act.is_vehicle, self.ring)
        a_all = self._follow(act, nb)
        self._since_decision += dt
        if self._since_decision >= self.mobil.decision_interval - 1e-9:
            new_lane = self._lane_choice(act, nb, a_all)
            self._since_decision = 0.0
        else:
            new_lane = self.lane
        change = new_lane != self.lane
        self.lane = new_lane
        self.cooldown = np.where(change, self.mobil.delay + self.lane_width / self.mobil.lateral_speed,
                                 self.cooldown - dt)
        self.accel = a_all[: self.n]
        self.v = np.maximum(0.0, self.v + self.accel * dt)
        self.s = np.mod(self.s + self.direction * self.v * dt, self.ring)
        step = self.mobil.lateral_speed * dt
        dd = np.clip(self.lane_d[self.lane] - self.d, -step, step)
        self.d = self.d + dd
        self.d_dot = dd / dt

    def yaw_offset(self) -> np.ndarray:
        """Heading relative to the road tangent: pi for oncoming cars, plus the lane-change angle."""
        direction = self.direction
        return np.where(direction < 0, np.pi, 0.0) + np.arctan2(direction * self.d_dot, np.maximum(self.v, 0.5))


class Pedestrians:
    """``n`` pedestrians at the road's crossings."""

    def __init__(self, n: int, crosswalks: np.ndarray, wait_d, ring: float, radius: float = 0.3,
                 clear_distance: float = 15.0, clear_time: float = 4.0):
        """``wait_d``: where pedestrians wait on the right and left pavements, (d_right < 0, d_left > 0),
        or one number w for (-w, w)."""
        self.n = int(n)
        self.crosswalks = np.asarray(crosswalks, dtype=np.float64)
        w = np.atleast_1d(np.asarray(wait_d, dtype=np.float64))
        self.wait_right, self.wait_left = (-abs(w[0]), abs(w[0])) if len(w) == 1 else (float(w[0]), float(w[1]))
        self.ring, self.radius = float(ring), float(radius)
        self.clear_distance, self.clear_time = float(clear_distance), float(clear_time)
        z = np.zeros(self.n)
        self.s, self.d, self.speed, self.timer, self.target = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self.crossing = np.zeros(self.n, dtype=bool)
        self.paused = np.zeros(self.n)

    @property
    def active(self) -> bool:
        return self.n > 0 and len(self.crosswalks) > 0

    def reset(self, rng: np.random.Generator) -> None:
        if not self.active:
            return
        cw = rng.integers(len(self.crosswalks), size=self.n)
        self.s = self.crosswalks[cw] + rng.uniform(-1.2, 1.2, self.n)
        right = rng.random(self.n) < 0.5
        self.d = np.where(right, self.wait_right, self.wait_left)
        self.target = np.where(right, self.wait_left, self.wait_right)
        self.speed = rng.uniform(1.1, 1.6, self.n)
        self.timer = rng.uniform(0.0, 15.0, self.n)
        self.crossing[:] = False
        self.paused[:] = 0.0

    def step(self, dt: float, veh_s, veh_dir, veh_speed, rng: np.random.Generator, block=None) -> None:
        """Vehicles (traffic and ego) at ``veh_s`` moving along ``veh_dir`` at ``veh_speed``. ``block``:
        (s, d, half length, half width) arrays of cars a crossing pedestrian must not walk into (the
        ego; traffic stops before pedestrians by itself); one standing in the way for 2 s turns back."""
        if not self.active:
            return
        pause = np.zeros(self.n, dtype=bool)
        if block is not None:
            b_s, b_d, b_hl, b_hw = (np.asarray(a, dtype=np.float64) for a in block)
            ds = np.mod(self.s[:, None] - b_s[None, :] + self.ring / 2, self.ring) - self.ring / 2
            walk = np.sign(self.target - self.d)[:, None]
            ahead = (b_d[None, :] - self.d[:, None]) * walk
            pause = (self.crossing & ((np.abs(ds) < b_hl[None, :] + self.radius + 0.3)
                                      & (ahead > 0) & (ahead < b_hw[None, :] + self.radius + 0.8)).any(axis=1))
        self.paused = np.where(pause, self.paused + dt, 0.0)
        turn = self.paused > 2.0
        self.target = np.where(turn, self._other_side(self.target), self.target)
        self.paused[turn] = 0.0
        upstream = np.mod(np.asarray(veh_dir)[None, :] * (self.s[:, None] - np.asarray(veh_s)[None, :]), self.ring)
        upstream = np.where(upstream > self.ring / 2, upstream - self.ring, upstream)   # negative: passed
        reach = np.maximum(self.clear_distance, self.clear_time * np.asarray(veh_speed))[None, :]
        blocked = ((upstream > -4.0) & (upstream < reach)).any(axis=1)
        start = ~self.crossing & (self.timer <= 0.0) & ~blocked
        self.crossing |= start
        self.timer -= dt
        step = self.speed * dt
        delta = np.clip(self.target - self.d, -step, step)
        self.d = np.where(self.crossing & ~(pause & ~turn), self.d + delta, self.d)
        arrived = self.crossing & (np.abs(self.target - self.d) < 1e-6)
        self.crossing &= ~arrived
        self.target = np.where(arrived, self._other_side(self.target), self.target)
        self.timer = np.where(arrived, rng.uniform(5.0, 25.0, self.n), self.timer)

    def _other_side(self, target: np.ndarray) -> np.ndarray:
        return np.where(target > 0, self.wait_right, self.wait_left)

    def yaw_offset(self) -> np.ndarray:
        return np.where(self.target > self.d, np.pi / 2, -np.pi / 2)


__all__ = ["IDMParams", "LaneRing", "MOBILParams", "Others", "Pedestrians", "Traffic", "idm_acceleration", "lane_neighbours",
           "lane_occupancy", "mobil_accept", "mobil_gain"]
