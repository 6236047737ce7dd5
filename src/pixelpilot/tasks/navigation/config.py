"""The navigation task's settings (``task:``), and its test-layout evaluation config."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig, config_from_dict, validate_section
from pixelpilot.dreams.schedule import DreamConfig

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


def dream_config(task: NavigationTaskConfig, source: str):
    return validate_section(DreamConfig, task.dream, prefix="task.dream", source=source)


def test_config(cfg: RunConfig) -> RunConfig:
    """The run's config with evaluation on the test layouts (never trained on, never used to pick)."""
    data = cfg.model_dump(mode="json")
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], "layout_split": "test"}
    return config_from_dict(data, source="navigation test")


