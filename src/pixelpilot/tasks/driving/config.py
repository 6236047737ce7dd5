"""The driving task's settings (``task:``), its default config and its held-out evaluation config.

The ``task:`` section is the task's own: it is removed from the config the run is trained with
(:func:`training_config`), so changing an evaluation or attack setting never makes a finished run
look like a different one (the run's config digest covers every section it was trained with).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig, config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.tasks.registry import TaskOptions, packaged_config
from pixelpilot.tasks.registry import load_task_config as _load

ENV_ID = "pixelpilot/Driving-v0"
MAX_SEED = 2**31 - 1


class DrivingTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # final evaluation: DQN, lane keeper and random policy on the same episode seeds, on roads that
    # neither training (road seeds from 0) nor the periodic evaluation that picks checkpoints/best
    # (env.eval_kwargs.road_seed_offset) ever drove
    # 100 episodes on 100 roads: a 95 % CI of about +-0.08 on a collision rate near 0.2. With 20 (the old
    # default) one seed's DQN measured 0.10 and, on 100, 0.27: 20 cannot tell a 10 % goal from 25 %
    eval_episodes: int = Field(100, ge=1, le=10_000)
    eval_seed: int = Field(3_000_000, ge=0, le=MAX_SEED)
    eval_road_seed_offset: int = Field(200_000, ge=0, le=MAX_SEED)
    eval_num_roads: int = Field(100, ge=1, le=100_000)   # size of the held-out road pool
    eval_num_envs: int = Field(1, ge=1, le=64)           # envs stepped in lockstep (results do not depend on it)
    # the same DQN evaluated again in a car with its own emergency braking (Driving-v0 aeb=True, not in the
    # paper): policy "dqn_aeb" beside "dqn", goals stated for both; training and the attacks stay without it
    aeb: bool = True
    # issue 13's goals on held-out roads
    route_completion_target: float = Field(0.8, gt=0.0, le=1.0)
    collision_rate_target: float = Field(0.1, ge=0.0, le=1.0)
    # report figures
    trajectory_episodes: int = Field(4, ge=1, le=32)     # top-down plot: the first N evaluation episodes
    strip_frames: int = Field(6, ge=1, le=16)            # semantic + LiDAR strip of the DQN's first episode
    # the attack study (paper 004 Figs. 3-5): the grid on the trained agent over several seed sets
    attacks: bool = True
    attack_episodes: int = Field(3, ge=1, le=1000)       # episodes per seed set
    attack_seed_sets: int = Field(3, ge=1, le=100)       # paper: one long evaluation; we ask >= 3 sets
    attack_seed: int = Field(4_000_000, ge=0, le=MAX_SEED)
    attack_seed_stride: int = Field(10_000, ge=1, le=10_000_000)


def default_config_path() -> Path:
    return packaged_config("driving.yaml")


def load_task_config(options: TaskOptions) -> tuple[RunConfig, DrivingTaskConfig]:
    cfg, task = _load(options, "driving.yaml", DrivingTaskConfig, ENV_ID, "driving")
    if task.eval_seed + task.eval_episodes > MAX_SEED:
        raise PixelpilotError(f"task.eval_seed={task.eval_seed}: the episode seeds run past {MAX_SEED}; "
                              "pass a smaller seed")
    last = task.attack_seed + (task.attack_seed_sets - 1) * task.attack_seed_stride + task.attack_episodes
    if last > MAX_SEED:
        raise PixelpilotError(f"task.attack_seed={task.attack_seed}: the attack seed sets run past {MAX_SEED}; "
                              "pass a smaller attack_seed or attack_seed_stride")
    return cfg, task


def training_config(cfg: RunConfig) -> RunConfig:
    """The config the run is trained with: everything but the task's own section."""
    return cfg.model_copy(update={"task": {}})


def heldout_config(cfg: RunConfig, task: DrivingTaskConfig) -> RunConfig:
    """The run's config with evaluation on the task's held-out road pool."""
    data = cfg.model_dump(mode="json")
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], "road_seed_offset": task.eval_road_seed_offset,
                                  "num_roads": task.eval_num_roads, "road_seed": None}
    data["task"] = {}
    return config_from_dict(data, source="driving held-out roads")


__all__ = ["DrivingTaskConfig", "ENV_ID", "default_config_path", "heldout_config", "load_task_config",
           "training_config"]
