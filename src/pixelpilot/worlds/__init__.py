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
        "pixelpilot.envs.probe:PixelProbeEnv",
        "pixelpilot.envs.probe:PixelProbeVectorEnv",
    ),
    "pixelpilot/Illumination-v0": (
        "pixelpilot.envs.illumination.env:IlluminationEnv",
        "pixelpilot.envs.illumination.env:IlluminationVectorEnv",
    ),
    "pixelpilot/Navigation-v0": (
        "pixelpilot.envs.navigation.env:NavigationEnv",
        "pixelpilot.envs.navigation.env:NavigationVectorEnv",
    ),
}


def register_envs() -> None:
    for env_id, (entry, vector_entry) in ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)


register_envs()
