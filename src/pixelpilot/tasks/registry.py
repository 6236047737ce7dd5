"""Task registry: `pixelpilot run NAME` looks NAME up here.

A task is a function ``fn(options: TaskOptions) -> dict`` that trains, evaluates and writes a report
into ``options.out`` and returns its metrics. Task modules are imported lazily so that importing
pixelpilot stays cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import importlib.resources
from typing import Any

from pixelpilot.config import RunConfig, load_config, validate_section
from pixelpilot.core.errors import PixelpilotError


@dataclass
class TaskOptions:
    out: Path
    config: Path | None = None          # a YAML file replacing the task's default config
    overrides: list[str] = field(default_factory=list)  # --set a.b=value
    seed: int | None = None
    device: str | None = None
    quiet: bool = False
    extra: dict = field(default_factory=dict)  # task-specific CLI flags (e.g. dream=True)


def cli_overrides(overrides: list[str], seed: int | None = None, device: str | None = None) -> list[str]:
    """--set overrides plus the --seed/--device shortcuts, in that order."""
    out = list(overrides)
    if seed is not None:
        out.append(f"train.seed={seed}")
    if device is not None:
        out.append(f"train.device={device}")
    return out


def packaged_config(name: str) -> Path:
    """A config shipped with pixelpilot (src/pixelpilot/configs/NAME)."""
    return Path(str(importlib.resources.files("pixelpilot") / "configs" / name))


def load_task_config(options: TaskOptions, default: str, model: type, env_id: str, task: str,
                     extra: list[str] | None = None) -> tuple[RunConfig, Any]:
    """A task's config (``--config`` or its packaged ``default``) with --set/--seed/--device applied,
    its ``task:`` section validated by ``model`` and its env checked to be ``env_id`` (one-line errors)."""
    path = options.config or packaged_config(default)
    cfg = load_config(path, cli_overrides(options.overrides, options.seed, options.device) + list(extra or []))
    section = validate_section(model, cfg.task, prefix="task", source=str(path))
    if cfg.env.id != env_id:
        raise PixelpilotError(f"{path}: env.id must be {env_id} for the {task} task; fix env.id")
    return cfg, section


TaskFn = Callable[[TaskOptions], dict]

# name -> "module:function"; modules are imported only when the task runs.
TASKS: dict[str, str] = {
    "active-shooting": "pixelpilot.tasks.active_shooting:run",
    "atari": "pixelpilot.tasks.atari:run",
    "cartpole": "pixelpilot.tasks.generic:run_cartpole",
    "driving": "pixelpilot.tasks.driving:run",
    "illumination": "pixelpilot.tasks.illumination:run",
    "navigation": "pixelpilot.tasks.navigation:run",
    "navigation-compare": "pixelpilot.tasks.navigation:run_compare",
    "robot": "pixelpilot.tasks.robot:run",
}


# name -> "module:function(options) -> RunConfig": the config a task trains (its data prepared, its env
# kwargs filled in), without its evaluation and report; what `pixelpilot sweep --task NAME` trains.
TRAINING: dict[str, str] = {
    "atari": "pixelpilot.tasks.atari:training_config",
    "cartpole": "pixelpilot.tasks.generic:cartpole_training_config",
    "illumination": "pixelpilot.tasks.illumination:training_config",
}


def get_training(name: str) -> Callable[[TaskOptions], RunConfig]:
    if name not in TRAINING:
        known = f"; the tasks a sweep trains: {', '.join(sorted(TRAINING))}" if name in TASKS else ""
        raise PixelpilotError(f"--task {name}: no task of that name trains in a sweep{known}; pass one of "
                              f"{', '.join(sorted(TRAINING))}, or sweep a config without a task: section")
    module, fn = TRAINING[name].split(":")
    return getattr(importlib.import_module(module), fn)


def get_task(name: str) -> TaskFn:
    if name not in TASKS:
        raise PixelpilotError(f"unknown task {name!r}; choose one of: {', '.join(sorted(TASKS))}")
    module, fn = TASKS[name].split(":")
    # imported by name when the task runs: task modules pull in heavy libraries (mujoco, diffusers)
    return getattr(importlib.import_module(module), fn)
