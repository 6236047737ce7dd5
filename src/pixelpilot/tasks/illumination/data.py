"""The illumination task's data: the studio's renders (cached by scene hash) or a rig's captures, the
quality shift c calibrated on the training images, and the env kwargs that carry both into training
and into the protocol's evaluation envs."""

from __future__ import annotations

from pathlib import Path

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

import numpy as np  # noqa: E402

from pixelpilot.config import RunConfig, config_from_dict  # noqa: E402
from pixelpilot.tasks.illumination.config import IlluminationTaskConfig  # noqa: E402
from pixelpilot.worlds.illumination.env import (IlluminationEnv, calibrate_c_per_vehicle, default_cache_dir,  # noqa: E402
                                                 resolve_data)
from pixelpilot.worlds.illumination.quality import QualityConfig  # noqa: E402
from pixelpilot.worlds.illumination.studio import StudioConfig, render_dataset  # noqa: E402


def prepare_data(task: IlluminationTaskConfig, quiet: bool) -> tuple[list[str], float | None]:
    """Manifests of all vehicles (rendered or captured) and the render time (None if all cached)."""
    if task.manifests:
        return [str(Path(m).expanduser()) for m in task.manifests], None
    studio = StudioConfig(width=task.resolution, height=task.resolution, levels=tuple(task.levels),
                          captures=task.captures, dimming_curve=task.dimming_curve,  # type: ignore[arg-type]
                          lamp_power=task.lamp_power, ambient=task.ambient, flicker=task.flicker,
                          noise_std=task.noise_std, seed=task.render_seed)
    cache = Path(task.cache_dir).expanduser() if task.cache_dir else default_cache_dir()
    manifests, seconds = render_dataset([*task.train_vehicles, *task.unseen_vehicles], studio, cache, quiet=quiet)
    return [str(m) for m in manifests], seconds


def _env_kwargs(task: IlluminationTaskConfig, manifests: list[str], quality: QualityConfig, **over) -> dict:
    kw = {"manifests": manifests, "vehicles": list(task.train_vehicles), "split": "train",
          "split_seed": task.split_seed, "test_fraction": task.test_fraction, "resolution": task.resolution,
          "quality": quality.model_dump(), "step_size": task.step_size, "abrupt_band": task.abrupt_band,
          "abrupt_interval": task.train_abrupt_interval, "action_cost": task.action_cost}
    kw.update(over)
    return kw


def protocol_envs(task: IlluminationTaskConfig, manifests: list[str], quality: QualityConfig,
                  vehicles: list[str], split: str, iterations: int) -> list[IlluminationEnv]:
    return [IlluminationEnv(**_env_kwargs(task, manifests, quality, vehicles=[v], split=split,
                                          episode_length=iterations,
                                          abrupt_interval=task.eval_abrupt_interval,
                                          terminate_on_invalid=False))
            for v in vehicles]


def validation_kwargs(task: IlluminationTaskConfig) -> dict:
    """The periodic evaluation's env: the training images (the test images are the protocol's), played as
    the protocol plays (its length and abrupt changes), so ``best`` is picked on what the goals measure."""
    return {"split": "train", "episode_length": task.eval_iterations,
            "abrupt_interval": task.eval_abrupt_interval, "terminate_on_invalid": False}


def prepare_run(cfg: RunConfig, task: IlluminationTaskConfig, say=print, quiet: bool = False):
    """Data (rendered, cached or captured), the quality shift c, and the training RunConfig."""
    # 1. data: rendered (cached by scene hash) or captured
    manifests, render_s = prepare_data(task, quiet)
    say(f"dataset: {len(manifests)} manifests" + (f", rendered in {render_s:.1f} s" if render_s else " (cached)"))

    # 2. quality shift c, calibrated on the training vehicles' training images only
    quality = task.quality
    if quality.c is None:
        calib = resolve_data(manifests, task.train_vehicles, "train", task.split_seed, task.test_fraction,
                             task.resolution, quality, None)
        quality = quality.model_copy(update={"c": calib.c})
    train_data = resolve_data(manifests, task.train_vehicles, "train", task.split_seed, task.test_fraction,
                              task.resolution, quality, None)
    say(f"quality shift c = {quality.c:.4f}; training images in the zone: {train_data.in_zone.mean():.3f}")
    if task.train_zone_fraction is not None:
        t = train_data.terms
        lvl = np.broadcast_to(train_data.level[:, :, None], t["q"].shape)
        strict = quality.model_copy(update={"zone_fraction": task.train_zone_fraction})
        margin = max(float(quality.c - calibrate_c_per_vehicle(t["entropy"], t["luminance"], lvl, strict)), 0.0)
        say(f"training reward: q >= {margin:.4f} (a {task.train_zone_fraction:.0%} zone on the training images)")
    else:
        margin = 0.0

    # 3. the core learner's config: env kwargs carry the data and c
    data = cfg.model_dump(mode="json")
    data["env"]["kwargs"] = {**data["env"]["kwargs"], **_env_kwargs(task, manifests, quality, reward_margin=margin)}
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], **validation_kwargs(task)}
    return config_from_dict(data, source="illumination task"), manifests, quality, train_data


def training_data(cfg: RunConfig, task: IlluminationTaskConfig):
    """The manifests, the calibrated quality metric and the training images of a config that
    :func:`prepare_run` made (they ride in its env kwargs)."""
    kw = cfg.env.kwargs
    quality = QualityConfig(**kw["quality"])
    data = resolve_data(kw["manifests"], task.train_vehicles, "train", task.split_seed, task.test_fraction,
                        task.resolution, quality, None)
    return list(kw["manifests"]), quality, data


__all__ = ["prepare_data", "prepare_run", "protocol_envs", "training_data", "validation_kwargs"]
