"""``pixelpilot/Robot-v0``: paper 003's detector-guided mobile robot on the road world.

The ego is a mobile robot on a multi-lane road among other robots (the road world's IDM / MOBIL
traffic) and crossing pedestrians, with a scripted hazard per scenario (:mod:`world`: the robot ahead
brakes hard, or one cuts in). Actions and speed rules: :mod:`motion` (forward +5 km/h, left, right,
stop, decelerate -5 km/h; set speed in 30-80 km/h; IDM gap keeping behind the robot ahead); the
paper's stop rule: ``stop_rule`` (:class:`~pixelpilot.worlds.robot.world.StopRule`).

Cameras: a rig of ``cameras`` (paper: 8) cameras, ``camera_width`` x ``camera_height`` pixels each
(paper: 320 x 160; the CPU default is 160 x 80, a quarter of the pixels), spread ``camera_spacing_deg``
apart around the front, frames converted to YUV with OpenCV as in the paper. The DQN sees the
``front_cameras`` (the two facing forward) downscaled to ``obs_height`` x ``obs_width`` each, side by
side, as ``uint8[C, obs_height, len(front) * obs_width]``: Y, U, V and, with ``detection_channel``,
one more channel: a detection heat map (each box filled with its score). The env fills that channel
with the ground-truth boxes from the segmentation render (a perfect detector); the perception
wrapper (``DetectorHeatmapObservation`` in ``pixelpilot.perception.observation``) writes the trained
detector's boxes there instead. A heat map rather than per-camera box lists: it keeps where
the objects are in the picture, so the DQN's convolutions see hazards and free lanes in the same
layout as the pixels, and it has a fixed size whatever the number of boxes.

Reward (the paper gives none), per env step, each term in ``info``:

    r = w_progress * ds / (v_max dt_step) + w_band * [30 <= v <= 80 km/h]
        - w_collision * collision - w_hard_brake * [braking harder than hard_decel] - w_lane * lane change

Episodes end by termination on a collision, by truncation at ``max_frames`` or at the route's end.
Info keys: ``collision``, ``collided_with`` (the road world's class of what the robot hit, "" when
nothing), ``speed_kmh``, ``set_speed_kmh``, ``lane``, ``stopping``, ``scenario``
(kind), ``scenario_seed``, ``hazard`` (the scripted hazard has begun), ``stopped_for_hazard``; on a
collision ``other_ahead_m``, ``other_lateral_m`` and ``other_speed_kmh`` (the nearest other robot: along
the road, + ahead, and sideways, + left, centre to centre); and, on
the step the robot stops for the hazard, ``braking_distance_m``, ``total_stopping_distance_m``,
``hazard_speed_kmh`` and ``brake_speed_kmh`` (the speeds at hazard onset and at brake onset).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from pixelpilot.core.actions import discrete_action
from pixelpilot.core.actuators import ACTUATOR_KEY
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.kwargs import check_ints, from_kwargs, invalid
from pixelpilot.core.metrics import METRICS_KEY, InfoMetric
from pixelpilot.worlds.robot.actuator import setpoints
from pixelpilot.worlds.driving.roads import RoadSpec, generate_road
from pixelpilot.worlds.driving.scene import VEHICLE_LOOKS, SceneSpec
from pixelpilot.worlds.driving.world import WorldCache, WorldSpec
from pixelpilot.worlds.robot.motion import ACTION_NAMES, LEFT, RIGHT, MotionParams
from pixelpilot.worlds.robot.rig import box_heatmap, rgb_to_yuv
from pixelpilot.worlds.robot.world import (SCENARIO_KINDS, RigSpec, RobotWorld, RobotWorldSpec, StopRule,
                                           scenario_for_seed)

METRICS = (
    InfoMetric("collision", "collision_rate", "any", role="failure", higher_is_better=False),
    InfoMetric("speed_kmh", "mean_speed_kmh", "mean"),
    InfoMetric("stopped_for_hazard", "hazard_stop_rate", "any"),
)
REWARD_TERMS = ("r_progress", "r_band", "r_collision", "r_hard_brake", "r_lane")
MAX_CACHED_WORLDS = 8
SCENARIO_SEEDS = 2**31 - 1


@dataclass(frozen=True)
class RobotConfig:
    """The env's keyword arguments (``gym.make("pixelpilot/Robot-v0", **kwargs)``)."""

    cameras: int = 8                  # paper: 8 vision sensors
    camera_width: int = 160           # paper: 320
    camera_height: int = 80           # paper: 160
    camera_spacing_deg: float = 30.0  # yaw between neighbouring cameras (8 x 30 deg covers -105..105)
    camera_fovy_deg: float = 45.0
    front_cameras: int = 2            # the middle ones: what the DQN and the detector see each step
    obs_width: int = 80               # per front camera
    obs_height: int = 40
    detection_channel: bool = True    # append the detection heat map channel
    frames_per_step: int = 2          # 20 Hz world, a decision every 0.1 s
    fps: float = 20.0
    max_frames: int = 240             # 12 s
    vehicles: int = 8                 # other robots (IDM + MOBIL)
    pedestrians: int = 4
    lanes_forward: int = 3
    lanes_backward: int = 1
    route_length: float = 300.0
    curves: bool = True
    parked_cars: bool = True
    scenarios: tuple = SCENARIO_KINDS  # kinds drawn per seed
    scenario_seed: int | None = None  # one fixed scenario
    scenario_seeds: tuple | None = None  # the pool reset draws from (a fold's seeds)
    road_pool: int | None = 16        # roads per scenario seed: seed % road_pool (None: a road per seed)
    stop_rule: str = "auto"           # auto (paper 003's rule) or agent (only the stop action)
    reaction_s: float = 0.25
    hard_decel: float = 4.0
    a_max: float = 6.0                # m/s^2 braking limit
    lane_change_check: bool = True    # lane changes only where MOBIL's safety criterion holds (not in the paper)
    traffic_look: str = "robot"       # the other robots drawn as mobile robots (deck, wheels, mast, sensor head) or
                                      # as the road world's cars ("car": then they look like the parked cars)
    progress_reward: float = 1.0
    band_reward: float = 0.1
    collision_penalty: float = 10.0
    hard_brake_penalty: float = 0.1
    lane_change_penalty: float = 0.05

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> RobotConfig:
        return from_kwargs(cls, "Robot-v0", kwargs, tuples=("scenarios", "scenario_seeds"))

    def validate(self) -> None:
        def bad(name: str, fix: str) -> PixelpilotError:
            return invalid("Robot-v0", self, name, fix)

        ints = {"cameras": 1, "camera_width": 16, "camera_height": 16, "front_cameras": 1, "obs_width": 8,
                "obs_height": 8, "frames_per_step": 1, "max_frames": 1, "vehicles": 1, "pedestrians": 0,
                "lanes_forward": 2, "lanes_backward": 0}
        check_ints("Robot-v0", self, ints)
        if self.camera_width > 640 or self.camera_height > 480:
            raise bad("camera_width" if self.camera_width > 640 else "camera_height",
                      "pass at most 640 x 480 (paper: 320 x 160)")
        if self.front_cameras > self.cameras:
            raise bad("front_cameras", f"pass at most cameras={self.cameras}")
        for name in ("camera_spacing_deg", "camera_fovy_deg", "fps", "route_length", "a_max", "hard_decel"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                raise bad(name, "pass a number > 0")
        for name in ("reaction_s", "progress_reward", "band_reward", "collision_penalty", "hard_brake_penalty",
                     "lane_change_penalty"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise bad(name, "pass a number >= 0")
        if self.traffic_look not in VEHICLE_LOOKS:
            raise bad("traffic_look", f"pass one of: {', '.join(VEHICLE_LOOKS)}")
        if self.stop_rule not in ("auto", "agent"):
            raise bad("stop_rule", "pass 'auto' (paper 003's rule) or 'agent'")
        if not self.scenarios or any(k not in SCENARIO_KINDS for k in self.scenarios):
            raise bad("scenarios", f"pass a list of: {', '.join(SCENARIO_KINDS)}")
        for name in ("scenario_seed", "road_pool"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0):
                raise bad(name, "pass a non-negative integer or None")
        if self.scenario_seeds is not None and (
                not self.scenario_seeds or any(not isinstance(v, (int, np.integer)) or v < 0
                                               for v in self.scenario_seeds)):
            raise bad("scenario_seeds", "pass a non-empty list of non-negative integers or None")
        for name in ("detection_channel", "curves", "parked_cars", "lane_change_check"):
            if not isinstance(getattr(self, name), bool):
                raise bad(name, "pass true or false")

    def rig_spec(self) -> RigSpec:
        n, sp = self.cameras, float(self.camera_spacing_deg)
        yaws = tuple(float(sp * (i - (n - 1) / 2)) for i in range(n))[::-1]   # left (+yaw) first
        mid = (n - self.front_cameras) // 2
        return RigSpec(yaws_deg=yaws, width=self.camera_width, height=self.camera_height,
                       front=tuple(range(mid, mid + self.front_cameras)))

    def spec(self) -> RobotWorldSpec:
        rig = self.rig_spec()
        scene = SceneSpec(vehicles=self.vehicles, pedestrians=self.pedestrians, camera_size=16,
                          rig_yaws_deg=rig.yaws_deg, rig_fovy_deg=float(self.camera_fovy_deg),
                          offscreen=(self.camera_width, self.camera_height), vehicle_look=self.traffic_look)
        world = WorldSpec(scene=scene, fps=float(self.fps), ego_desired_kmh=55.0, traffic_speed_kmh=(30.0, 70.0))
        return RobotWorldSpec(world=world, rig=rig, motion=MotionParams(a_max=float(self.a_max),
                                                                           lane_change_check=self.lane_change_check),
                              stop=StopRule(mode=self.stop_rule, reaction_s=float(self.reaction_s),
                                            hard_decel=float(self.hard_decel)))

    def road_spec(self) -> RoadSpec:
        return RoadSpec(lanes_forward=self.lanes_forward, lanes_backward=self.lanes_backward,
                        route_length=float(self.route_length), curves=self.curves, junctions=False,
                        crosswalk_prob=1.0, parked_cars=self.parked_cars)


class RobotEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, METRICS_KEY: METRICS, ACTUATOR_KEY: setpoints}

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise PixelpilotError(f"Robot-v0 render_mode={render_mode!r} is invalid; pass 'rgb_array' or None")
        self.cfg = c = RobotConfig.from_kwargs(kwargs)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(c.fps / c.frames_per_step)))
        self.channels = 3 + int(c.detection_channel)
        self.observation_space = gym.spaces.Box(0, 255, (self.channels, c.obs_height, c.front_cameras * c.obs_width),
                                                np.uint8)
        self.action_space = gym.spaces.Discrete(len(ACTION_NAMES))
        self._spec, self._road_spec = c.spec(), c.road_spec()
        self._worlds = WorldCache(MAX_CACHED_WORLDS)
        self.world: RobotWorld | None = None
        self.front_rgb: list[np.ndarray] = []
        self._ended = True

    @property
    def front(self) -> tuple[int, ...]:
        return self._spec.rig.front

    def _world_for(self, road_seed: int) -> RobotWorld:
        return self._worlds.get(road_seed, lambda s: RobotWorld(generate_road(s, self._road_spec), self._spec))

    def _pick_seed(self, options: dict | None) -> int:
        c = self.cfg
        if options and "scenario_seed" in options:
            return int(options["scenario_seed"])
        if c.scenario_seed is not None:
            return int(c.scenario_seed)
        if c.scenario_seeds is not None:
            return int(c.scenario_seeds[int(self.np_random.integers(len(c.scenario_seeds)))])
        return int(self.np_random.integers(SCENARIO_SEEDS))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        c = self.cfg
        sc_seed = self._pick_seed(options)
        self.scenario = scenario_for_seed(sc_seed, tuple(c.scenarios), c.lanes_forward, c.road_pool)
        self.world = self._world_for(self.scenario.road_seed)
        self._sim_rng = np.random.default_rng([sc_seed, int(self.np_random.integers(2**31))])
        self.world.start(self.scenario, self._sim_rng)
        self._ended = False
        self._stop_reported = False
        return self._observe(), self._info(False, dict.fromkeys(REWARD_TERMS, 0.0))

    # ---------------------------------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        c, w = self.cfg, self.world
        self.front_rgb = w.render_rig(self.front)
        parts = []
        for j, rgb in enumerate(self.front_rgb):
            yuv = cv2.resize(rgb_to_yuv(rgb), (c.obs_width, c.obs_height), interpolation=cv2.INTER_AREA)
            chans = [yuv.transpose(2, 0, 1)]
            if c.detection_channel:
                boxes, _ = w.rig[self.front[j]].boxes(w.data)
                chans.append(box_heatmap(boxes, np.ones(len(boxes)), rgb.shape[:2], (c.obs_height, c.obs_width))[None])
            parts.append(np.concatenate(chans))
        return np.concatenate(parts, axis=2)

    def _info(self, collision: bool, terms: dict, collided_with: str = "") -> dict:
        w = self.world
        m, r = w.motion, w.record
        info = {"collision": bool(collision), "collided_with": collided_with, "speed_kmh": float(m.v * 3.6), "set_speed_kmh": float(m.v_set * 3.6),
                "lane": int(m.lane), "stopping": bool(m.stopping), "scenario": self.scenario.kind,
                "scenario_seed": self.scenario.seed, "hazard": bool(r.hazard_frame >= 0),
                "stopped_for_hazard": bool(r.done)}
        if collision:                                   # where the nearest other robot was at the crash
            ahead, lateral, v_other = w.nearest_robot()
            info.update(other_ahead_m=ahead, other_lateral_m=lateral, other_speed_kmh=v_other * 3.6)
        if r.done and not self._stop_reported:
            self._stop_reported = True
            info.update(braking_distance_m=float(r.stop_s - r.brake_s),
                        total_stopping_distance_m=float(r.stop_s - r.hazard_s),
                        hazard_speed_kmh=float(r.v_hazard * 3.6), brake_speed_kmh=float(r.v_brake * 3.6))
        info.update({k: float(v) for k, v in terms.items()})
        return info

    def step(self, action):
        if self._ended or self.world is None:
            raise gym.error.ResetNeeded("call reset() before step() (the episode has ended)")
        a = discrete_action("Robot-v0", action, len(ACTION_NAMES))
        c, w = self.cfg, self.world
        lane_before = w.motion.lane
        w.act(a)
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        s0 = w.ego_frenet[0]
        collision, hard, hit = False, False, ""
        for _ in range(c.frames_per_step):
            ev = w.frame(rng=self._sim_rng)
            hard = hard or w.last_accel < -c.hard_decel
            if ev.collision:
                collision, hit = True, ev.collided_with
                break
        v_max = w.rspec.motion.max_kmh / 3.6
        terms["r_progress"] = c.progress_reward * (w.ego_frenet[0] - s0) / (v_max * c.frames_per_step / c.fps)
        kmh = w.motion.v * 3.6
        terms["r_band"] = c.band_reward * float(w.rspec.motion.min_kmh - 1e-6 <= kmh <= w.rspec.motion.max_kmh + 1e-6)
        terms["r_collision"] = -c.collision_penalty * float(collision)
        terms["r_hard_brake"] = -c.hard_brake_penalty * float(hard)
        terms["r_lane"] = -c.lane_change_penalty * float(a in (LEFT, RIGHT) and w.motion.lane != lane_before)
        reward = float(sum(terms.values()))
        info = self._info(collision, terms, hit)
        terminated = collision
        truncated = not terminated and (w.frames >= c.max_frames or w.ego_frenet[0] >= w.road.route_end_s)
        self._ended = terminated or truncated
        return self._observe(), reward, bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        return self.world.chase_frame()

    def close(self):
        self._worlds.close()
        self.world = None


__all__ = ["ACTION_NAMES", "METRICS", "REWARD_TERMS", "RobotConfig", "RobotEnv"]
