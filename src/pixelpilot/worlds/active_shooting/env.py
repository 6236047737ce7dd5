"""``pixelpilot/ActiveShooting-v0``: paper 002's drone active shooting (frontal close-up of a person).

Each episode picks one person of the pool (the split's: 10 train or 4 test people, by name; or the
``people`` kwarg), turns every person of the pool to a random heading (paper 2.1: "rotated to a random
orientation so that the background appearing in the shot is different"), and places the drone in
front of the person's face, pointing at it. The agent sees the drone camera's RGB frame, uint8
``[3, size, size]`` (paper: 200x200; default 84x84 here for CPUs, see benchmarks/bench_drone.py).

Actions (paper 2.1, in its order; AirSim velocity commands held for ``action_duration`` = 0.3 s,
applied kinematically, i.e. without AirSim's acceleration lag):

====  ============  ==================================================  ======================
 id    name          motion                                              step (paper values)
====  ============  ==================================================  ======================
 0     forward       along the camera's look direction (horizontal)     0.3 m/s x 0.3 s = 0.09 m
 1     backward      against it                                          0.09 m
 2     left          to the left of the look direction                  0.09 m
 3     right         to the right                                        0.09 m
 4     up            world +z                                            0.09 m
 5     down          world -z                                            0.15 m/s -> 0.045 m
 6     rotate_left   yaw counter-clockwise                               10 deg/s x 0.3 s = 3 deg
 7     rotate_right  yaw clockwise                                       3 deg
 8     stay          nothing                                             -
====  ============  ==================================================  ======================

Reward (paper eq. 4, r_s = 90, r_p = 10, r_n = 100, d1 = 0.1, theta1 = 0.1, d2 = 1.13, theta2 = 0.4),
evaluated on the pose after the action:

* ``-r_n`` and the episode terminates when d > d2, theta > theta2, the drone collides, or the face
  leaves the frame (paper 2.1 ends the episode on each; eq. 4's "loses the human subject");
* ``(1 - d) + r_p (+ r_s if the action was stay)`` when d < d1 and theta < theta1;
* ``1 - d`` otherwise.

The failure case is checked first (eq. 4 lists it third; the cases cannot overlap with the paper's
values, but a collision inside the d1 ball is punished, not rewarded). The episode does not end on
reaching the shot: the agent is paid to hold it (r_s) until ``max_steps`` (200: 20 s at the paper's
~10 steps per second) truncates.

Choices where the paper is ambiguous (eq. 2-3), each tested in tests/active_shooting/test_env.py:

* **Target viewpoint fp** (eq. 2): the point ``shot_distance`` (1.5 m) in front of the face along the
  face normal (the ``face_<name>`` site's x axis, horizontal), at the face's height. The paper gives
  no distance; 1.5 m with ``fovy`` 45 deg frames head and shoulders ("frontal close-up").
* **td** (eq. 3, "the person's face direction with respect to the drone's camera") is the vector from
  the camera to the face, and **ld** the camera's optical axis (level: the gimbal is fixed). So theta
  says whether the camera points at the face; whether the shot is frontal is measured by d, since fp
  lies on the face normal. At fp pointing at the face both errors are 0. (The other reading, td =
  minus the face normal, would make theta a frontal-ness angle that is nonzero at the paper's start
  poses "pointing at it"; with it theta2 = 0.4 rad would end most episodes at the first step.) With
  fovy 45 deg the frame's half-width is 0.39 rad, so theta2 = 0.4 rad is about "the face leaves the
  frame" sideways.
* **Start poses** ("a random position in front of the human model's face, pointing at it"): fp plus
  an offset uniform in +-0.8 m along the face normal and across it and +-0.15 m in height
  (``start_box``), yaw pointing at the face. d2 = 1.13 = 0.8 * sqrt(2) is the corner of that box,
  and the mean start distance (~0.62 m) matches the stay baseline's 0.60 of paper Table 2. Starts with
  d >= d2 - 0.05, a collision, or an obstructed fp are redrawn (with a new heading of the person).
* **Collision**: the drone is a sphere of ``drone_radius`` (0.2 m, the quadrotor's span) around the
  camera; it collides when its distance to any geom (ground, buildings, props, people) is < 0
  (``mujoco.mj_geomDistance``).
* **is_success** is true on the last step of an episode that ends inside d1 and theta1 (the paper
  evaluates the shot the agent holds at the end); ``in_zone`` says it for every step.

Infos (every step, and at reset with zero rewards): ``distance_error`` (d, m), ``angle_error``
(theta, rad), ``in_zone``, ``is_success``, ``collision``, ``face_in_frame``, ``person``, and the
reward terms ``reward_distance`` (1 - d or 0), ``reward_proximity`` (r_p or 0), ``reward_stay``
(r_s or 0), ``reward_penalty`` (-r_n or 0), ``reward_shaping`` (below, 0 by default), which sum to
the reward; ``reward_task`` is eq. 4's reward without the shaping (what pixelpilot logs as returns).

``shaping`` > 0 or ``shaping_angle`` > 0 (not in the paper, off by default) add potential-based
shaping for training: F = shaping_gamma * phi(s') - phi(s), phi = -(shaping * d + shaping_angle *
theta), so that every move says whether it brought the drone nearer the shot (eq. 4's 1 - d changes
by only 0.09 per move beside the shot's 101 per step). After a failure phi(s') is still the pose's
(not 0 as in Ng et al. 1999): a failure near the shot is not made cheaper than eq. 4's -r_n, at the
price of exact policy invariance among failing episodes only. With ``shaping_gamma`` = 1 each move
earns ``shaping`` x (how much nearer fp it took the drone) + ``shaping_angle`` x (how much it cut
theta), an episode's shaping sums to phi(s_T) - phi(s_0), and the agent's discount makes staying far
cost (1 - gamma) x |phi| per step: a stronger pull to the shot than eq. 4's 1 - d, no longer strictly
policy-invariant. Evaluation envs run with ``shaping: 0``.

``person_scale_jitter`` j > 0 (not in the paper, off by default; training only, the task evaluates every
split with 0) draws the episode's person at 1 + U(-j, j) times their size, scaled about the feet (all
their geoms and the face site), so fp rises and falls with the face: from one frame a head's distance is
known only from its size, and a DQN trained on ten people learns a size per person that misjudges the
distance of people it has not seen (BENCHMARKS.md, "The mirror"); drawn sizes make a person's size say
nothing about who it is (0.08 held unseen heads nearer fp but did not lower the test error end to end:
BENCHMARKS.md, "People of drawn sizes"). The envs of a batch share one model: each episode's size is written into it
before anything reads the slot's geometry (``DroneWorld._use``).

``face_range`` (not in the paper, off by default; needs ``face_view``) adds ``range`` to the observation:
a rangefinder's reading, metres from the camera to the first surface along the ray through the face
view's centre (MuJoCo's ``mj_ray`` on what the camera sees; ``face_range_max`` where nothing is nearer),
as a laser or time-of-flight point sensor aimed by the face detector would read it (the task's detected
view reads it again through the centre the detector found). A head's distance then does not rest on its
size. The declared mirror leaves it as it is (``metadata[INVARIANT_KEY]``).

``ActiveShootingEnv`` is the single env; ``ActiveShootingVectorEnv`` steps ``num_envs`` episodes
(one MjData each) of one model with one renderer, with the same frames as gymnasium's SyncVectorEnv
of the single env (env i seeded ``seed + i``) and next-step autoreset.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, fields
from typing import Any

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

# isort: split
import cv2
import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding

from pixelpilot.core.actuators import ACTUATOR_KEY
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import GUIDES_KEY, METRICS_KEY, TASK_REWARD_KEY, InfoMetric
from pixelpilot.core.symmetry import INVARIANT_KEY, SYMMETRIES_KEY
from pixelpilot.worlds.active_shooting.actuator import body_frame
from pixelpilot.worlds.active_shooting.people import PEOPLE_BY_NAME, TEST_PEOPLE, TRAIN_PEOPLE, PersonSpec
from pixelpilot.worlds.active_shooting.scene import DRONE_GROUP, HIDDEN_GROUP, scene_xml

ACTION_NAMES = ("forward", "backward", "left", "right", "up", "down", "rotate_left", "rotate_right", "stay")
STAY = 8
# Mirrored left to right (transform 4 of core/symmetry.py) a frame shows the same task in the mirror
# image of the street: left and right, and rotate_left and rotate_right, swap; d and theta are the same,
# so are eq. 4's reward and the episode's ends. Training may use it (agent.symmetry_augment) and acting
# may average over it (agent.symmetry_average). The people's faces are left-right symmetric.
SYMMETRIES = {4: (0, 1, 3, 2, 4, 5, 7, 6, 8)}
INVARIANT = ("range",)   # face_range: the mirrored street's face is as far away
FACE_HALF_SIDE = 0.09   # m: half the side of a face's box, at the face site (a head is ~0.18 m wide)

METRICS = (
    InfoMetric("distance_error", "mean_distance_error", "final", higher_is_better=False),
    InfoMetric("angle_error", "mean_angle_error", "final", higher_is_better=False),
    InfoMetric("is_success", "success_rate", "any", role="success"),
    InfoMetric("collision", "collision_rate", "any", role="failure", higher_is_better=False),
)
# scripted policies a training run may be guided by (the config's guide: section)
GUIDES = {"scripted": "pixelpilot.worlds.active_shooting.baselines:scripted_guide"}
INFO_KEYS = ("distance_error", "angle_error", "in_zone", "is_success", "collision", "face_in_frame", "person",
             "reward_distance", "reward_proximity", "reward_stay", "reward_penalty", "reward_shaping",
             "reward_task")


@dataclass(frozen=True)
class DroneSettings:
    """The env's keyword arguments (shared by the single and the batched env), validated once."""

    size: int = 84                         # frame side in pixels; paper 2.1: 200
    split: str = "train"                   # train | test | all: which people the episodes draw from
    people: tuple[str, ...] | None = None  # explicit pool of people (overrides split)
    train_people: tuple[str, ...] = TRAIN_PEOPLE   # paper Fig. 2 a-j
    test_people: tuple[str, ...] = TEST_PEOPLE     # paper Fig. 2 k-n
    max_steps: int = 200                   # paper 2.1: 20 s, about 200 steps
    shot_distance: float = 1.5             # fp: this far in front of the face (not given in the paper)
    fovy: float = 45.0                     # camera vertical field of view, degrees (square frames)
    speed: float = 0.3                     # paper 2.1: m/s for forward/backward/left/right/up
    down_speed: float = 0.15               # paper 2.1: m/s for down
    yaw_rate: float = 10.0                 # paper 2.1: deg/s for the rotations
    action_duration: float = 0.3           # paper 2.1: s each velocity command is held
    start_box: tuple[float, float, float] = (0.8, 0.8, 0.15)  # start offset half-widths around fp
    turn_people: bool = True               # random heading of every person each episode
    drone_radius: float = 0.2              # collision sphere around the camera, m
    r_s: float = 90.0                      # paper eq. 4 and 2.3
    r_p: float = 10.0
    r_n: float = 100.0
    d1: float = 0.1
    theta1: float = 0.1
    d2: float = 1.13
    theta2: float = 0.4
    shaping: float = 0.0                   # potential-based shaping per metre of d (not in the paper)
    shaping_angle: float = 0.0             # ... and per radian of theta
    shaping_gamma: float = 0.95            # the agent's discount (paper section 2.2: 0.95)
    face_view: int = 0                     # > 0: observe also a face_view x face_view crop around the face
    face_view_source: int = 200            # ... cut from a frame rendered this size (paper 2.1: 200)
    face_view_jitter: int = 0              # training: the crop's centre moved by up to this many source px
    person_scale_jitter: float = 0.0       # training: the episode's person scaled by 1 +- up to this (0: off)
    face_range: bool = False               # with face_view: observe also 'range', a rangefinder aimed at the
    face_range_max: float = 5.0            # ... face view's centre (m to the first surface, up to this)
    pool: tuple[str, ...] = field(default=(), init=False)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> DroneSettings:
        names = [f.name for f in fields(cls) if f.init]
        for key in kwargs:
            if key not in names:
                near = difflib.get_close_matches(key, names, n=1)
                hint = f"did you mean '{near[0]}'?" if near else f"valid: {', '.join(names)}"
                raise PixelpilotError(f"ActiveShooting-v0 has no kwarg '{key}'; {hint}")
        for key in ("people", "train_people", "test_people", "start_box"):
            v = kwargs.get(key)
            if v is not None and not isinstance(v, (str, bytes)):
                try:
                    kwargs[key] = tuple(v)
                except TypeError:
                    raise PixelpilotError(f"kwarg '{key}' must be a list, got {v!r}") from None
        s = cls(**kwargs)
        s._validate()
        return s

    def _validate(self) -> None:
        def bad(key: str, fix: str) -> PixelpilotError:
            return PixelpilotError(f"kwarg '{key}'={getattr(self, key)!r} is invalid; {fix}")

        integer = isinstance(self.size, (int, np.integer)) and not isinstance(self.size, bool)
        if not integer or not 16 <= self.size <= 1024:
            raise bad("size", "use an integer number of pixels from 16 to 1024 (paper: 200)")
        if self.split not in ("train", "test", "all"):
            raise bad("split", "use 'train', 'test' or 'all'")
        for key in ("people", "train_people", "test_people"):
            names = getattr(self, key)
            if names is None:
                continue
            if isinstance(names, (str, bytes)):
                raise bad(key, f"give a list of names, e.g. [{names!r}]")
            unknown = [n for n in names if n not in PEOPLE_BY_NAME]
            if unknown:
                raise PixelpilotError(f"kwarg '{key}' names unknown person {unknown[0]!r}; choose from: "
                                      f"{', '.join(PEOPLE_BY_NAME)}")
            if not names or len(set(names)) != len(names):
                raise bad(key, "give at least one person, each once")
        if set(self.train_people) & set(self.test_people):
            both = sorted(set(self.train_people) & set(self.test_people))
            raise PixelpilotError(f"kwargs 'train_people' and 'test_people' share {both}; the split must be "
                                  "disjoint")
        if not isinstance(self.max_steps, (int, np.integer)) or self.max_steps < 1:
            raise bad("max_steps", "use an integer >= 1 (paper: 200)")
        for key in ("shot_distance", "speed", "down_speed", "yaw_rate", "action_duration", "drone_radius",
                    "d1", "theta1", "d2", "theta2"):
            if not isinstance(getattr(self, key), (int, float)) or not getattr(self, key) > 0:
                raise bad(key, "use a number > 0")
        if not 5.0 <= self.fovy <= 150.0:
            raise bad("fovy", "use degrees between 5 and 150")
        if len(self.start_box) != 3 or any(not isinstance(x, (int, float)) or x < 0 for x in self.start_box):
            raise bad("start_box", "give three half-widths >= 0 (along the face normal, across, up), "
                                   "e.g. [0.8, 0.8, 0.15]")
        if self.start_box[0] + self.drone_radius + 0.3 > self.shot_distance:
            raise bad("start_box", "the start box reaches into the head; keep start_box[0] <= "
                                   f"shot_distance - {self.drone_radius + 0.3:.2f}")
        if not (self.d1 < self.d2 and self.theta1 < self.theta2):
            raise bad("d1", "need d1 < d2 and theta1 < theta2")
        for key in ("r_s", "r_p", "r_n"):
            if not isinstance(getattr(self, key), (int, float)):
                raise bad(key, "use a number")
        for key in ("shaping", "shaping_angle"):
            if not isinstance(getattr(self, key), (int, float)) or getattr(self, key) < 0:
                raise bad(key, "use a number >= 0 (0: eq. 4 alone)")
        if not isinstance(self.shaping_gamma, (int, float)) or not 0.0 <= self.shaping_gamma <= 1.0:
            raise bad("shaping_gamma", "use the agent's discount, in [0, 1]")
        fv, src = self.face_view, self.face_view_source
        for key, v in (("face_view", fv), ("face_view_source", src), ("face_view_jitter", self.face_view_jitter)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise bad(key, "use an integer number of pixels")
        j = self.person_scale_jitter
        if not isinstance(j, (int, float)) or isinstance(j, bool) or not 0.0 <= j <= 0.3:
            raise bad("person_scale_jitter", "use a fraction from 0 (off) to 0.3, e.g. 0.1 (heights 1 +- 10 %)")
        if not isinstance(self.face_range, (bool, np.bool_)):
            raise bad("face_range", "use true or false")
        if self.face_range and not fv:
            raise bad("face_range", "use it with face_view (e.g. 64), whose centre the rangefinder aims at, "
                                    "or set face_range false")
        r = self.face_range_max
        if not isinstance(r, (int, float)) or isinstance(r, bool) or not 0.5 <= r <= 100.0:
            raise bad("face_range_max", "use metres from 0.5 to 100 (the farthest range the sensor reports)")
        if not 0 <= self.face_view_jitter <= src // 4:
            raise bad("face_view_jitter", f"use 0 (off) to {src // 4} source pixels (a quarter of face_view_source)")
        if fv and not (8 <= fv <= src <= 1024 and src >= self.size):
            raise PixelpilotError(f"kwarg 'face_view'={fv!r} with face_view_source={src!r} is invalid; use 0 (off) "
                                  f"or a crop of 8 px to face_view_source px, and face_view_source >= size "
                                  f"({self.size}) and <= 1024")
        splits = {"train": self.train_people, "test": self.test_people,
                  "all": self.train_people + self.test_people}
        pool = self.people if self.people is not None else splits[self.split]
        object.__setattr__(self, "pool", tuple(pool))

    @property
    def render_size(self) -> int:
        """Side of the frame the camera renders: ``face_view_source`` when the face view is on."""
        return self.face_view_source if self.face_view else self.size

    def potential(self, d: float, theta: float) -> float:
        return -(self.shaping * d + self.shaping_angle * theta)

    @property
    def step_lengths(self) -> tuple[float, float, float]:
        """(horizontal and up move m, down move m, yaw change rad) per action."""
        t = self.action_duration
        return self.speed * t, self.down_speed * t, math.radians(self.yaw_rate) * t


def apply_action(pos: np.ndarray, yaw: float, action: int, s: DroneSettings) -> tuple[np.ndarray, float]:
    """The drone pose after ``action`` (kinematic velocity command, body frame for the moves)."""
    move, down, turn = s.step_lengths
    c, sn = math.cos(yaw), math.sin(yaw)
    pos = np.array(pos, dtype=np.float64)
    if action == 0:
        pos[:2] += move * np.array([c, sn])
    elif action == 1:
        pos[:2] -= move * np.array([c, sn])
    elif action == 2:
        pos[:2] += move * np.array([-sn, c])
    elif action == 3:
        pos[:2] -= move * np.array([-sn, c])
    elif action == 4:
        pos[2] += move
    elif action == 5:
        pos[2] -= down
    elif action == 6:
        yaw += turn
    elif action == 7:
        yaw -= turn
    elif action != STAY:
        raise ValueError(f"action must be in 0..8, got {action}")
    return pos, math.atan2(math.sin(yaw), math.cos(yaw))


def look_direction(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw), math.sin(yaw), 0.0])


def errors(pos: np.ndarray, yaw: float, face: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Paper eq. 2 (distance of the camera to the target viewpoint fp) and eq. 3 (angle between the
    camera's look direction and the direction from the camera to the face). Scalar math: this runs
    twice per env step and ten times per scripted decision, where numpy's per-call cost dominates."""
    px, py, pz = float(pos[0]), float(pos[1]), float(pos[2])
    d = math.sqrt((float(target[0]) - px) ** 2 + (float(target[1]) - py) ** 2 + (float(target[2]) - pz) ** 2)
    tx, ty, tz = float(face[0]) - px, float(face[1]) - py, float(face[2]) - pz
    cos = (tx * math.cos(yaw) + ty * math.sin(yaw)) / max(math.sqrt(tx * tx + ty * ty + tz * tz), 1e-12)
    return d, math.acos(max(-1.0, min(1.0, cos)))


def face_in_frame(pos: np.ndarray, yaw: float, face: np.ndarray, fovy_deg: float) -> bool:
    """Whether the face centre projects inside the (square) frame of a level camera."""
    vx, vy, vz = float(face[0]) - float(pos[0]), float(face[1]) - float(pos[1]), float(face[2]) - float(pos[2])
    c, sn = math.cos(yaw), math.sin(yaw)
    z = vx * c + vy * sn
    if z <= 1e-6:
        return False
    t = math.tan(math.radians(fovy_deg) / 2)
    return abs(-vx * sn + vy * c) / z < t and abs(vz) / z < t


def crop_around(frame: np.ndarray, centre: tuple[float, float], side: int) -> np.ndarray:
    """The ``side`` x ``side`` window of a [3, H, W] frame centred on (column, row), shifted to stay
    inside the frame (a face at the edge is then off the crop's centre, never padded). Pure."""
    h, w = frame.shape[-2:]
    c0 = int(np.clip(round(centre[0] - side / 2), 0, w - side))
    r0 = int(np.clip(round(centre[1] - side / 2), 0, h - side))
    return np.ascontiguousarray(frame[:, r0:r0 + side, c0:c0 + side])


def project(point: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray, size: int, fovy_deg: float
            ) -> tuple[float, float]:
    """(column, row) of a world point in a square pinhole frame of a MuJoCo camera (it looks along its
    -z with +y up; ``cam_mat`` its 3x3 rotation, as ``data.cam_xmat``). Pure."""
    v = np.asarray(cam_mat, dtype=np.float64).reshape(3, 3).T @ (np.asarray(point, np.float64) - cam_pos)
    depth = max(-float(v[2]), 1e-6)
    f = (size / 2) / math.tan(math.radians(fovy_deg) / 2)
    return size / 2 + f * float(v[0]) / depth, size / 2 - f * float(v[1]) / depth


def pixel_ray(pixel: tuple[float, float], cam_mat: np.ndarray, size: int, fovy_deg: float) -> np.ndarray:
    """The unit world direction from a MuJoCo camera through (column, row) of its square pinhole frame:
    the inverse of :func:`project` (every point along it projects to ``pixel``). Pure."""
    f = (size / 2) / math.tan(math.radians(fovy_deg) / 2)
    x, y = (pixel[0] - size / 2) / f, (size / 2 - pixel[1]) / f
    ray = np.asarray(cam_mat, dtype=np.float64).reshape(3, 3) @ np.array([x, y, -1.0])
    return ray / np.linalg.norm(ray)


@dataclass
class GroundTruth:
    """What the scripted baselines may know: the drone pose and the face pose."""

    position: np.ndarray        # camera position (m)
    yaw: float                  # camera heading (rad)
    face: np.ndarray            # face site position
    normal: np.ndarray          # face normal (unit, horizontal)
    target: np.ndarray          # target viewpoint fp
    person: str


@dataclass
class _Slot:
    """One episode's state on its own MjData."""

    data: mujoco.MjData
    rng: np.random.Generator
    person: str = ""
    scale: float = 1.0                         # the person's size this episode (person_scale_jitter)
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    face: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: int = 0
    errors: tuple[float, float] = (0.0, 0.0)   # (d, theta) of the current pose
    source: np.ndarray | None = None           # the last full-size render [3, S, S] (a view of HWC; face view on)


class DroneWorld:
    """The compiled city for one pool of people, and the episode logic on any of its MjData."""

    def __init__(self, s: DroneSettings):
        self.s = s
        self.people: tuple[PersonSpec, ...] = tuple(PEOPLE_BY_NAME[n] for n in s.pool)
        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.people, s.render_size, s.fovy, s.drone_radius))
        m = self.model
        self.cam_id = m.camera("drone_cam").id
        self.drone_mocap = int(m.body("drone").mocapid[0])
        self.probe = m.geom("drone_probe").id
        self.person_mocap = {p.name: int(m.body(f"person_{p.name}").mocapid[0]) for p in self.people}
        self.face_site = {p.name: m.site(f"face_{p.name}").id for p in self.people}
        drone_body = m.body("drone").id
        self.obstacles = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] != drone_body],
                                  dtype=np.int64)
        self.rbound = m.geom_rbound[self.obstacles].copy()
        # person_scale_jitter: each person's geoms and face site, and their sizes as compiled, so that an
        # episode's person can be drawn at another size on the shared model (see _use)
        self._person_geoms = {p.name: np.flatnonzero(m.geom_bodyid == m.body(f"person_{p.name}").id)
                              for p in self.people}
        self._nominal = (m.geom_pos.copy(), m.geom_size.copy(), m.geom_rbound.copy(), m.site_pos.copy())
        where = {int(g): i for i, g in enumerate(self.obstacles)}
        self._person_obstacles = {n: np.array([where[int(x)] for x in g], dtype=np.int64)
                                  for n, g in self._person_geoms.items()}   # the same geoms in self.rbound
        self._scaled: tuple[str, float] = ("", 1.0)   # which person the model holds scaled, and by what
        self.option = mujoco.MjvOption()
        self.option.geomgroup[DRONE_GROUP] = 0     # the drone's camera does not see the drone
        self.option.geomgroup[HIDDEN_GROUP] = 0
        self.option.sitegroup[:] = 0
        self.drone_body = drone_body
        self._ray_groups = np.asarray(self.option.geomgroup, dtype=np.uint8).copy()  # what the camera sees

    # ---- the episode's person at its size -------------------------------------------------
    def _use(self, slot: _Slot) -> None:
        """Make the shared model hold ``slot``'s person at ``slot.scale`` (every other person as
        compiled): the person's geoms and face site, positions and sizes, scaled about the feet (the
        body's origin), as a person that much taller and broader would stand. Called before anything
        reads geom sizes or computes poses for the slot (mj_forward, distances, the camera), since the
        envs of a batch share one model; a no-op while the model already holds that scale."""
        want = (slot.person, slot.scale) if slot.scale != 1.0 else ("", 1.0)
        if want == self._scaled:
            return
        m, (pos0, size0, rb0, site0) = self.model, self._nominal
        for name, k in (self._scaled, want):
            if not name:
                continue
            g, site = self._person_geoms[name], self.face_site[name]
            f = k if (name, k) == want else 1.0
            m.geom_pos[g], m.geom_size[g], m.geom_rbound[g] = pos0[g] * f, size0[g] * f, rb0[g] * f
            m.site_pos[site] = site0[site] * f
            self.rbound[self._person_obstacles[name]] = rb0[g] * f
        self._scaled = want

    # ---- poses ----------------------------------------------------------------------------
    def _set_drone(self, data: mujoco.MjData, pos: np.ndarray, yaw: float) -> None:
        data.mocap_pos[self.drone_mocap] = pos
        data.mocap_quat[self.drone_mocap] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(self.model, data)  # mocap -> body and camera poses (the render reads them)

    def _turn_people(self, data: mujoco.MjData, yaws: dict[str, float]) -> None:
        for name, yaw in yaws.items():
            data.mocap_quat[self.person_mocap[name]] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def min_distance(self, data: mujoco.MjData, pos: np.ndarray, limit: float = 1.0) -> float:
        """Distance from the drone's collision sphere (placed at ``pos``) to the nearest geom, up to
        ``limit``; < 0 means overlap. Requires the drone body already at ``pos`` (mj_forward)."""
        diff = data.geom_xpos[self.obstacles] - pos
        reach = self.rbound + (self.s.drone_radius + limit)
        near = np.einsum("ij,ij->i", diff, diff) < reach * reach
        best = limit
        for g in self.obstacles[near]:
            best = min(best, mujoco.mj_geomDistance(self.model, data, self.probe, int(g), limit, None))
        return best

    # ---- episodes -------------------------------------------------------------------------
    def reset(self, slot: _Slot, options: dict | None = None) -> dict:
        s, rng, data, options = self.s, slot.rng, slot.data, options or {}
        person = options.get("person")
        if person is not None and person not in self.person_mocap:
            raise PixelpilotError(f"reset option 'person'={person!r} is not in this env's pool "
                                  f"{list(self.person_mocap)}; pick one of those or None")
        for _attempt in range(200):
            name = person or self.people[int(rng.integers(len(self.people)))].name
            if s.turn_people:
                yaws = {p.name: float(rng.uniform(-math.pi, math.pi)) for p in self.people}
            else:  # everyone faces the street: north pavement (y > 0) looks south, south looks north
                yaws = {p.name: (-math.pi / 2 if p.home[1] > 0 else math.pi / 2) for p in self.people}
            if "person_yaw" in options:
                yaws[name] = float(options["person_yaw"])
            j = s.person_scale_jitter
            slot.person = name
            slot.scale = float(options.get("person_scale", 1.0 + rng.uniform(-j, j) if j else 1.0))
            self._use(slot)
            offset = np.array(options["offset"], dtype=np.float64) if "offset" in options else \
                rng.uniform(-1.0, 1.0, size=3) * np.array(s.start_box)
            self._turn_people(data, yaws)
            mujoco.mj_forward(self.model, data)
            site = self.face_site[name]
            face = data.site_xpos[site].copy()
            normal = data.site_xmat[site].reshape(3, 3)[:, 0].copy()
            normal[2] = 0.0
            normal /= np.linalg.norm(normal)
            across = np.array([-normal[1], normal[0], 0.0])
            target = face + s.shot_distance * normal
            pos = target + offset[0] * normal + offset[1] * across + np.array([0.0, 0.0, offset[2]])
            v = face - pos
            yaw = float(options.get("yaw", math.atan2(v[1], v[0])))
            if "offset" in options:
                break
            if np.linalg.norm(pos - target) >= s.d2 - 0.05:
                continue
            self._set_drone(data, target, yaw)
            if self.min_distance(data, target, 0.3) < 0.1:   # the shot itself must be free
                continue
            self._set_drone(data, pos, yaw)
            if self.min_distance(data, pos, 0.3) < 0.05:
                continue
            break
        else:  # pragma: no cover - the homes are laid out to be clear
            raise RuntimeError("no collision-free start pose found in 200 tries")
        slot.person, slot.face, slot.normal, slot.target = name, face, normal, target
        slot.pos, slot.yaw, slot.t = pos, math.atan2(math.sin(yaw), math.cos(yaw)), 0
        self._set_drone(data, slot.pos, slot.yaw)
        d, theta = slot.errors = errors(slot.pos, slot.yaw, face, target)
        return self._info(slot, d, theta, False, False, False, (0.0, 0.0, 0.0, 0.0))

    def step(self, slot: _Slot, action: int) -> tuple[float, bool, bool, dict]:
        s = self.s
        self._use(slot)
        before = slot.errors
        slot.pos, slot.yaw = apply_action(slot.pos, slot.yaw, int(action), s)
        slot.t += 1
        self._set_drone(slot.data, slot.pos, slot.yaw)
        d, theta = slot.errors = errors(slot.pos, slot.yaw, slot.face, slot.target)
        collision = self.min_distance(slot.data, slot.pos, 0.05) < 0.0
        visible = face_in_frame(slot.pos, slot.yaw, slot.face, s.fovy)
        failed = collision or not visible or d > s.d2 or theta > s.theta2
        in_zone = (not failed) and d < s.d1 and theta < s.theta1
        if failed:
            terms = (0.0, 0.0, 0.0, -s.r_n)
        elif in_zone:
            terms = (1.0 - d, s.r_p, s.r_s if int(action) == STAY else 0.0, 0.0)
        else:
            terms = (1.0 - d, 0.0, 0.0, 0.0)
        truncated = (not failed) and slot.t >= s.max_steps
        shaped = bool(s.shaping or s.shaping_angle)
        shaping = s.shaping_gamma * s.potential(d, theta) - s.potential(*before) if shaped else 0.0
        info = self._info(slot, d, theta, in_zone, in_zone and truncated, collision, terms, visible, shaping)
        return float(sum(terms)) + shaping, failed, truncated, info

    def _info(self, slot: _Slot, d: float, theta: float, in_zone: bool, success: bool, collision: bool,
              terms: tuple[float, float, float, float], visible: bool = True, shaping: float = 0.0) -> dict:
        return {"distance_error": d, "angle_error": theta, "in_zone": bool(in_zone),
                "is_success": bool(success), "collision": bool(collision), "face_in_frame": bool(visible),
                "person": slot.person,
                "reward_distance": terms[0], "reward_proximity": terms[1], "reward_stay": terms[2],
                "reward_penalty": terms[3], "reward_shaping": shaping, "reward_task": float(sum(terms))}

    def ground_truth(self, slot: _Slot) -> GroundTruth:
        return GroundTruth(slot.pos.copy(), slot.yaw, slot.face.copy(), slot.normal.copy(),
                           slot.target.copy(), slot.person)

    # ---- pixels ---------------------------------------------------------------------------
    def open_renderer(self, height: int | None = None, width: int | None = None) -> mujoco.Renderer:
        h, w = height or self.s.render_size, width or self.s.render_size
        vis = self.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, w), max(vis.offheight, h)
        try:
            return mujoco.Renderer(self.model, height=h, width=w)
        except Exception as exc:  # no EGL/OSMesa: say which packages give one
            raise PixelpilotError(
                f"MuJoCo could not open an offscreen renderer ({exc}); install Mesa EGL "
                "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or set MUJOCO_GL=osmesa") from None

    def frame(self, renderer: mujoco.Renderer, slot: _Slot) -> np.ndarray:
        """The drone camera's frame, uint8 [3, H, W]."""
        self._use(slot)
        renderer.update_scene(slot.data, camera=self.cam_id, scene_option=self.option)
        return np.ascontiguousarray(renderer.render().transpose(2, 0, 1))

    def face_pixel(self, slot: _Slot) -> tuple[float, float]:
        """Where the face site is in the camera's render (column, row): the ground truth a face
        detector is scored against, and the centre of the oracle face view."""
        d = slot.data
        return project(slot.face, d.cam_xpos[self.cam_id], d.cam_xmat[self.cam_id], self.s.render_size, self.s.fovy)

    def range_at(self, slot: _Slot, pixel: tuple[float, float]) -> float:
        """A rangefinder's reading along the camera's ray through ``pixel`` (column, row) of the
        render: metres from the camera to the first surface the camera sees (the drone's own body and
        hidden geoms excluded, MuJoCo's mj_ray), ``face_range_max`` where nothing is nearer. A laser or
        time-of-flight point sensor aimed where the face view looks (not in paper 002)."""
        self._use(slot)
        d, s = slot.data, self.s
        ray = pixel_ray(pixel, d.cam_xmat[self.cam_id], s.render_size, s.fovy)
        hit = mujoco.mj_ray(self.model, d, d.cam_xpos[self.cam_id], ray, self._ray_groups, True, self.drone_body, None)
        return float(s.face_range_max) if hit < 0 else min(float(hit), float(s.face_range_max))

    def face_boxes(self, slot: _Slot, size: int) -> tuple[np.ndarray, int]:
        """Boxes [x0, y0, x1, y1] (n, 4, float32) in a ``size`` px frame of the drone camera around
        every face of the pool that is turned toward the camera (the face normal within 90 degrees of
        the direction to the camera) and whose centre is in the frame: a square of ``FACE_HALF_SIDE``
        m half-side at the face site, projected (occlusion is not checked). The ground truth a face
        detector learns from; and the index of the episode's person among them (-1: not there)."""
        self._use(slot)
        d = slot.data
        cam_pos, cam_mat = d.cam_xpos[self.cam_id], d.cam_xmat[self.cam_id]
        f = (size / 2) / math.tan(math.radians(self.s.fovy) / 2)
        boxes, target = [], -1
        for name, site in self.face_site.items():
            face = d.site_xpos[site]
            if float(d.site_xmat[site].reshape(3, 3)[:, 0] @ (cam_pos - face)) <= 0.0:
                continue                                   # turned away: the back of the head
            depth = float(-(cam_mat.reshape(3, 3)[:, 2] @ (face - cam_pos)))
            if depth <= 0.05:
                continue
            u, v = project(face, cam_pos, cam_mat, size, self.s.fovy)
            if not (0.0 <= u < size and 0.0 <= v < size):
                continue
            h = f * FACE_HALF_SIDE * (slot.scale if name == slot.person else 1.0) / depth
            if name == slot.person:
                target = len(boxes)
            boxes.append((u - h, v - h, u + h, v + h))
        out = np.array(boxes, np.float32).reshape(-1, 4)
        return np.clip(out, 0.0, float(size)), target

    def observe(self, renderer: mujoco.Renderer, slot: _Slot) -> np.ndarray | dict[str, np.ndarray]:
        """The observation: the frame [3, size, size], or with ``face_view`` a dict of the frame (the
        render at ``face_view_source`` resized to ``size`` by area averaging) and ``face``, the crop of
        the full-size render around the face's true place (what a perfect face detector would hand
        over: the upper bound of a detector-then-crop perception, as paper 003 puts its detector first),
        its centre moved by a uniform integer offset of up to ``face_view_jitter`` px per axis (drawn
        from the episode's generator): a DQN trained on exact crops changed its action on 2 px shifts
        (BENCHMARKS.md), so training crops are jittered as a detector's would be."""
        s = self.s
        if not s.face_view:
            return self.frame(renderer, slot)
        self._use(slot)
        renderer.update_scene(slot.data, camera=self.cam_id, scene_option=self.option)
        hwc = renderer.render()                  # resized and cropped as HWC: only the small arrays are copied
        slot.source = src = hwc.transpose(2, 0, 1)
        small = hwc if s.size == s.render_size else cv2.resize(hwc, (s.size, s.size), interpolation=cv2.INTER_AREA)
        u, v = self.face_pixel(slot)
        if s.face_view_jitter:   # training only: a detector's centre is a few pixels off (the face finder)
            du, dv = slot.rng.integers(-s.face_view_jitter, s.face_view_jitter + 1, size=2)
            u, v = u + float(du), v + float(dv)
        obs = {"frame": np.ascontiguousarray(small.transpose(2, 0, 1)), "face": crop_around(src, (u, v), s.face_view)}
        if s.face_range:
            obs["range"] = np.array([self.range_at(slot, (u, v))], np.float32)
        return obs

    def overview(self, renderer: mujoco.Renderer, slot: _Slot, distance: float = 4.0,
                 azimuth: float | None = None, elevation: float = -30.0) -> np.ndarray:
        """An outside view (HWC) of the person and the drone (paper Fig. 4b), drone drawn."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (slot.face + slot.pos) / 2
        cam.distance = distance
        side = math.degrees(math.atan2(slot.normal[1], slot.normal[0])) + 60.0
        cam.azimuth = side if azimuth is None else azimuth
        cam.elevation = elevation
        opt = mujoco.MjvOption()
        opt.geomgroup[DRONE_GROUP] = 1     # MuJoCo draws groups 0-2 only by default
        self._use(slot)
        renderer.update_scene(slot.data, camera=cam, scene_option=opt)
        return renderer.render().copy()


def _spaces(s: DroneSettings) -> tuple[gym.Space, gym.spaces.Discrete]:
    frame = gym.spaces.Box(0, 255, (3, s.size, s.size), np.uint8)
    if s.face_view:
        views = {"frame": frame, "face": gym.spaces.Box(0, 255, (3, s.face_view, s.face_view), np.uint8)}
        if s.face_range:
            views["range"] = gym.spaces.Box(0.0, float(s.face_range_max), (1,), np.float32)
        frame = gym.spaces.Dict(views)
    return frame, gym.spaces.Discrete(len(ACTION_NAMES))


def _blank(space: gym.Space):
    if isinstance(space, gym.spaces.Dict):
        return {k: _blank(v) for k, v in space.spaces.items()}
    out = np.zeros(space.shape, space.dtype)
    out.flags.writeable = False
    return out


def _stack(views: list) -> np.ndarray | dict[str, np.ndarray]:
    if isinstance(views[0], dict):
        return {k: np.stack([v[k] for v in views]) for k in views[0]}
    return np.stack(views)


class ActiveShootingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, METRICS_KEY: METRICS, ACTUATOR_KEY: body_frame,
                TASK_REWARD_KEY: "reward_task", GUIDES_KEY: GUIDES, SYMMETRIES_KEY: SYMMETRIES,
                INVARIANT_KEY: INVARIANT}

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        self.settings = DroneSettings.from_kwargs(**kwargs)
        if render_mode not in (None, "rgb_array"):
            raise PixelpilotError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self.observation_space, self.action_space = _spaces(self.settings)
        self.world = DroneWorld(self.settings)
        self._renderer = self.world.open_renderer()
        self._overview: mujoco.Renderer | None = None
        self._slot: _Slot | None = None
        self._frame: np.ndarray | None = None
        # False: reset and step skip the camera and return a blank frame (for policies that read the
        # ground truth, e.g. the stay and scripted baselines: the world's state does not depend on
        # the frames); render() still draws the current frame on demand.
        self.camera_on = True
        self._blank = _blank(self.observation_space)

    def _observe(self):
        if not self.camera_on:
            self._frame = None
            return self._blank
        obs = self.world.observe(self._renderer, self._slot)
        self._frame = obs["frame"] if isinstance(obs, dict) else obs
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._slot is None:
            self._slot = _Slot(mujoco.MjData(self.world.model), self.np_random)
        self._slot.rng = self.np_random
        info = self.world.reset(self._slot, options)
        return self._observe(), info

    def step(self, action):
        if self._slot is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        reward, terminated, truncated, info = self.world.step(self._slot, int(action))
        return self._observe(), reward, terminated, truncated, info

    def ground_truth(self) -> GroundTruth:
        if self._slot is None:
            raise gym.error.ResetNeeded("call reset() before ground_truth()")
        return self.world.ground_truth(self._slot)

    @property
    def source_frame(self) -> np.ndarray | None:
        """With ``face_view``: the full ``face_view_source`` render of the current observation, the
        frame a face detector's box is cut from (pixelpilot.tasks.active_shooting.face_finder); else None."""
        return None if self._slot is None or not self.camera_on else self._slot.source

    def render(self):
        if self._frame is None and self._slot is not None:   # camera off: draw the current pose now
            obs = self.world.observe(self._renderer, self._slot)
            return (obs["frame"] if isinstance(obs, dict) else obs).transpose(1, 2, 0).copy()
        return None if self._frame is None else self._frame.transpose(1, 2, 0).copy()

    def render_overview(self, height: int = 240, width: int = 320, **camera: float) -> np.ndarray:
        """An outside view of the drone and its person (HWC uint8), e.g. for paper Fig. 4b."""
        if self._slot is None:
            raise gym.error.ResetNeeded("call reset() before render_overview()")
        if self._overview is None or (self._overview.height, self._overview.width) != (height, width):
            if self._overview is not None:
                self._overview.close()
            self._overview = self.world.open_renderer(height, width)
        return self.world.overview(self._overview, self._slot, **camera)

    def close(self):
        for r in (self._renderer, self._overview):
            if r is not None:
                r.close()
        self._renderer = self._overview = None


class ActiveShootingVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` episodes on one compiled model and one renderer (one MjData each).

    Env i draws from its own generator seeded ``seed + i``, as gymnasium's SyncVectorEnv seeds its
    copies, and renders with the same model and scene options, so frames equal the single env's.
    Autoreset is next-step: the step after an episode ends returns the new episode's first frame,
    reward 0 and its reset info.
    """

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any):
        self.settings = DroneSettings.from_kwargs(**kwargs)
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self.settings)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                         METRICS_KEY: METRICS, TASK_REWARD_KEY: "reward_task", GUIDES_KEY: GUIDES,
                         SYMMETRIES_KEY: SYMMETRIES, INVARIANT_KEY: INVARIANT}
        self.render_mode = render_mode
        self.world = DroneWorld(self.settings)
        self._renderer = self.world.open_renderer()
        self._slots = [_Slot(mujoco.MjData(self.world.model), seeding.np_random(None)[0])
                       for _ in range(self.num_envs)]
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._obs = None

    def _infos(self, infos: list[dict]) -> dict:
        out: dict[str, Any] = {}
        for key in INFO_KEYS:
            vals = [i[key] for i in infos]
            out[key] = np.array(vals, dtype=object if key == "person" else None)
            out[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return out

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            for slot, sd in zip(self._slots, seeds):
                slot.rng = seeding.np_random(sd)[0]
        infos = [self.world.reset(slot, options) for slot in self._slots]
        self._needs_reset[:] = False
        self._obs = _stack([self.world.observe(self._renderer, slot) for slot in self._slots])
        return self._obs, self._infos(infos)

    def step(self, actions):
        a = np.asarray(actions).reshape(self.num_envs)
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos = []
        for i, slot in enumerate(self._slots):
            if self._needs_reset[i]:
                infos.append(self.world.reset(slot))
            else:
                rewards[i], terminated[i], truncated[i], info = self.world.step(slot, int(a[i]))
                infos.append(info)
        self._needs_reset = terminated | truncated
        self._obs = _stack([self.world.observe(self._renderer, slot) for slot in self._slots])
        return self._obs, rewards, terminated, truncated, self._infos(infos)

    def ground_truth(self, i: int) -> GroundTruth:
        return self.world.ground_truth(self._slots[i])

    def source_frame(self, i: int) -> np.ndarray | None:
        """Env i's full ``face_view_source`` render (see ActiveShootingEnv.source_frame)."""
        return self._slots[i].source

    def render(self):
        if self._obs is None:
            return None
        frames = self._obs["frame"] if isinstance(self._obs, dict) else self._obs
        return frames.transpose(0, 2, 3, 1).copy()

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


__all__ = [
    "ACTION_NAMES",
    "METRICS",
    "STAY",
    "ActiveShootingEnv",
    "ActiveShootingVectorEnv",
    "DroneSettings",
    "DroneWorld",
    "FACE_HALF_SIDE",
    "GroundTruth",
    "apply_action",
    "crop_around",
    "errors",
    "face_in_frame",
    "look_direction",
    "pixel_ray",
    "project",
]
