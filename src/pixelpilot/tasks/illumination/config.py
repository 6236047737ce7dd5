"""The illumination task's settings (``task:``): its data set, the studio, the quality metric and the
paper's section IV protocol."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pixelpilot.worlds.illumination.quality import QualityConfig
from pixelpilot.worlds.illumination.studio import PAPER_LEVELS

ENV_ID = "pixelpilot/Illumination-v0"


class IlluminationTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # Paper 000 section IV: three vehicles for training (their images split 2:1 into train/test);
    # the unseen vehicles test generalisation (not in the paper).
    train_vehicles: list[str] = Field(default_factory=lambda: ["white_sedan", "red_hatchback", "black_suv"])
    unseen_vehicles: list[str] = Field(default_factory=lambda: ["silver_sedan", "blue_suv", "yellow_compact"])
    # Captured datasets: manifest.csv files from a real rig; when set, nothing is rendered.
    manifests: list[str] | None = None
    # rendered datasets, one folder per vehicle and scene hash; None: $PIXELPILOT_CACHE/illumination,
    # else ~/.cache/pixelpilot/illumination (where gymnasium.make of the env without data renders too)
    cache_dir: str | None = None
    resolution: int = Field(32, ge=8, le=512)     # square observation side (paper: 224)
    # Studio (rendered datasets only); see pixelpilot.worlds.illumination.studio.StudioConfig
    levels: list[int] = Field(default_factory=lambda: list(PAPER_LEVELS))  # paper: 20 DALI levels per lamp
    captures: int = Field(3, ge=2)                # paper: 3 captures per setting
    dimming_curve: str = "linear"
    lamp_power: float = Field(2.0, gt=0.0)
    ambient: float = Field(0.12, ge=0.0)
    flicker: float = Field(0.05, ge=0.0)
    noise_std: float = Field(2.0, ge=0.0)
    render_seed: int = 0
    quality: QualityConfig = Field(default_factory=QualityConfig)
    test_fraction: float = Field(1 / 3, gt=0.0, lt=1.0)   # paper: 2:1 train/test split
    split_seed: int = 0
    step_size: int = Field(25, ge=1)              # settings moved per increase/decrease action
    abrupt_band: float = Field(0.05, gt=0.0, le=0.5)     # "very high / very low": top/bottom 5 % of settings
    train_abrupt_interval: int = Field(100, ge=0)        # abrupt changes while training (0: none)
    action_cost: float = Field(0.0, ge=0.0, lt=1.0)      # training reward penalty per move (paper: none)
    # Training rewards q >= margin, the margin chosen so that this share of the training images is
    # rewarded (a stricter zone than quality.zone_fraction); None: reward q >= 0 as the paper.
    train_zone_fraction: float | None = Field(None, gt=0.0, lt=1.0)
    eval_iterations: int = Field(2000, ge=10)            # paper section IV: 2000 iterations
    eval_abrupt_interval: int = Field(250, ge=1)         # abrupt change "at regular intervals"
    eval_seed: int = 12345
    # which weights the protocol evaluates: best, the checkpoint of the best periodic evaluation (eval.interval,
    # eval.best_metric), played on the training vehicles' *training* images in the protocol's shape
    # (eval_iterations steps, an abrupt change every eval_abrupt_interval), so the test images stay unseen
    # until the protocol; latest, the last checkpoint (the paper trains and uses the last network)
    checkpoint: Literal["best", "latest"] = "best"
    feedback_tune_iterations: int = Field(2000, ge=10)   # per candidate and sequence, on training images

    @model_validator(mode="after")
    def _check(self) -> "IlluminationTaskConfig":
        if not self.train_vehicles:
            raise ValueError("train_vehicles must list at least one vehicle")
        for key in ("train_vehicles", "unseen_vehicles"):
            names = getattr(self, key)
            if len(set(names)) != len(names):  # twice in one list: its images counted twice, its score weighted
                twice = sorted({n for n in names if names.count(n) > 1})
                raise ValueError(f"{key} lists {', '.join(twice)} twice; list each vehicle once")
        if set(self.train_vehicles) & set(self.unseen_vehicles):
            raise ValueError("a vehicle cannot be both a training and an unseen vehicle")
        if self.eval_abrupt_interval >= self.eval_iterations:
            raise ValueError("eval_abrupt_interval must be smaller than eval_iterations")
        if any(not 0 <= lv <= 254 for lv in self.levels) or len(set(self.levels)) != len(self.levels):
            raise ValueError("levels must be distinct DALI levels in 0-254")
        return self


__all__ = ["ENV_ID", "IlluminationTaskConfig"]
