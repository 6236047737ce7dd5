"""The navigation task's settings (``task:``), its default config and its test-layout evaluation config."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig, config_from_dict, load_config, validate_section
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.dreams.schedule import DreamConfig
from pixelpilot.tasks.registry import TaskOptions, cli_overrides

ENV_ID = "pixelpilot/Navigation-v0"


class NavigationTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    eval_episodes: int = Field(200, ge=1)        # final evaluation on test layouts
    eval_seed: int = 2_000_000                   # episode seeds of the final evaluation
    table2_block: int = Field(100, ge=1)         # paper Table 2: mean reward per 100 episodes
    success_target: float = Field(0.95, gt=0.0, le=1.0)   # issue goal on held-out layouts
    compare_target: float = Field(0.90, gt=0.0, le=1.0)   # success rate the comparison times
    compare_seeds: list[int] = Field(default_factory=lambda: [0, 1, 2])
    dream_enabled: bool = False                  # --dream sets it
    dream: dict = Field(default_factory=dict)    # pixelpilot.dreams.schedule.DreamConfig


def default_config_path() -> Path:
    return Path(str(importlib.resources.files("pixelpilot") / "configs" / "navigation.yaml"))


def load_task_config(options: TaskOptions) -> tuple[RunConfig, NavigationTaskConfig]:
    path = options.config or default_config_path()
    overrides = cli_overrides(options.overrides, options.seed, options.device)
    if options.extra.get("dream"):
        overrides.append("task.dream_enabled=true")
    cfg = load_config(path, overrides)
    task = validate_section(NavigationTaskConfig, cfg.task, prefix="task", source=str(path))
    if cfg.env.id != ENV_ID:
        raise PixelpilotError(f"{path}: env.id must be {ENV_ID} for the navigation task; fix env.id")
    return cfg, task


def dream_config(task: NavigationTaskConfig, source: str):
    return validate_section(DreamConfig, task.dream, prefix="task.dream", source=source)


def test_config(cfg: RunConfig) -> RunConfig:
    """The run's config with evaluation on the test layouts (never trained on, never used to pick)."""
    data = cfg.model_dump(mode="json")
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], "layout_split": "test"}
    return config_from_dict(data, source="navigation test")


