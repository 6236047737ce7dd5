"""``ActiveShootingConfig``: the keyword arguments of ``pixelpilot/ActiveShooting-v0`` (the single env
and its native batch), a frozen dataclass validated once by :meth:`ActiveShootingConfig.from_kwargs`:
an unknown name or a bad value is one line naming the argument and the fix.

Paper 002's values are the defaults where it gives them. Options that are not in the paper, all off
by default:

* ``shaping`` / ``shaping_angle`` > 0: potential-based shaping for training, F = shaping_gamma *
  phi(s') - phi(s) with phi = -(shaping * d + shaping_angle * theta), so that every move says whether
  it brought the drone nearer the shot (eq. 4's 1 - d changes by only 0.09 per move beside the shot's
  101 per step). After a failure phi(s') is still the pose's (not 0 as in Ng et al. 1999): a failure
  near the shot is not made cheaper than eq. 4's -r_n, at the price of exact policy invariance among
  failing episodes only. With ``shaping_gamma`` = 1 an episode's shaping sums to phi(s_T) - phi(s_0).
  Evaluation envs run with ``shaping: 0``.
* ``person_scale_jitter`` j > 0 (training only): the episode's person is drawn at 1 + U(-j, j) times
  their size, scaled about the feet (all their geoms and the face site), so fp rises and falls with
  the face. From one frame a head's distance is known only from its size; drawn sizes keep a
  person's size from saying who it is. The envs of a batch share one model: each episode's size is
  written into it before anything reads the slot's geometry (``DroneWorld._use``).
* ``face_view`` > 0: the observation is ``{frame, face}``, ``face`` a crop of the
  ``face_view_source`` render around the face's true place (a perfect face detector; the task's face
  finder replaces it in evaluation), its centre moved by up to ``face_view_jitter`` px in training.
* ``face_range`` (needs ``face_view``): adds ``range``, a rangefinder's reading (metres from the
  camera to the first surface along the ray through the face view's centre, MuJoCo's ``mj_ray``;
  ``face_range_max`` where nothing is nearer), so a head's distance does not rest on its size.

Why each default is what it is, and what was measured, is in docs/experiments/active-shooting.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.kwargs import from_kwargs, invalid
from pixelpilot.worlds.active_shooting.people import PEOPLE_BY_NAME, TEST_PEOPLE, TRAIN_PEOPLE

ENV_NAME = "ActiveShooting-v0"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


@dataclass(frozen=True)
class ActiveShootingConfig:
    """The env's keyword arguments (``gym.make("pixelpilot/ActiveShooting-v0", **kwargs)``)."""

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

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> ActiveShootingConfig:
        return from_kwargs(cls, ENV_NAME, kwargs, tuples=("people", "train_people", "test_people", "start_box"))

    def _bad(self, key: str, fix: str) -> PixelpilotError:
        return invalid(ENV_NAME, self, key, fix)

    def validate(self) -> None:
        self._validate_people()
        self._validate_motion()
        self._validate_views()

    def _validate_people(self) -> None:
        if self.split not in ("train", "test", "all"):
            raise self._bad("split", "use 'train', 'test' or 'all'")
        for key in ("people", "train_people", "test_people"):
            names = getattr(self, key)
            if names is None:
                continue
            if not isinstance(names, tuple):
                raise self._bad(key, f"give a list of names, e.g. [{names!r}]")
            unknown = [n for n in names if n not in PEOPLE_BY_NAME]
            if unknown:
                raise self._bad(key, f"{unknown[0]!r} is nobody here; choose from: {', '.join(PEOPLE_BY_NAME)}")
            if not names or len(set(names)) != len(names):
                raise self._bad(key, "give at least one person, each once")
        both = sorted(set(self.train_people) & set(self.test_people))
        if both:
            raise self._bad("train_people", f"it shares {both} with test_people; keep the split disjoint")

    def _validate_motion(self) -> None:
        integer = isinstance(self.size, (int, np.integer)) and not isinstance(self.size, bool)
        if not integer or not 16 <= self.size <= 1024:
            raise self._bad("size", "use an integer number of pixels from 16 to 1024 (paper: 200)")
        if not isinstance(self.max_steps, (int, np.integer)) or self.max_steps < 1:
            raise self._bad("max_steps", "use an integer >= 1 (paper: 200)")
        for key in ("shot_distance", "speed", "down_speed", "yaw_rate", "action_duration", "drone_radius",
                    "d1", "theta1", "d2", "theta2"):
            if not _number(getattr(self, key)) or not getattr(self, key) > 0:
                raise self._bad(key, "use a number > 0")
        if not _number(self.fovy) or not 5.0 <= self.fovy <= 150.0:
            raise self._bad("fovy", "use degrees between 5 and 150")
        box = self.start_box
        if not isinstance(box, tuple) or len(box) != 3 or any(not _number(x) or x < 0 for x in box):
            raise self._bad("start_box", "give three half-widths >= 0 (along the face normal, across, up), "
                                         "e.g. [0.8, 0.8, 0.15]")
        if box[0] + self.drone_radius + 0.3 > self.shot_distance:
            raise self._bad("start_box", "the start box reaches into the head; keep start_box[0] <= "
                                         f"shot_distance - {self.drone_radius + 0.3:.2f}")
        if not (self.d1 < self.d2 and self.theta1 < self.theta2):
            raise self._bad("d1", "need d1 < d2 and theta1 < theta2")
        for key in ("r_s", "r_p", "r_n"):
            if not _number(getattr(self, key)):
                raise self._bad(key, "use a number")
        for key in ("shaping", "shaping_angle"):
            if not _number(getattr(self, key)) or getattr(self, key) < 0:
                raise self._bad(key, "use a number >= 0 (0: eq. 4 alone)")
        if not _number(self.shaping_gamma) or not 0.0 <= self.shaping_gamma <= 1.0:
            raise self._bad("shaping_gamma", "use the agent's discount, in [0, 1]")
        j = self.person_scale_jitter
        if not _number(j) or not 0.0 <= j <= 0.3:
            raise self._bad("person_scale_jitter", "use a fraction from 0 (off) to 0.3, e.g. 0.1 (heights 1 +- 10 %)")

    def _validate_views(self) -> None:
        fv, src = self.face_view, self.face_view_source
        for key in ("face_view", "face_view_source", "face_view_jitter"):
            v = getattr(self, key)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise self._bad(key, "use an integer number of pixels")
        if not isinstance(self.face_range, (bool, np.bool_)):
            raise self._bad("face_range", "use true or false")
        if self.face_range and not fv:
            raise self._bad("face_range", "use it with face_view (e.g. 64), whose centre the rangefinder aims at, "
                                          "or set face_range false")
        r = self.face_range_max
        if not _number(r) or not 0.5 <= r <= 100.0:
            raise self._bad("face_range_max", "use metres from 0.5 to 100 (the farthest range the sensor reports)")
        if not 0 <= self.face_view_jitter <= src // 4:
            raise self._bad("face_view_jitter", f"use 0 (off) to {src // 4} source pixels (a quarter of "
                                                "face_view_source)")
        if fv and not (8 <= fv <= src <= 1024 and src >= self.size):
            raise self._bad("face_view", f"with face_view_source={src!r}, use 0 (off) or a crop of 8 px to "
                                         f"face_view_source px, and face_view_source >= size ({self.size}) and <= 1024")

    @property
    def pool(self) -> tuple[str, ...]:
        """The people the episodes draw from: ``people``, or the split's."""
        if self.people is not None:
            return self.people
        return {"train": self.train_people, "test": self.test_people,
                "all": self.train_people + self.test_people}[self.split]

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


__all__ = ["ENV_NAME", "ActiveShootingConfig"]
