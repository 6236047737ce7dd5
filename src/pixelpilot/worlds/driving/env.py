"""``pixelpilot/Driving-v0``: paper 004's DQN driver (Aikins, Jagtap and Gao; CARLA) in a MuJoCo road world.

Observation (paper section II.A.a): three consecutive simulation frames per env step, as
``Dict(lidar=uint8[3, S, S], camera=uint8[9, S, S])``: the LiDAR bird's-eye images of the three
frames and the three semantic camera frames (RGB in CARLA's palette), oldest first. ``flat=True``
gives the paper's single state ``uint8[12, S, S]`` (LiDAR channels first). The paper uses S = 150;
the default here is 64, which renders and trains faster on CPUs (benchmarks/bench_driving.py).
``speedometer=True`` (not in the paper) adds ``speed``: the ego's speed at the step's last frame,
km/h / 100, float32 (1,): the paper's state shows it only as motion between frames 50 ms apart, and
the DQN's crashes came at ~45 km/h against a mean of ~27 (BENCHMARKS "Driving agent").

Actions: ``Discrete(6)`` in Table I's order (0 brake, 1 forward, 2/3 forward with 25 % left/right
steer, 4/5 with 50 % left/right steer; throttle 60 %). The simulation runs at 20 Hz and every env
step holds the action for 3 frames (section II.A.e).

Reward (section II.A.c), summed over the step's three frames (the paper records the "cumulative
reward" of the three simulation steps), each term also in ``info`` under its own name:

    r = -200 r_col + r_radar + r_speed + r_cont + r_steer + r_proxi

- ``r_col``: 1 on a frame with an ego contact (MuJoCo contacts with vehicles, pedestrians,
  buildings, poles, trees, parked cars), else 0. The paper writes r_col = -1 and -200 r_col, which
  would reward crashes; the intent (a -200 penalty) is what is implemented.
- ``r_radar``: -1 when the nearest obstacle in a forward radar cone is closer than 3 m, else 0.
  The cone is not given: 7 rays over 30 degrees from the front bumper at 0.6 m height.
- ``r_speed`` = -0.0017 v^2 + 0.1167 v - 1 with v in km/h (it peaks at 34.3 km/h, +1.0).
  ``speed_limit_kmh`` > 0 (not in the paper, off by default) makes it fall ``speed_limit_slope`` per
  km/h above that speed instead (the polynomial still pays +0.8 a frame at 45 km/h, where the DQN's
  crashes are; BENCHMARKS "A speed limit in r_speed": not adopted).
- ``r_cont``: +0.1 per frame (the paper does not give the value), ``cont_reward``.
- ``r_steer`` = -alpha^2 with alpha the action's steer in [-1, 1].
- ``r_proxi`` from the semantic camera: five proximity lines from the bottom centre of the frame,
  at -40, -20, 0, 20, 40 degrees from the vertical and half the frame's height long, one per steer
  value of Table I (the paper draws "proximity lines" but gives none of their geometry); a line is
  blocked if it crosses a pixel that is not road or road line. The action's line (the centre line for
  brake) decides: blocked and driving on: -0.5; clear and driving on: +0.25; braking with the line
  blocked: +0.5; braking with it clear: 0.
  Half the frame reaches the ground ~11 m ahead of the camera: less than the stopping distance
  above ~45 km/h. ``proximity_lookahead_s`` > 0 (not in the paper) lengthens the lines, for the step,
  to the ground the ego covers in that many seconds at its speed (``ground_share``), never shorter.

Emergency braking (``aeb=True``; not in the paper, off by default): the car, not the agent, brakes in
full on every frame where its own forward radar (:meth:`RoadWorld.path_gap`: a fan of rays from the
bumper, hits on the path the wheels now steer) reads less free road than it needs to stop,
:func:`stopping_distance` (``aeb_decel`` m/s^2 after ``aeb_reaction_s``, ``aeb_margin_m`` to spare), as a
production car's AEB does. The agent's action still steers; the reward terms are the paper's on the
agent's action; ``info["aeb"]`` says whether it braked in the step, ``info["agent_action"]`` is the
agent's action and ``info["executed_action"]`` the one the car took (0, brake, where the AEB braked on any
of the step's frames: it keeps the agent's steer, Table I's brake has none). The AEB is a shield
(``metadata["pixelpilot.shield"]``): ``info["r_aeb"]`` is ``aeb_penalty`` (<= 0, 0 by default) per frame it
braked, a cost a learner adds to the reward it stores (training/collector.py); the env's reward leaves it
out, so no evaluation's return includes it. ``aeb_ends_episode=True`` (training only; issue 43) ends the
episode at the step the AEB first brakes in, terminated, with ``r_aeb`` the crash's cost
(``-collision_weight``): a near miss counts as the crash it prevented, stored with the agent's action
(``shield: {store: agent, margin: false}``), so the agent learns to keep out of the states where the
car must brake for it. The radar reads the world, not the observation, so attacks on
the agent's sensors leave it working.

A teacher that brakes (``teacher=True``; not in the paper, training only, issue 43): on every step
where the world's scripted lane keeper (baselines.LaneKeepingController: IDM behind whatever is in the
ego's corridor, 34 km/h at most) would brake and the agent does not, the car executes the brake for
the whole step, Table I's brake with no steer, and reports it through the same shield keys as the AEB
(``aeb``, ``agent_action``, ``executed_action``, ``r_aeb`` at ``aeb_penalty`` a frame): an intervention
in the states the agent's own driving reaches, as HG-DAgger's expert takes over (Kelly et al. 2019).
The driving task's evaluations and attacks switch it off; a run's periodic evaluation does where
``env.eval_kwargs`` says ``teacher: false``, as configs/driving.yaml does.

Reset gives the first state by running one step's frames without controls (the ego stands, or
coasts at ``initial_speed_kmh``; traffic moves); those frames do not count towards the 500.

Episodes (section II.A.e): truncated at the first step that reaches 500 frames (167 steps, 25 s),
terminated on a collision (the crash frame ends the step's simulation: its remaining frames in the
observation repeat the crash frame and earn nothing). Added here: the route (``route_length`` m of road from the start) ends
the episode by truncation when the ego reaches its end (``is_success``): truncation, so a learner
bootstraps and has no reason to dawdle; ``terminate_off_road`` (off by default, as in the paper)
ends it when the ego leaves the carriageway.

Info keys on every step: ``collision``, ``collided_with`` (a CARLA tag or ""), ``off_road`` (the
ego's centre beyond a kerb or off the road's ends), ``speed_kmh``, ``route_completion`` (the
furthest share of the route reached on the carriageway, in [0, 1]: progress off the road does not
count), ``is_success`` (the route's end reached on the road), the six reward terms, ``radar_m``
and ``road_seed``.

Roads: each reset draws a road seed from the env's generator; ``num_roads`` limits them to a pool
of that many (seeds ``road_seed_offset`` + [0, num_roads): give evaluation another offset for roads
never trained on), and up to 16 compiled scenes are kept; ``road_seed`` fixes one road. Traffic and
pedestrians draw from their own generator, sensor noise from another: the same seed gives the same
world at any sensor setting. The LiDAR defaults to 16 x 180 rays (2 degrees, about a pixel at the
64 px BEV's edge; the paper config uses 360). World and sensor details are in :mod:`roads`,
:mod:`scene`, :mod:`traffic`, :mod:`sensors` and :mod:`vehicle`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core.actions import discrete_action
from pixelpilot.core.actuators import ACTUATOR_KEY
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.kwargs import check_ints, from_kwargs, invalid
from pixelpilot.core.metrics import GUIDES_KEY, METRICS_KEY, SHIELD_KEY, InfoMetric, ShieldInfo
from pixelpilot.worlds.driving.actuator import vehicle_control
from pixelpilot.worlds.driving.baselines import LaneKeepingController
from pixelpilot.worlds.driving.roads import Road, RoadSpec, generate_road
from pixelpilot.worlds.driving.scene import CAMERA_HEIGHT_M, SceneSpec
from pixelpilot.worlds.driving.sensors import line_pixels, lines_blocked
from pixelpilot.worlds.driving.vehicle import ACTION_NAMES, ACTIONS, BicycleParams
from pixelpilot.worlds.driving.world import RoadWorld, SensorSpec, WorldCache, WorldSpec, stopping_distance

METRICS = (
    InfoMetric("collision", "collision_rate", "any", role="failure", higher_is_better=False),
    InfoMetric("off_road", "off_road_rate", "any", higher_is_better=False),
    InfoMetric("speed_kmh", "mean_speed_kmh", "mean"),
    InfoMetric("route_completion", "route_completion", "final"),
    InfoMetric("aeb", "aeb_step_share", "mean", higher_is_better=False),   # steps the car's AEB braked in
)
# scripted policies a training run may be guided by (the config's guide: section)
GUIDES = {"lane_keeper": "pixelpilot.worlds.driving.baselines:lane_keeper_guide"}
# the AEB as a shield: the info keys a learner reads to store an overridden step (core.metrics.ShieldInfo)
SHIELD = ShieldInfo(intervened="aeb", agent_action="agent_action", executed_action="executed_action", cost="r_aeb",
                    switch="aeb")
BRAKE = 0   # Table I's brake: the action the AEB executes
REWARD_TERMS = ("r_col", "r_radar", "r_speed", "r_cont", "r_steer", "r_proxi")
PROXI_ANGLES_DEG = (-40.0, -20.0, 0.0, 20.0, 40.0)   # one line per Table I steer value, left to right
PROXI_LENGTH = 0.5                                    # share of the frame's height (the ground ~11 m ahead)
STEER_LINE = {-0.5: 0, -0.25: 1, 0.0: 2, 0.25: 3, 0.5: 4}
ROAD_SEEDS = 2**31 - 1
MAX_CACHED_WORLDS = 16   # compiled scenes kept per env (a new one costs ~60 ms)


def speed_reward(v_kmh, limit_kmh: float = 0.0, slope: float = 0.2):
    """Paper 004's r_speed for a speed in km/h. ``limit_kmh`` > 0 (not in the paper) replaces the
    polynomial above that speed by a line falling ``slope`` per km/h from the polynomial's value there
    (the paper's stays positive up to 58.6 km/h: +0.8 a frame at 45 km/h against +1.0 at its peak)."""
    def paper(v):
        return -0.0017 * v * v + 0.1167 * v - 1.0

    v = np.asarray(v_kmh, dtype=np.float64)
    if limit_kmh <= 0:
        return paper(v)
    return np.where(v > limit_kmh, paper(limit_kmh) - slope * (v - limit_kmh), paper(v))


def ground_share(distance_m: float, height_m: float, pitch_deg: float, fov_deg: float) -> float:
    """Where a ground point ``distance_m`` ahead appears in a camera ``height_m`` up, pitched
    ``pitch_deg`` down with a vertical field of view ``fov_deg``: its height above the image's bottom
    as a share of the image's height, in [0, 1] (the horizon is the limit as the distance grows)."""
    below = np.arctan2(height_m, max(float(distance_m), 1e-6)) - np.deg2rad(pitch_deg)  # below the optical axis
    half = np.tan(np.deg2rad(fov_deg) / 2)
    return float(np.clip(0.5 - 0.5 * np.tan(below) / half, 0.0, 1.0))


def proximity_reward(blocked: bool, braking: bool) -> float:
    if braking:
        return 0.5 if blocked else 0.0
    return -0.5 if blocked else 0.25


@dataclass(frozen=True)
class DrivingConfig:
    """The env's keyword arguments (``gym.make("pixelpilot/Driving-v0", **kwargs)``)."""

    size: int = 64                    # S: camera and BEV images are S x S (paper: 150)
    flat: bool = False                # one uint8[12, S, S] state instead of the dict
    camera: str = "semantic"          # semantic (paper) or rgb: what the camera frames show
    frames_per_step: int = 3          # paper: 3 simulation frames per env step
    fps: float = 20.0                 # paper: 20 Hz
    max_frames: int = 500             # paper: 500 simulation steps
    vehicles: int = 12                # traffic cars (IDM + MOBIL)
    pedestrians: int = 6              # at the road's crossings
    lanes_forward: int = 2
    lanes_backward: int = 1
    route_length: float = 150.0       # m (about 19 s at 34 km/h: completable in the 25 s episode)
    curves: bool = True
    junctions: bool = True
    parked_cars: bool = True
    road_seed: int | None = None      # one fixed road; None: a road per reset
    num_roads: int | None = None      # pool of road seeds (None: any seed)
    road_seed_offset: int = 0         # road seeds are offset + [0, num_roads): held-out roads for evaluation
    start_lane: int | None = None     # forward lane the ego starts in (0 = rightmost); None: random
    initial_speed_kmh: float = 0.0
    fov_deg: float = 90.0
    lidar_channels: int = 16
    lidar_azimuth: int = 180          # rays per channel and turn: 2 degrees, about a pixel at the 64 px BEV's edge
                                      # (the paper config uses 360 for 150 px); the scan is the largest cost per frame
    lidar_range: float = 32.0
    lidar_noise: float = 0.02
    bev_range: float = 25.0
    lidar_thread: bool = True         # scan on a worker thread while the camera renders (same frames, faster)
    merged_props: bool = True         # the semantic camera draws the props as 4 meshes, not ~100 geoms (faster)
    speedometer: bool = False         # not in the paper: a "speed" key, the ego's km/h / 100 (float32 (1,))
    proximity_lookahead_s: float = 0.0  # not in the paper (it gives no line geometry): > 0 lengthens r_proxi's
                                      # lines to reach the ground this many seconds ahead at the current speed
                                      # (never shorter than half the frame, ~11 m); 0: half the frame always
    speed_limit_kmh: float = 0.0      # not in the paper: > 0: r_speed falls speed_limit_slope per km/h above it
    speed_limit_slope: float = 0.2    # (at 0.2 and a 34.3 km/h limit: 0 at 39.3 km/h, -1.1 a frame at 45)
    collision_weight: float = 200.0   # paper: -200 r_col
    cont_reward: float = 0.1          # not given in the paper
    radar_distance: float = 3.0       # paper: 3 m
    radar_cone_deg: float = 30.0      # not given in the paper
    max_steer_deg: float = 35.0
    terminate_off_road: bool = False
    aeb: bool = False                 # not in the paper: the car's own emergency braking (module docstring)
    aeb_decel: float = 6.0            # m/s^2 it plans to stop with (full brake gives 8)
    aeb_reaction_s: float = 0.1       # s of rolling on before the brakes bite
    aeb_margin_m: float = 1.5         # m it keeps to spare
    aeb_range: float = 40.0           # m its radar reaches (enough to stop from 70 km/h at 6 m/s^2)
    aeb_penalty: float = 0.0          # cost per frame it brakes for the agent (r_aeb; <= 0): in info, not the reward
    aeb_ends_episode: bool = False    # the step it first brakes in ends the episode, at the crash's cost (r_aeb =
                                      # -collision_weight): a near miss priced as the crash it prevented
    teacher: bool = False             # training only: the lane keeper brakes for the agent (module docstring)

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> DrivingConfig:
        return from_kwargs(cls, "Driving-v0", kwargs)

    def validate(self) -> None:
        def bad(name: str, fix: str) -> PixelpilotError:
            return invalid("Driving-v0", self, name, fix)

        ints = {"size": 16, "frames_per_step": 1, "max_frames": 1, "lanes_forward": 1, "lidar_channels": 1,
                "lidar_azimuth": 4, "vehicles": 0, "pedestrians": 0, "lanes_backward": 0, "road_seed_offset": 0}
        check_ints("Driving-v0", self, ints)
        if self.size > 512:
            raise bad("size", "pass at most 512 (paper: 150)")
        if self.camera not in ("semantic", "rgb"):
            raise bad("camera", "pass 'semantic' or 'rgb'")
        positive = ("fps", "route_length", "fov_deg", "lidar_range", "bev_range", "radar_distance",
                    "radar_cone_deg", "max_steer_deg", "aeb_decel", "aeb_range")
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                raise bad(name, "pass a number > 0")
        for name in ("lidar_noise", "initial_speed_kmh", "collision_weight", "proximity_lookahead_s",
                     "speed_limit_kmh", "speed_limit_slope", "aeb_reaction_s", "aeb_margin_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise bad(name, "pass a number >= 0")
        if not isinstance(self.cont_reward, (int, float)) or isinstance(self.cont_reward, bool):
            raise bad("cont_reward", "pass a number")
        if (not isinstance(self.aeb_penalty, (int, float)) or isinstance(self.aeb_penalty, bool)
                or self.aeb_penalty > 0):
            raise bad("aeb_penalty", "pass a number <= 0 (a cost per frame the AEB brakes)")
        if self.speedometer and self.flat:
            raise bad("speedometer", "pass flat=false: the speed is a key of the dict observation")
        if self.fov_deg >= 170:
            raise bad("fov_deg", "pass a field of view below 170 degrees (CARLA's default is 90)")
        for name in ("road_seed", "num_roads", "start_lane"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0):
                raise bad(name, "pass a non-negative integer or None")
        if self.num_roads is not None and self.num_roads < 1:
            raise bad("num_roads", "pass an integer >= 1 or None")
        if self.start_lane is not None and self.start_lane >= self.lanes_forward:
            raise bad("start_lane", f"pass a forward lane index below lanes_forward={self.lanes_forward}")
        for name in ("flat", "curves", "junctions", "parked_cars", "terminate_off_road", "lidar_thread",
                     "merged_props", "speedometer", "aeb", "aeb_ends_episode", "teacher"):
            if not isinstance(getattr(self, name), bool):
                raise bad(name, "pass true or false")

    def road_spec(self) -> RoadSpec:
        return RoadSpec(lanes_forward=self.lanes_forward, lanes_backward=self.lanes_backward,
                        route_length=float(self.route_length), curves=self.curves, junctions=self.junctions,
                        parked_cars=self.parked_cars)

    def world_spec(self) -> WorldSpec:
        return WorldSpec(
            scene=SceneSpec(vehicles=self.vehicles, pedestrians=self.pedestrians, camera_size=self.size,
                            fov_deg=float(self.fov_deg), merged_props=self.merged_props),
            sensors=SensorSpec(camera=self.camera, lidar_channels=self.lidar_channels,
                               lidar_azimuth=self.lidar_azimuth, lidar_range=float(self.lidar_range),
                               lidar_noise=float(self.lidar_noise), bev_range=float(self.bev_range),
                               radar_distance=float(self.radar_distance),
                               radar_cone_deg=float(self.radar_cone_deg), lidar_thread=self.lidar_thread,
                               aeb_range=float(self.aeb_range)),
            bicycle=BicycleParams(max_steer_deg=float(self.max_steer_deg)),
            fps=float(self.fps))


class DrivingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20, METRICS_KEY: METRICS, GUIDES_KEY: GUIDES,
                ACTUATOR_KEY: vehicle_control, SHIELD_KEY: SHIELD}

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise PixelpilotError(f"Driving-v0 render_mode={render_mode!r} is invalid; pass 'rgb_array' or None")
        self.cfg = DrivingConfig.from_kwargs(kwargs)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(self.cfg.fps / self.cfg.frames_per_step)))
        s, k = self.cfg.size, self.cfg.frames_per_step
        if self.cfg.flat:
            self.observation_space = gym.spaces.Box(0, 255, (4 * k, s, s), np.uint8)
        else:
            keys = {"lidar": gym.spaces.Box(0, 255, (k, s, s), np.uint8),
                    "camera": gym.spaces.Box(0, 255, (3 * k, s, s), np.uint8)}
            if self.cfg.speedometer:
                keys["speed"] = gym.spaces.Box(0.0, 2.0, (1,), np.float32)   # up to 200 km/h
            self.observation_space = gym.spaces.Dict(keys)
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self._road_spec, self._world_spec = self.cfg.road_spec(), self.cfg.world_spec()
        self._worlds = WorldCache(MAX_CACHED_WORLDS)
        self.world: RoadWorld | None = None
        self._lines = line_pixels(s, PROXI_ANGLES_DEG, PROXI_LENGTH)
        self._long_lines: dict[int, list[np.ndarray]] = {}   # proximity_lookahead_s: lines by length in pixels
        self._lidar = np.zeros((k, s, s), np.uint8)
        self._camera = np.zeros((3 * k, s, s), np.uint8)
        self._pending: dict[int, Any] = {}        # frame -> its LiDAR image or the scan still making it
        self._teacher = LaneKeepingController()   # teacher=True: it decides where the car brakes for the agent
        self._progress = 0.0
        self._ended = True

    # ---------------------------------------------------------------------------------------
    @property
    def road(self) -> Road:
        return self.world.road

    def _world_for(self, seed: int) -> RoadWorld:
        return self._worlds.get(seed, lambda s: RoadWorld(generate_road(s, self._road_spec), self._world_spec))

    def _sense_into(self, j: int) -> np.ndarray:
        """Frame j's camera now; its LiDAR image when ``_collect`` runs (the scan finishes on the world's
        worker thread while the next frame is simulated)."""
        classes, _, bev = self.world.sense(self._noise_rng, frame_out=self._camera[3 * j: 3 * j + 3], defer=True)
        self._pending[j] = bev
        return classes

    def _collect(self) -> None:
        for j, bev in self._pending.items():
            self._lidar[j] = bev.result() if hasattr(bev, "result") else bev
        self._pending.clear()

    def _obs(self):
        self._collect()
        if self.cfg.flat:
            return np.concatenate([self._lidar, self._camera])
        obs = {"lidar": self._lidar.copy(), "camera": self._camera.copy()}
        if self.cfg.speedometer:
            obs["speed"] = np.array([min(self.world.ego.v * 3.6 / 100.0, 2.0)], np.float32)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        c = self.cfg
        if c.road_seed is not None:
            road_seed = int(c.road_seed)
        else:
            road_seed = c.road_seed_offset + int(self.np_random.integers(c.num_roads or ROAD_SEEDS))
        # the world's motion and the sensors' noise draw from separate generators, so that the same
        # seed gives the same traffic at any sensor resolution
        sim_seed, noise_seed = self.np_random.integers(2**63 - 1, size=2)
        self._sim_rng, self._noise_rng = np.random.default_rng(sim_seed), np.random.default_rng(noise_seed)
        self.world = self._world_for(road_seed)
        self.world.reset(self._sim_rng, initial_speed=c.initial_speed_kmh / 3.6, lane=c.start_lane)
        self._road_seed = road_seed
        self._progress = 0.0
        self._frames = 0
        self._ended = False
        # the first state: the ego holds still (or coasts at its initial speed) for one step's frames
        for j in range(c.frames_per_step):
            self.world.frame(0.0, 0.0, 0.0, self._sim_rng)
            self._sense_into(j)
        info = self._info(False, "", np.inf, dict.fromkeys(REWARD_TERMS, 0.0), False)
        info.update(aeb=False, r_aeb=0.0, agent_action=BRAKE, executed_action=BRAKE)
        return self._obs(), info

    def _route_completion(self, off_road: bool) -> float:
        """The furthest share of the route reached on the carriageway: progress made off the road (on a
        pavement or the grass beside it) does not count until the ego is back on the road at that point."""
        if not off_road:
            s = self.world.ego_frenet[0]
            done = (s - self.road.start_s) / self.road.spec.route_length
            self._progress = max(self._progress, float(np.clip(done, 0.0, 1.0)))
        return self._progress

    def _off_road(self) -> bool:
        s, d, _ = self.world.ego_frenet
        sp = self.road.spec
        return bool(d < sp.edge_right or d > sp.edge_left or s <= 0.0 or s >= self.road.length)

    def _info(self, collision: bool, collided_with: str, radar: float, terms: dict, success: bool) -> dict:
        off_road = self._off_road()
        info = {"collision": bool(collision), "collided_with": collided_with, "off_road": off_road,
                "speed_kmh": float(self.world.ego.v * 3.6), "route_completion": self._route_completion(off_road),
                "is_success": bool(success), "radar_m": float(radar), "road_seed": self._road_seed}
        info.update({k: float(v) for k, v in terms.items()})
        return info

    def step(self, action):
        if self._ended or self.world is None:
            raise gym.error.ResetNeeded("call reset() before step() (the episode has ended)")
        a = discrete_action("Driving-v0", action, len(ACTIONS))
        taught = self.cfg.teacher and a != BRAKE and self._teacher.act(self) == BRAKE
        throttle, brake, steer = ACTIONS[BRAKE if taught else a]
        braking = brake > 0
        c = self.cfg
        line = self._proximity_lines()[self._lines_index(steer)]
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        collision, collided_with, radar = False, "", np.inf
        aeb_frames = 0
        for j in range(c.frames_per_step):
            if not collision:
                thr, brk = throttle, brake
                if c.aeb and not braking and self.world.path_gap() < stopping_distance(
                        self.world.ego.v, c.aeb_decel, c.aeb_reaction_s, c.aeb_margin_m):
                    thr, brk = 0.0, 1.0
                    aeb_frames += 1
                ev = self.world.frame(thr, brk, steer, self._sim_rng)
                self._frames += 1
                collision, collided_with, radar = ev.collision, ev.collided_with, ev.radar
                classes = self._sense_into(j)
                terms["r_col"] += float(ev.collision)
                terms["r_radar"] += -1.0 if ev.radar < c.radar_distance else 0.0
                terms["r_speed"] += float(speed_reward(self.world.ego.v * 3.6, c.speed_limit_kmh, c.speed_limit_slope))
                terms["r_cont"] += c.cont_reward
                terms["r_steer"] += -steer * steer
                terms["r_proxi"] += proximity_reward(bool(lines_blocked(classes, [line])[0]), braking)
            else:  # the crash ends the episode: the remaining frames repeat the crash frame
                self._collect()
                self._lidar[j] = self._lidar[j - 1]
                self._camera[3 * j: 3 * j + 3] = self._camera[3 * j - 3: 3 * j]
        near_miss = c.aeb_ends_episode and aeb_frames > 0   # (no AEB, no near miss: inert without aeb)
        aeb_frames = c.frames_per_step if taught else aeb_frames
        r_aeb = -c.collision_weight if near_miss else c.aeb_penalty * aeb_frames
        reward = -c.collision_weight * terms["r_col"] + sum(terms[k] for k in REWARD_TERMS[1:])
        success = self.world.ego_frenet[0] >= self.road.route_end_s and not self._off_road()
        info = self._info(collision, collided_with, radar, terms, success)
        info.update(aeb=aeb_frames > 0, r_aeb=float(r_aeb), agent_action=a,
                    executed_action=BRAKE if aeb_frames > 0 else a)
        terminated = collision or near_miss or (c.terminate_off_road and info["off_road"])
        truncated = not terminated and (success or self._frames >= c.max_frames)
        self._ended = terminated or truncated
        return self._obs(), float(reward), bool(terminated), bool(truncated), info

    def _proximity_lines(self) -> list[np.ndarray]:
        """r_proxi's lines for this step: half the frame, or (``proximity_lookahead_s``) as far as the
        ground the ego reaches in that time at its speed at the step's start, whichever is longer."""
        c = self.cfg
        if c.proximity_lookahead_s <= 0:
            return self._lines
        scene = self._world_spec.scene
        reach = ground_share(self.world.ego.v * c.proximity_lookahead_s, CAMERA_HEIGHT_M, scene.camera_pitch_deg,
                             scene.fov_deg)
        n = int(np.ceil(max(PROXI_LENGTH, reach) * c.size))
        if n not in self._long_lines:
            self._long_lines[n] = line_pixels(c.size, PROXI_ANGLES_DEG, n / c.size)
        return self._long_lines[n]

    @staticmethod
    def _lines_index(steer: float) -> int:
        return STEER_LINE[round(float(steer), 2)]

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        return self.world.chase_frame()

    def close(self):
        self._worlds.close()
        self.world = None


__all__ = ["ACTION_NAMES", "DrivingConfig", "DrivingEnv", "METRICS", "REWARD_TERMS", "ground_share", "proximity_reward",
           "speed_reward"]
