"""A tiny external pixel env and network plug-ins of the test suite's own, used as a user's would be:
``env.id: pixel_toy:PixelToy-v0`` (gymnasium imports this module, which registers the id) and
``network.name: pixel_toy:TinyTower``."""

import gymnasium as gym
import numpy as np
from torch import nn


class PixelToyEnv(gym.Env):
    """A 1x8x8 image with one lit column; action 0 or 1 says whether it is in the left half. +1 when
    right, episodes of 8 steps."""

    # a scripted policy for training guides (pixelpilot.training.guide): it knows the lit column
    metadata = {"render_modes": [], "pixelpilot.guides": {"oracle": "pixel_toy:oracle_guide",
                                                          "broken": "pixel_toy:no_such_factory"}}

    def __init__(self):
        self.observation_space = gym.spaces.Box(0, 255, (1, 8, 8), np.uint8)
        self.action_space = gym.spaces.Discrete(2)
        self.col, self.t = 0, 0

    def _obs(self):
        img = np.zeros((1, 8, 8), np.uint8)
        img[0, :, self.col] = 255
        return img

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.col, self.t = int(self.np_random.integers(8)), 0
        return self._obs(), {}

    def step(self, action):
        reward = float(int(action) == int(self.col < 4))
        self.col, self.t = int(self.np_random.integers(8)), self.t + 1
        return self._obs(), reward, False, self.t >= 8, {}


def oracle_guide(envs):
    """Guide factory: the right answer for every sub-env of a SyncVectorEnv of PixelToy envs."""
    subs = [e.unwrapped for e in envs.unwrapped.envs]
    return lambda: np.array([int(e.col < 4) for e in subs], dtype=np.int64)


if "PixelToy-v0" not in gym.registry:
    gym.register("PixelToy-v0", entry_point=PixelToyEnv)


class TinyTower(nn.Module):
    """A plug-in tower: float [B, C, H, W] -> [B, 16]."""

    def __init__(self, space, cfg):
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(space.shape[0], 4, 3), nn.ReLU(), nn.Flatten(), nn.LazyLinear(16))

    def forward(self, x):
        return self.net(x)


class WrongShape(nn.Module):
    """A broken plug-in: it keeps the image's shape."""

    def __init__(self, space, cfg):
        super().__init__()

    def forward(self, x):
        return x
