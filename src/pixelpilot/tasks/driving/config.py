"""The driving task's settings (``task:``) and its held-out evaluation config.

The ``task:`` section is the task's own: it is removed from the config the run is trained with
(:func:`pixelpilot.tasks.protocol.without_task_section`), so changing an evaluation or attack setting
never makes a finished run look like a different one (the run's config digest covers every section
it was trained with).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig, config_from_dict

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
    # issue 43's goals on held-out roads: the DQN alone (issue 13's were 0.8 and 0.1), and in the car with its AEB
    route_completion_target: float = Field(0.85, gt=0.0, le=1.0)
    collision_rate_target: float = Field(0.08, ge=0.0, le=1.0)
    aeb_collision_rate_target: float = Field(0.02, ge=0.0, le=1.0)
    aeb_step_share_target: float = Field(0.03, ge=0.0, le=1.0)   # the share of steps the AEB may brake in
    # report figures
    trajectory_episodes: int = Field(4, ge=1, le=32)     # top-down plot: the first N evaluation episodes
    strip_frames: int = Field(6, ge=1, le=16)            # semantic + LiDAR strip of the DQN's first episode
    # the attack study (paper 004 Figs. 3-5): the grid on the trained agent over several seed sets
    attacks: bool = True
    attack_episodes: int = Field(3, ge=1, le=1000)       # episodes per seed set
    attack_seed_sets: int = Field(3, ge=1, le=100)       # paper: one long evaluation; we ask >= 3 sets
    attack_seed: int = Field(4_000_000, ge=0, le=MAX_SEED)
    attack_seed_stride: int = Field(10_000, ge=1, le=10_000_000)


def heldout_config(cfg: RunConfig, task: DrivingTaskConfig) -> RunConfig:
    """The run's config with evaluation on the task's held-out road pool."""
    data = cfg.model_dump(mode="json")
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], "road_seed_offset": task.eval_road_seed_offset,
                                  "num_roads": task.eval_num_roads, "road_seed": None}
    data["task"] = {}
    return config_from_dict(data, source="driving held-out roads")


__all__ = ["MAX_SEED", "DrivingTaskConfig", "ENV_ID", "heldout_config"]
