"""``pixelpilot/ActiveShooting-v0``: paper 002's drone active shooting (a frontal close-up of a person).

Each episode picks one person of the pool (the split's: 10 train or 4 test people, by name; or the
``people`` kwarg), turns every person of the pool to a random heading (paper 2.1: "rotated to a random
orientation so that the background appearing in the shot is different"), and places the drone in
front of the person's face, pointing at it. The agent sees the drone camera's RGB frame, uint8
``[3, size, size]`` (paper: 200x200; the default 84x84 is for CPUs); with ``face_view`` a dict of the
frame, a crop around the face and, with ``face_range``, a rangefinder's reading (:mod:`.settings`).

Actions (paper 2.1, in its order; velocity commands held for ``action_duration`` = 0.3 s, applied
kinematically, :mod:`.kinematics`):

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
on the pose after the action (d: eq. 2's distance to the target viewpoint fp; theta: eq. 3's angle;
how they are read is in :mod:`.world`):

* ``-r_n`` and the episode terminates when d > d2, theta > theta2, the drone collides, or the face
  leaves the frame (paper 2.1 ends the episode on each; eq. 4's "loses the human subject");
* ``(1 - d) + r_p (+ r_s if the action was stay)`` when d < d1 and theta < theta1;
* ``1 - d`` otherwise.

The episode does not end on reaching the shot: the agent is paid to hold it (r_s) until ``max_steps``
(200: 20 s at the paper's ~10 steps per second) truncates. ``is_success`` is true on the last step of
an episode that ends inside d1 and theta1 (the paper evaluates the shot held at the end);
``in_zone`` says it for every step.

Infos (every step, and at reset with zero rewards): ``distance_error`` (d, m), ``angle_error``
(theta, rad), ``in_zone``, ``is_success``, ``collision``, ``face_in_frame``, ``person``, and the
reward terms ``reward_distance`` (1 - d or 0), ``reward_proximity`` (r_p or 0), ``reward_stay``
(r_s or 0), ``reward_penalty`` (-r_n or 0), ``reward_shaping`` (0 unless shaping is on), which sum to
the reward; ``reward_task`` is eq. 4's reward without the shaping (what pixelpilot logs as returns).

``ActiveShootingEnv`` is the single env; ``ActiveShootingVectorEnv`` steps ``num_envs`` episodes
(one MjData each) of one model with one renderer, with the same frames as gymnasium's SyncVectorEnv
of the single env (env i seeded ``seed + i``) and next-step autoreset.
"""

from __future__ import annotations

from typing import Any

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding

from pixelpilot.core.actions import discrete_action, discrete_actions
from pixelpilot.core.actuators import ACTUATOR_KEY
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import GUIDES_KEY, METRICS_KEY, TASK_REWARD_KEY, InfoMetric
from pixelpilot.core.symmetry import INVARIANT_KEY, SYMMETRIES_KEY
from pixelpilot.worlds.active_shooting.actuator import body_frame
from pixelpilot.worlds.active_shooting.kinematics import ACTION_NAMES, STAY
from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig
from pixelpilot.worlds.active_shooting.world import DroneWorld, GroundTruth, Slot

# Mirrored left to right (transform 4 of core/symmetry.py) a frame shows the same task in the mirror
# image of the street: left and right, and rotate_left and rotate_right, swap; d and theta are the same,
# so are eq. 4's reward and the episode's ends. Training may use it (agent.symmetry_augment) and acting
# may average over it (agent.symmetry_average). The people's faces are left-right symmetric.
SYMMETRIES = {4: (0, 1, 3, 2, 4, 5, 7, 6, 8)}
INVARIANT = ("range",)   # face_range: the mirrored street's face is as far away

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


def _spaces(s: ActiveShootingConfig) -> tuple[gym.Space, gym.spaces.Discrete]:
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
        self.settings = ActiveShootingConfig.from_kwargs(kwargs)
        if render_mode not in (None, "rgb_array"):
            raise PixelpilotError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self.observation_space, self.action_space = _spaces(self.settings)
        self.world = DroneWorld(self.settings)
        self._renderer = self.world.open_renderer()
        self._overview: mujoco.Renderer | None = None
        self._slot: Slot | None = None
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
            self._slot = Slot(mujoco.MjData(self.world.model), self.np_random)
        self._slot.rng = self.np_random
        info = self.world.reset(self._slot, options)
        return self._observe(), info

    def step(self, action):
        if self._slot is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = discrete_action("ActiveShooting-v0", action, len(ACTION_NAMES))
        reward, terminated, truncated, info = self.world.step(self._slot, a)
        return self._observe(), reward, terminated, truncated, info

    def ground_truth(self) -> GroundTruth:
        if self._slot is None:
            raise gym.error.ResetNeeded("call reset() before ground_truth()")
        return self.world.ground_truth(self._slot)

    @property
    def source_frame(self) -> np.ndarray | None:
        """With ``face_view``: the full ``face_view_source`` render of the current observation, the
        frame a face finder's box is cut from; else None."""
        return None if self._slot is None or not self.camera_on else self._slot.source

    def render(self):
        if self._frame is None and self._slot is not None:   # camera off: draw the current pose now
            obs = self.world.observe(self._renderer, self._slot)
            return (obs["frame"] if isinstance(obs, dict) else obs).transpose(1, 2, 0).copy()
        return None if self._frame is None else self._frame.transpose(1, 2, 0).copy()

    def video_view(self) -> np.ndarray | None:
        """An episode video's view for a person, HWC uint8: the full ``face_view_source`` render the face
        view is cut from, already drawn for this step's observation (the outside camera,
        :meth:`render_overview`, is a second render per step, as long as the step itself); None without
        a face view or with the camera off."""
        src = self.source_frame
        return None if src is None else np.ascontiguousarray(src.transpose(1, 2, 0))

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
        self.settings = ActiveShootingConfig.from_kwargs(kwargs)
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
        self._slots = [Slot(mujoco.MjData(self.world.model), seeding.np_random(None)[0])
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
        a = discrete_actions("ActiveShooting-v0", actions, len(ACTION_NAMES), self.num_envs)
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


__all__ = ["ACTION_NAMES", "INFO_KEYS", "METRICS", "STAY", "ActiveShootingEnv", "ActiveShootingVectorEnv"]
