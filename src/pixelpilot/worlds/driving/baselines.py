"""Reference policies for Driving-v0 that read the world's ground truth (no learner involved).

- :class:`LaneKeepingController`: an upper reference. Pure pursuit (Coulter 1992) on the centre of
  the lane the ego started in gives a wheel angle, rounded to the nearest of Table I's steer values;
  IDM (the traffic's own model) towards the r_speed optimum, 34 km/h, behind the nearest car or
  pedestrian in the ego's corridor decides between driving on and full braking (Table I has no
  gentler brake). It never changes lanes and does not see the sensors.
- :class:`RandomPolicy`: uniform over the six actions.

``run_episode(env, policy, seed)`` plays one episode and returns its declared metrics and return.
"""

from __future__ import annotations

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.driving.traffic import IDMParams, idm_acceleration
from pixelpilot.worlds.driving.vehicle import ACTIONS, EGO_DIMENSIONS

STEERS = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
STEER_ACTION = {-0.5: 4, -0.25: 2, 0.0: 1, 0.25: 3, 0.5: 5}
BRAKE = 0


class RandomPolicy:
    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)

    def act(self, env) -> int:
        return int(self.rng.integers(len(ACTIONS)))


class LaneKeepingController:
    def __init__(self, target_kmh: float = 34.0, lookahead_time: float = 0.9, min_lookahead: float = 6.0,
                 idm: IDMParams = IDMParams(time_gap=1.2, s0=3.0, b_comf=3.0), brake_below: float = -1.0):
        self.target = target_kmh / 3.6
        self.lookahead_time, self.min_lookahead = lookahead_time, min_lookahead
        self.idm, self.brake_below = idm, brake_below

    def steer_command(self, world) -> float:
        """CARLA steer in [-1, 1] that pure pursuit wants (before rounding to Table I's values)."""
        road, ego = world.road, world.ego
        s, _, _ = world.ego_frenet
        d_lane = road.spec.lane_d[world.start_lane]
        ld = max(self.min_lookahead, self.lookahead_time * ego.v)
        x, y, _ = road.frenet_to_world(s + ld, d_lane)
        alpha = np.arctan2(float(y) - ego.y, float(x) - ego.x) - ego.yaw
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        p = world.spec.bicycle
        delta = np.arctan2(2.0 * p.wheelbase * np.sin(alpha), ld)
        return float(np.clip(-delta / np.deg2rad(p.max_steer_deg), -1.0, 1.0))

    def gap_ahead(self, world) -> tuple[float, float]:
        """(bumper gap, speed along the road) of the nearest car or pedestrian in the ego's corridor."""
        s, d, _ = world.ego_frenet
        t, p = world.traffic, world.pedestrians
        ring = world.road.length
        ego_half_len, ego_half_w = EGO_DIMENSIONS[0] / 2, EGO_DIMENSIONS[1] / 2
        gaps, speeds = [np.inf], [0.0]
        if t.n:
            ahead = np.mod(t.s - s, ring)
            near = (np.abs(t.d - d) < t.width / 2 + ego_half_w + 0.3) & (ahead < ring / 2)
            gaps += list(ahead[near] - t.length / 2 - ego_half_len)
            speeds += list((t.direction * t.v)[near])
        if p.active:
            ahead = np.mod(p.s - s, ring)
            sp = world.road.spec
            on_road = (p.d > sp.edge_right) & (p.d < sp.edge_left)
            # yield to anyone on the carriageway near the corridor, or crossing towards it who gets
            # there before the ego is past (the ego counted at >= 5 m/s, with a 1.5 s margin)
            v_pass = max(world.ego.v, 5.0)
            to_corridor = np.maximum(np.abs(d - p.d) - 3.0, 0.0) / np.maximum(p.speed, 0.1)
            ego_past = (ahead + p.radius + 2 * ego_half_len) / v_pass + 1.5
            towards = (p.crossing & ((d - p.d) * (p.target - p.d) > 0)
                       & (np.abs(p.target - p.d) > np.abs(d - p.d)) & (to_corridor < ego_past))
            near = ((on_road & (np.abs(p.d - d) < 4.0)) | towards) & (ahead < ring / 2)
            gaps += list(ahead[near] - p.radius - ego_half_len)
            speeds += [0.0] * int(near.sum())
        k = int(np.argmin(gaps))
        return float(gaps[k]), float(speeds[k])

    def act(self, env) -> int:
        world = env.unwrapped.world
        gap, v_lead = self.gap_ahead(world)
        v = world.ego.v
        a = float(idm_acceleration(v, self.target, gap, v_lead, self.idm))
        if a < self.brake_below or v > self.target + 0.3:
            return BRAKE
        steer = float(STEERS[np.argmin(np.abs(STEERS - self.steer_command(world)))])
        return STEER_ACTION[steer]


def lane_keeper_guide(envs):
    """Guide factory (pixelpilot.training.guide): the lane keeper's action for every sub-env of a
    SyncVectorEnv of Driving-v0 envs (it reads each one's world)."""
    base = getattr(envs, "unwrapped", envs)
    if not hasattr(base, "envs"):
        raise PixelpilotError("the lane_keeper guide reads each sub-env's world; use env.vectorization sync")
    subs = [e.unwrapped for e in base.envs]
    controller = LaneKeepingController()
    return lambda: np.array([controller.act(e) for e in subs], dtype=np.int64)


def run_episode(env, policy, seed: int | None = None) -> dict:
    """One episode; returns the declared metrics' per-episode values, the return and the length."""
    env.reset(seed=seed)
    ret, steps, speeds, collision, off_road = 0.0, 0, [], False, False
    while True:
        _, r, term, trunc, info = env.step(policy.act(env))
        ret += r
        steps += 1
        speeds.append(info["speed_kmh"])
        collision |= info["collision"]
        off_road |= info["off_road"]
        if term or trunc:
            break
    return {"return": ret, "steps": steps, "collision": float(collision), "off_road": float(off_road),
            "mean_speed_kmh": float(np.mean(speeds)), "route_completion": info["route_completion"],
            "is_success": float(info["is_success"]), "collided_with": info["collided_with"]}


__all__ = ["LaneKeepingController", "RandomPolicy", "lane_keeper_guide", "run_episode"]
