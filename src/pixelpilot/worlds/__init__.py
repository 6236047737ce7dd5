"""pixelpilot's environments, registered with gymnasium as ``pixelpilot/<Name>-v0``.

Each entry names the single env and, where one exists, its natively batched version; gymnasium's
``make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` builds the batched one.
Modules are imported only when an env is made, so registering is cheap.
"""

from __future__ import annotations

import gymnasium as gym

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
        "pixelpilot.worlds.drone.env:ActiveShootingEnv",
        "pixelpilot.worlds.drone.env:ActiveShootingVectorEnv",
    ),
    "pixelpilot/Driving-v0": ("pixelpilot.worlds.road.env:DrivingEnv", None),
    "pixelpilot/RobotDrive-v0": ("pixelpilot.worlds.robot.env:RobotDriveEnv", None),
}


# id -> the world's batch of torch tensors on a device (``env.vectorization: torch``), where it has one
TORCH_BATCHES: dict[str, str] = {
    "pixelpilot/Navigation-v0": "pixelpilot.worlds.navigation.torch_env:TorchNavigationBatch",
}


def register_envs() -> None:
    for env_id, (entry, vector_entry) in ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)


register_envs()
