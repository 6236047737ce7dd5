"""pixelpilot's environments, registered with gymnasium as ``pixelpilot/<Name>-v0``.

Each entry names the single env and, where one exists, its natively batched version; gymnasium's
``make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` builds the batched one.
Modules are imported only when an env is made, so registering is cheap.

One name per world: the package ``pixelpilot.worlds.<world>``, the env id ``pixelpilot/<World>-v0``
and the task ``pixelpilot run <world>`` carry the same word (``active_shooting`` /
``ActiveShooting-v0`` / ``active-shooting``). Ids a world had before are in ``ALIASES``: they make
the same env and warn once with the id to use.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

# id -> (entry_point, vector_entry_point or None)
ENVS: dict[str, tuple[str, str | None]] = {
    "pixelpilot/PixelProbe-v0": (
        "pixelpilot.worlds.probe:PixelProbeEnv",
        "pixelpilot.worlds.probe:PixelProbeVectorEnv",
    ),
    "pixelpilot/Illumination-v0": (
        "pixelpilot.worlds.illumination.env:IlluminationEnv",
        "pixelpilot.worlds.illumination.env:IlluminationVectorEnv",
    ),
    "pixelpilot/Navigation-v0": (
        "pixelpilot.worlds.navigation.env:NavigationEnv",
        "pixelpilot.worlds.navigation.env:NavigationVectorEnv",
    ),
    "pixelpilot/ActiveShooting-v0": (
        "pixelpilot.worlds.active_shooting.env:ActiveShootingEnv",
        "pixelpilot.worlds.active_shooting.env:ActiveShootingVectorEnv",
    ),
    "pixelpilot/Driving-v0": ("pixelpilot.worlds.driving.env:DrivingEnv", None),
    "pixelpilot/Robot-v0": ("pixelpilot.worlds.robot.env:RobotEnv", None),
}

# old id -> the id it is now (kept registered so old configs still run)
ALIASES: dict[str, str] = {
    "pixelpilot/RobotDrive-v0": "pixelpilot/Robot-v0",
}


# id -> the world's batch of torch tensors on a device (``env.vectorization: torch``), where it has one
TORCH_BATCHES: dict[str, str] = {
    "pixelpilot/Navigation-v0": "pixelpilot.worlds.navigation.torch_env:TorchNavigationBatch",
}


class _Renamed:
    """Entry point of an old id: warns (FutureWarning: shown to users by default) and builds the new
    id's env with the same kwargs, so the frames are the new env's."""

    def __init__(self, old: str, new: str, entry: str):
        self.old, self.new, self.entry = old, new, entry

    def __call__(self, **kwargs):
        warnings.warn(f"env id {self.old} is now {self.new}; use {self.new} (the old id will be removed)",
                      FutureWarning, stacklevel=2)
        return load_env_creator(self.entry)(**kwargs)


def register_envs() -> None:
    for env_id, (entry, vector_entry) in ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)
    for old, new in ALIASES.items():
        if old not in gym.registry:
            gym.register(id=old, entry_point=_Renamed(old, new, ENVS[new][0]))


register_envs()
