"""``RobotWorld``: the road world with a speed-controlled robot ego, a camera rig and scripted hazards.

Scenarios (:func:`scenario_for_seed`, one per scenario seed, so that folds of seeds are disjoint
sets of whole episodes): the road, the traffic, the ego's initial speed (30-80 km/h in 5 km/h steps)
and a scripted hazard at ``onset_s``:

* ``hard_brake``: the robot ahead in the ego's lane, at its gap-keeping distance, brakes at
  ``hazard_decel`` (6-8 m/s^2) to a stop;
* ``cut_in``: a robot in the next lane, slower than the ego (placed to be ``cut_gap`` ahead at
  ``onset_s`` if the ego keeps its speed), cuts into the ego's lane at 90 % of the ego's speed when the
  ego has closed to ``cut_gap`` (8-15 m) behind it, then brakes at 4 m/s^2 to a stop;
* ``free``: no scripted hazard (other robots and pedestrians only).

Stop rule (paper 003: "The 'stop' action occurs instantly when the mobile robot in front of us
abruptly slows down or when another mobile robot abruptly cuts in"): with ``stop_rule="auto"`` the
world engages ``stop`` ``reaction_s`` after the robot ahead in the ego's lane (within
``stop_range`` m) decelerates harder than ``hard_decel`` or a robot enters the ego's lane closer
than ``stop_range``; with ``"agent"`` only the agent's stop action stops the robot.

Stopping measurements for Table 1 (per episode with a hazard that made the robot stop): hazard
onset (the scripted event starts), brake onset (the first frame the robot brakes harder than
``hard_decel``), stop (speed 0); braking distance = brake onset to stop, total stopping distance =
hazard onset to stop, and the speed at hazard onset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pixelpilot.worlds.driving.roads import Road  # noqa: E402
from pixelpilot.worlds.driving.scene import CAR_LENGTH, CAR_WIDTH  # noqa: E402
from pixelpilot.worlds.driving.world import FrameEvents, RoadWorld, WorldSpec  # noqa: E402
from pixelpilot.worlds.driving.traffic import lane_occupancy  # noqa: E402
from pixelpilot.worlds.robot.motion import (MotionParams, MotionState, apply_action,  # noqa: E402
                                            lane_change_safe, lateral_step, longitudinal_accel, speed_step)
from pixelpilot.worlds.robot.rig import RigCamera  # noqa: E402

SCENARIO_KINDS = ("hard_brake", "cut_in", "free")
SCRIPTED = 0   # traffic index of the scripted robot


@dataclass(frozen=True)
class Scenario:
    seed: int
    kind: str
    road_seed: int
    initial_kmh: float
    onset_s: float
    hazard_decel: float
    cut_gap: float
    lane: int


def scenario_for_seed(seed: int, kinds: tuple[str, ...], lanes: int, road_pool: int | None = None) -> Scenario:
    """The scenario of one seed (pure: the same seed gives the same scenario)."""
    rng = np.random.default_rng([int(seed), 3003])
    kind = kinds[int(rng.integers(len(kinds)))]
    road_seed = int(seed) if road_pool is None else int(seed) % int(road_pool)
    lane = int(rng.integers(lanes))
    return Scenario(seed=int(seed), kind=kind, road_seed=road_seed,
                    initial_kmh=float(30 + 5 * rng.integers(11)), onset_s=float(rng.uniform(2.0, 4.0)),
                    hazard_decel=float(rng.uniform(6.0, 8.0)), cut_gap=float(rng.uniform(8.0, 15.0)), lane=lane)


@dataclass(frozen=True)
class RigSpec:
    yaws_deg: tuple[float, ...] = (-105, -75, -45, -15, 15, 45, 75, 105)
    width: int = 160
    height: int = 80
    front: tuple[int, ...] = (3, 4)        # rig cameras the DQN sees (the two facing forward)


@dataclass(frozen=True)
class StopRule:
    mode: str = "auto"                     # auto (the paper's rule, from the world's state) or agent
    reaction_s: float = 0.25               # hazard seen -> brakes on
    hard_decel: float = 4.0                # m/s^2: "abruptly slows down"
    stop_range: float = 40.0               # m ahead in the ego's lane


@dataclass
class StopRecord:
    hazard_frame: int = -1
    brake_frame: int = -1
    stop_frame: int = -1
    hazard_s: float = 0.0
    brake_s: float = 0.0
    stop_s: float = 0.0
    v_hazard: float = 0.0
    v_brake: float = 0.0

    @property
    def done(self) -> bool:
        return self.stop_frame >= 0


@dataclass
class RobotWorldSpec:
    world: WorldSpec
    rig: RigSpec = field(default_factory=RigSpec)
    motion: MotionParams = field(default_factory=MotionParams)
    stop: StopRule = field(default_factory=StopRule)


class RobotWorld(RoadWorld):
    def __init__(self, road: Road, spec: RobotWorldSpec):
        super().__init__(road, spec.world)
        self.rspec = spec
        r = spec.rig
        self.rig = [RigCamera(self.model, f"rig{i}", r.width, r.height) for i in range(len(r.yaws_deg))]
        self.motion = MotionState(v=0.0, v_set=spec.motion.min_kmh / 3.6, lane=0)
        self.scenario: Scenario | None = None
        self.record = StopRecord()
        self._seen_frame = -1
        self._lane_entrants: set[int] = set()
        self.last_accel = 0.0
        self._s_prev = self._v_prev = 0.0

    # ---------------------------------------------------------------------------------------
    def start(self, scenario: Scenario, rng: np.random.Generator) -> None:
        v0 = scenario.initial_kmh / 3.6
        self.reset(rng, initial_speed=v0, lane=scenario.lane)
        self.scenario = scenario
        self.motion = MotionState(v=v0, v_set=v0, lane=scenario.lane)
        self.record = StopRecord()
        self._seen_frame = -1
        self.last_accel = 0.0
        t, rs = self.traffic, self.road.spec
        s_ego = self.ego_frenet[0]
        if t.n and scenario.kind == "hard_brake":
            p = self.rspec.motion.idm
            gap = p.s0 + v0 * p.time_gap
            self._place(s_ego + gap + CAR_LENGTH, scenario.lane, v0)
        elif t.n and scenario.kind == "cut_in":
            nxt = scenario.lane + 1 if scenario.lane + 1 < rs.lanes_forward else scenario.lane - 1
            v = 0.8 * v0
            s = s_ego + CAR_LENGTH + scenario.cut_gap + (v0 - v) * scenario.onset_s
            self._place(s, nxt, v)
        self._lane_entrants = set(self._in_lane_ahead()[0].tolist())
        self._write_poses()

    def _place(self, s: float, lane: int, v: float) -> None:
        t = self.traffic
        # clear the scripted robot's spot of other traffic in that lane
        near = (t.lane == lane) & (np.abs(t.s - s) < 12.0)
        near[SCRIPTED] = False
        t.s[near] = np.mod(t.s[near] + 60.0, t.ring)
        t.lane[SCRIPTED], t.s[SCRIPTED], t.d[SCRIPTED] = lane, s, t.lane_d[lane]
        t.v[SCRIPTED] = t.v0[SCRIPTED] = v
        t.cooldown[SCRIPTED] = 1e9                       # MOBIL leaves it alone

    @property
    def time_s(self) -> float:
        return self.frames * self.dt

    def _hazard_active(self) -> bool:
        """A hard brake begins at ``onset_s``; a cut-in when the ego has closed to ``cut_gap`` behind it."""
        sc = self.scenario
        if sc is None or sc.kind == "free" or (sc.kind == "hard_brake" and self.time_s < sc.onset_s):
            return False
        if sc.kind == "cut_in" and self.record.hazard_frame < 0:
            t = self.traffic
            gap = np.mod(t.s[SCRIPTED] - self.ego_frenet[0] + t.ring / 2, t.ring) - t.ring / 2 - CAR_LENGTH
            return bool(0.0 < gap <= sc.cut_gap)
        return True

    def _script(self, v_before: float, d_before: float) -> None:
        """Override the scripted robot's IDM motion once its hazard has begun."""
        sc, t = self.scenario, self.traffic
        if not self._hazard_active() or t.n == 0:
            return
        if sc.kind == "cut_in" and self.record.hazard_frame < 0:
            t.lane[SCRIPTED] = int(np.argmin(np.abs(t.lane_d - self.ego_frenet[1])))
            v_before = max(v_before, 0.9 * self.motion.v)   # it cuts in at 90 % of the ego's speed
        decel = sc.hazard_decel if sc.kind == "hard_brake" else 4.0
        if sc.kind == "cut_in" and abs(t.d[SCRIPTED] - t.lane_d[t.lane[SCRIPTED]]) > 0.5:
            decel = 0.0                                  # brakes once it is in the lane
        if sc.kind == "cut_in":                          # abrupt: 2.5 m/s sideways (MOBIL's lane changes are gentler)
            lat = 2.5 * self.dt
            t.d[SCRIPTED] = d_before + np.clip(t.lane_d[t.lane[SCRIPTED]] - d_before, -lat, lat)
        v = max(0.0, v_before - decel * self.dt)
        t.s[SCRIPTED] = np.mod(t.s[SCRIPTED] - t.direction[SCRIPTED] * (t.v[SCRIPTED] - v) * self.dt, t.ring)
        t.accel[SCRIPTED] = (v - v_before) / self.dt
        t.v[SCRIPTED] = v
        if self.record.hazard_frame < 0:
            self.record.hazard_frame, self.record.hazard_s = self.frames, self._s_prev
            self.record.v_hazard = self.motion.v

    def _in_lane_ahead(self) -> tuple[np.ndarray, np.ndarray]:
        """Traffic robots overlapping the ego's lane ahead: (indices, bumper gaps), nearest first."""
        t = self.traffic
        if t.n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        s, d, _ = self.ego_frenet
        lane_d = t.lane_d[self.motion.lane]
        half = (CAR_WIDTH + 1.0) / 2
        gap = np.mod(t.s - s + t.ring / 2, t.ring) - t.ring / 2 - CAR_LENGTH
        overlap = (np.abs(t.d - lane_d) < half + CAR_WIDTH / 2) | (np.abs(t.d - d) < half + CAR_WIDTH / 2)
        ok = overlap & (gap > -CAR_LENGTH) & (t.direction == 1)
        idx = np.flatnonzero(ok)
        order = np.argsort(gap[idx])
        return idx[order], gap[idx][order]

    def nearest_robot(self) -> tuple[float, float, float]:
        """(along-road offset, + ahead; lateral offset, + left; speed in m/s) of the traffic robot whose
        centre is nearest the ego's (inf, inf, 0 without traffic)."""
        t = self.traffic
        if t.n == 0:
            return np.inf, np.inf, 0.0
        s, d, _ = self.ego_frenet
        ds = np.mod(t.s - s + t.ring / 2, t.ring) - t.ring / 2
        dd = t.d - d
        j = int(np.argmin(np.hypot(ds, dd)))
        return float(ds[j]), float(dd[j]), float(t.v[j])

    def _stop_rule(self, idx: np.ndarray, gap: np.ndarray) -> None:
        rule = self.rspec.stop
        if rule.mode != "auto" or self.motion.stopping:
            return
        near = gap < rule.stop_range
        hard = np.any(near & (self.traffic.accel[idx] < -rule.hard_decel))
        entrants = set(idx[near].tolist()) - self._lane_entrants
        cut = bool(entrants) and np.any(gap[near] < self.motion.v * 2.0 + 5.0)
        self._lane_entrants = set(idx.tolist())
        if (hard or cut) and self._seen_frame < 0:
            self._seen_frame = self.frames
        if self._seen_frame >= 0 and (self.frames - self._seen_frame) * self.dt >= rule.reaction_s - 1e-9:
            self.motion.stopping = True
            self._seen_frame = -1

    def act(self, action: int) -> None:
        self.motion = apply_action(self.motion, int(action), self.road.spec.lanes_forward, self.rspec.motion)

    def _check_lane_change(self) -> None:
        """Call off a lane change that is not safe (:func:`motion.lane_change_safe`) while the robot's
        centre is not yet in the target lane: the target goes back to the lane the robot is in."""
        p, m, t = self.rspec.motion, self.motion, self.traffic
        lane_d = np.asarray(self.road.spec.lane_d, dtype=np.float64)
        s, d, _ = self.ego_frenet
        here = int(np.argmin(np.abs(lane_d[:self.road.spec.lanes_forward] - d)))
        if not p.lane_change_check or m.lane == here or t.n == 0:
            return
        occ = lane_occupancy(t.d, np.full(t.n, CAR_WIDTH / 2), lane_d, self.road.spec.lane_width)[:, m.lane]
        idx = np.flatnonzero(occ & (t.direction == 1))
        ds = np.mod(t.s[idx] - s + t.ring / 2, t.ring) - t.ring / 2
        if not lane_change_safe(ds, t.v[idx], t.v0[idx], m.v, m.v_set, CAR_LENGTH, p, t.idm):
            m.lane = here

    def frame(self, throttle: float = 0.0, brake: float = 0.0, steer: float = 0.0,
              rng: np.random.Generator | None = None) -> FrameEvents:
        """Advance one frame: the ego's speed rules, then traffic (with the scripted robot) and pedestrians."""
        p, m = self.rspec.motion, self.motion
        self._check_lane_change()
        idx, gap = self._in_lane_ahead()
        self._stop_rule(idx, gap)
        lead_gap = float(gap[0]) if len(gap) and gap[0] > -CAR_LENGTH / 2 else np.inf
        v_lead = float(self.traffic.v[idx[0]]) if np.isfinite(lead_gap) else 0.0
        accel = longitudinal_accel(m, lead_gap, v_lead, p)
        v = speed_step(m, accel, self.dt)
        self.last_accel = (v - m.v) / self.dt
        self._v_prev = m.v
        m.v = v
        s, d, _ = self.ego_frenet
        self._s_prev = s
        target = float(self.road.spec.lane_d[m.lane])
        dd = lateral_step(d, target, v, self.dt, p)
        s, d = s + v * self.dt, d + dd
        x, y, h = self.road.frenet_to_world(s, d)
        yaw = float(h) + float(np.arctan2(dd / self.dt, max(v, 0.1)))
        self.ego.x, self.ego.y, self.ego.yaw, self.ego.v = float(x), float(y), yaw, v
        self.ego_frenet = (float(s), float(d), float(h))
        v_script = float(self.traffic.v[SCRIPTED]) if self.traffic.n else 0.0
        d_script = float(self.traffic.d[SCRIPTED]) if self.traffic.n else 0.0
        self.traffic.step(self.dt, self._others())
        self._script(v_script, d_script)
        t = self.traffic
        veh_s = np.concatenate([t.s, [s]])
        veh_dir = np.concatenate([t.direction, [1]])
        veh_v = np.concatenate([t.v, [v]])
        self.pedestrians.step(self.dt, veh_s, veh_dir, veh_v, rng,
                              block=([s], [d], [CAR_LENGTH / 2], [CAR_WIDTH / 2]))
        self._write_poses()
        mujoco.mj_collision(self.model, self.data)
        self.frames += 1
        self._measure(s)
        return FrameEvents(*self._contacts(), radar=np.inf)

    def _measure(self, s: float) -> None:
        r = self.record
        if r.hazard_frame < 0 or r.done:
            return
        if r.brake_frame < 0 and self.last_accel < -self.rspec.stop.hard_decel:
            r.brake_frame, r.brake_s, r.v_brake = self.frames - 1, self._s_prev, self._v_prev
        if r.brake_frame >= 0 and self.motion.v <= 0.0:
            r.stop_frame, r.stop_s = self.frames, s

    # ---------------------------------------------------------------------------------------
    def render_rig(self, cameras=None) -> list[np.ndarray]:
        """RGB (H, W, 3) frames of the rig cameras (all, or the indices given)."""
        cams = range(len(self.rig)) if cameras is None else cameras
        return [self.rig[i].rgb(self.data) for i in cams]

    def rig_boxes(self, cameras=None) -> list[tuple[np.ndarray, np.ndarray]]:
        cams = range(len(self.rig)) if cameras is None else cameras
        return [self.rig[i].boxes(self.data) for i in cams]

    def close(self) -> None:
        for c in self.rig:
            c.close()
        super().close()


__all__ = ["RigSpec", "RobotWorld", "RobotWorldSpec", "SCENARIO_KINDS", "Scenario", "StopRecord", "StopRule",
           "scenario_for_seed"]
