"""The robot task's settings (``task:``) and the configs derived from them."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pixelpilot.config import RunConfig, config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.perception.detector import DetectorConfig

ENV_ID = "pixelpilot/Robot-v0"
MAX_SEED = 2**31 - 1


class DetectorSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    arch: str = "small"
    min_size: int = Field(80, ge=16, le=2048)
    max_size: int = Field(160, ge=16, le=4096)
    proposals: int = Field(150, ge=1, le=2000)
    iterations: int = Field(150, ge=0, le=1_000_000)
    batch_size: int = Field(4, ge=1, le=256)
    lr: float = Field(0.02, gt=0.0, le=1.0)
    warmup: int = Field(50, ge=0)
    schedule: str = "cosine"
    checkpoint_every: int = Field(100, ge=1)
    threshold: float = Field(0.5, gt=0.0, lt=1.0)
    threads: int = Field(1, ge=1, le=64)
    repeat_threshold: float = Field(0.0, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _known(self) -> "DetectorSection":
        # checked where the config is read: a bad arch or schedule otherwise fails in a background
        # detector process while the DQN trains
        try:
            self.detector_config()
        except PixelpilotError as exc:
            raise ValueError(str(exc)) from None
        return self

    def detector_config(self, seed: int = 0) -> DetectorConfig:
        cfg = DetectorConfig(**self.model_dump(), seed=seed)
        cfg.validate()
        return cfg


class RobotTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scenario_seeds: int = Field(50, ge=5, le=100_000)     # CV pool 0..N-1
    folds: int = Field(5, ge=2, le=50)
    train_seed_offset: int = Field(100_000, ge=0, le=MAX_SEED)
    train_seeds: int = Field(200, ge=1, le=1_000_000)
    steps_per_seed: int = Field(40, ge=1, le=10_000)
    every: int = Field(8, ge=1, le=10_000)
    eval_episodes_per_fold: int = Field(4, ge=1, le=10_000)
    loop_detector: str = "faster_rcnn"
    train_heatmap: str = "faster_rcnn"
    detector: DetectorSection = Field(default_factory=DetectorSection)
    # fold detectors trained at once, one process each on detector.threads threads (1: one after another)
    detector_workers: int = Field(1, ge=1, le=64)
    # objects shorter than this (px, in the camera frame) are don't-care in the detection scores
    # (KITTI's convention; box_metrics); 0 scores every object. The scores of every size are beside.
    min_object_height: int = Field(0, ge=0, le=10_000)
    # issue 14's goals
    recall_target: float = Field(0.9, gt=0.0, le=1.0)
    precision_target: float = Field(0.9, gt=0.0, le=1.0)
    collision_target: float = Field(0.05, ge=0.0, le=1.0)
    loop_fps_target: float = Field(10.0, gt=0.0)


def training_config(cfg: RunConfig, task: RobotTaskConfig) -> RunConfig:
    """The DQN's config: the task section removed, the training scenario pool set (disjoint from the folds)."""
    data = cfg.model_dump(mode="json")
    seeds = list(range(task.train_seed_offset, task.train_seed_offset + task.train_seeds))
    data["env"]["kwargs"] = {**data["env"]["kwargs"], "scenario_seeds": seeds}
    data["task"] = {}
    return config_from_dict(data, source="robot training")


def world_kwargs(cfg: RunConfig) -> dict:
    """The env's kwargs without the training scenario pool (the task picks scenario seeds itself)."""
    return {k: v for k, v in cfg.env.kwargs.items() if k not in ("scenario_seeds", "scenario_seed")}


__all__ = ["ENV_ID", "RobotTaskConfig", "training_config", "world_kwargs"]
