import pixelpilot.core.gl  # noqa: F401  (before mujoco: the offscreen GL backend)

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture
def bench_script():
    """``bench_script("run_all")``: benchmarks/run_all.py loaded as a module (the scripts are no package)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    return load


class CounterEnv(gym.Env):
    """Scripted env for replay tests: every frame is filled with a counter that rises by one each
    step and jumps by 100 at reset, so a stored next frame must be exactly frame + 1. The reward is
    the frame's counter; episodes have scripted lengths and alternate termination / truncation."""

    metadata = {"render_modes": []}

    def __init__(self, lengths=(3, 5, 2, 4), shape=(1, 4, 4), image=True):
        self.lengths = list(lengths)
        dtype = np.uint8 if image else np.float32
        self.observation_space = gym.spaces.Box(0, 255, shape, dtype)
        self.action_space = gym.spaces.Discrete(2)
        self.counter = 0
        self.episode = -1
        self.t = 0

    def _obs(self):
        return np.full(self.observation_space.shape, self.counter % 256, self.observation_space.dtype)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.counter = (self.counter + 100) % 256 if self.episode >= 0 else 0
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        reward = float(self.counter % 256)
        self.counter += 1
        self.t += 1
        end = self.t >= self.lengths[self.episode % len(self.lengths)]
        terminated = end and self.episode % 2 == 0
        truncated = end and not terminated
        return self._obs(), reward, terminated, truncated, {}


@pytest.fixture
def counter_env_cls():
    return CounterEnv


import torch

# One intra-op thread: the tests' networks are small, and oversubscribed OpenMP threads on a busy
# 2-core machine slow them down by an order of magnitude.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def ray_local():
    """One in-process local Ray for the whole session (starting one costs ~5-10 s on 2 cores); the sweep
    and the Ray vector env use it as they would a user's running Ray, and leave it running."""
    ray = pytest.importorskip("ray")
    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
                 _system_config={"worker_niceness": 0})  # Ray's workers default to nice 15
    yield ray
    ray.shutdown()
