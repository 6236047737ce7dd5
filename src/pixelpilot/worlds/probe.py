"""PixelProbe: a tiny pixel env for checking a pipeline end to end in seconds.

Each episode shows a bright square ("cue") in one of ``n_actions`` cells of a dark image; the right
action is the cue's cell (+1 reward, else 0). The cue moves to a new random cell every step, so the
agent must read the pixels. It is the pixel version of Andy Jones' RL "probe environments": if a
DQN cannot learn this, something in the pipeline is broken. With ``sensors=2`` the observation is a
dict of two images, and only ``cue_sensor`` carries the cue (the other shows noise), which makes
per-sensor behaviour testable.

``terminate_on_wrong`` ends an episode (termination) on a wrong action; otherwise episodes are
truncated after ``episode_length`` steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from pixelpilot.core.seeding import rngs_for

SENSOR_NAMES = ("camera", "lidar")
_CUE_COLOUR = np.array([250, 220, 40], dtype=np.uint8)[:, None, None]


def render_cue(cells: np.ndarray, size: int, n_actions: int, noise: np.ndarray | None = None) -> np.ndarray:
    """Batch of uint8 images [B, 3, size, size] with a bright square in cell ``cells[b]``."""
    b = cells.shape[0]
    img = np.zeros((b, 3, size, size), dtype=np.uint8) if noise is None else noise.copy()
    cols = int(np.ceil(np.sqrt(n_actions)))
    cell = size // cols
    pad = max(cell // 6, 1)
    for i, c in enumerate(cells):
        r, q = divmod(int(c), cols)
        img[i, :, r * cell + pad:(r + 1) * cell - pad, q * cell + pad:(q + 1) * cell - pad] = _CUE_COLOUR
    return img


class PixelProbeEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, size: int = 32, n_actions: int = 4, episode_length: int = 20, sensors: int = 1,
                 cue_sensor: str = "camera", terminate_on_wrong: bool = False, render_mode: str | None = None):
        if not 2 <= n_actions <= 9:
            raise ValueError("n_actions must be in 2..9")
        if sensors not in (1, 2):
            raise ValueError("sensors must be 1 or 2")
        if cue_sensor not in SENSOR_NAMES:
            raise ValueError(f"cue_sensor must be one of {SENSOR_NAMES}")
        self.size, self.n, self.episode_length = size, n_actions, episode_length
        self.sensors, self.cue_sensor, self.terminate_on_wrong = sensors, cue_sensor, terminate_on_wrong
        self.render_mode = render_mode
        img = gym.spaces.Box(0, 255, (3, size, size), np.uint8)
        self.observation_space = (img if sensors == 1 else
                                  gym.spaces.Dict({k: gym.spaces.Box(0, 255, (3, size, size), np.uint8)
                                                   for k in SENSOR_NAMES}))
        self.action_space = gym.spaces.Discrete(n_actions)
        self._cell = 0
        self._t = 0
        self._last = None

    def _obs(self):
        if self.sensors == 1:
            img = render_cue(np.array([self._cell]), self.size, self.n)[0]
            self._last = img
            return img
        noise = self.np_random.integers(0, 60, (1, 3, self.size, self.size), dtype=np.uint8)
        obs = {}
        for k in SENSOR_NAMES:
            obs[k] = (render_cue(np.array([self._cell]), self.size, self.n)[0] if k == self.cue_sensor
                      else noise[0])
        self._last = obs[self.cue_sensor]
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._cell = int(self.np_random.integers(self.n))
        return self._obs(), {"cue": self._cell}

    def step(self, action):
        correct = int(action) == self._cell
        reward = 1.0 if correct else 0.0
        self._t += 1
        terminated = bool(self.terminate_on_wrong and not correct)
        truncated = self._t >= self.episode_length and not terminated
        self._cell = int(self.np_random.integers(self.n))
        return self._obs(), reward, terminated, truncated, {"cue": self._cell, "correct": correct}

    def render(self):
        return None if self._last is None else np.transpose(self._last, (1, 2, 0))


class PixelProbeVectorEnv(gym.vector.VectorEnv):
    """Natively batched PixelProbe (single sensor), frames identical to SyncVectorEnv of the single
    env with the same seeds; gymnasium's default next-step autoreset."""

    def __init__(self, num_envs: int = 1, size: int = 32, n_actions: int = 4, episode_length: int = 20,
                 sensors: int = 1, terminate_on_wrong: bool = False, **_ignored):
        if sensors != 1:
            raise ValueError("the native PixelProbe batch supports sensors=1; use vectorization=sync")
        self.num_envs = num_envs
        self.size, self.n, self.episode_length = size, n_actions, episode_length
        self.terminate_on_wrong = terminate_on_wrong
        self.single_observation_space = gym.spaces.Box(0, 255, (3, size, size), np.uint8)
        self.single_action_space = gym.spaces.Discrete(n_actions)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._cell = np.zeros(num_envs, dtype=np.int64)
        self._t = np.zeros(num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        self._rngs = rngs_for(seed, self._rngs)  # as SyncVectorEnv seeds its sub-envs
        self._t[:] = 0
        self._cell = np.array([int(r.integers(self.n)) for r in self._rngs])
        self._needs_reset[:] = False
        return render_cue(self._cell, self.size, self.n), {"cue": self._cell.copy()}

    def step(self, actions):
        actions = np.asarray(actions)
        resetting = self._needs_reset.copy()
        correct = (actions == self._cell) & ~resetting
        reward = np.where(correct, 1.0, 0.0)
        self._t = np.where(resetting, 0, self._t + 1)
        terminated = self.terminate_on_wrong & ~correct & ~resetting
        truncated = (self._t >= self.episode_length) & ~terminated & ~resetting
        for i, r in enumerate(self._rngs):
            self._cell[i] = int(r.integers(self.n))
        self._needs_reset = terminated | truncated
        info = {"cue": self._cell.copy()}
        return render_cue(self._cell, self.size, self.n), reward, terminated, truncated, info
