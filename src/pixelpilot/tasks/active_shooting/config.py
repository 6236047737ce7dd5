"""The active-shooting task's settings (``task:``) and its evaluation envs.

The training run gets the config without its ``task:`` section: the task's settings decide only the
evaluation and the report, so a rerun with other ``task.*`` values (fewer episodes, say) resumes the
same run and re-evaluates it instead of refusing a changed config.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from pixelpilot.config import EnvConfig

ENV_ID = "pixelpilot/ActiveShooting-v0"
Split = Literal["train", "test"]


class FaceDetectorSettings(BaseModel):
    """``task.face_detector``: with ``env.kwargs.face_view`` > 0 the DQN trains on the face view cut
    around the face's true place; the task then trains a face detector on rendered frames of the
    training people (.face_finder) and evaluates the DQN on the view the detector
    finds (the figures the goals use), beside the true view (an upper bound)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    frames: int = Field(4000, ge=16)          # training frames (train people), ~45 s to render
    test_frames: int = Field(1000, ge=16)     # scored on the test people
    iterations: int = Field(1000, ge=1)       # SGD iterations of batch_size frames
    batch_size: int = Field(8, ge=1)
    arch: str = "small"                       # pixelpilot.perception.detector.ARCHS
    threshold: float = Field(0.5, gt=0.0, lt=1.0)   # a face is found at this score
    # RPN proposals per frame at inference (50 in training): 20 scored as 50 on the test people (mAP
    # 0.844 vs 0.845, centre error 1.50 px both) at 0.83x the time (BENCHMARKS.md "The face view")
    proposals: int = Field(20, ge=1)
    # train it in a second process while the DQN trains (2 cores: one each); false: after the DQN, here
    background: bool = True
    # a second stage (face_refiner.py beside this file): a small CNN corrects each find's centre on
    # the source render's crop around it (test people: median 1.8 -> 0.4 px); trained after the detector
    refine: bool = True
    refine_frames: int = Field(3000, ge=16)   # rendered frames of the training people, 4 crops each
    refine_steps: int = Field(3000, ge=1)     # Adam steps of 64 crops (~4 min on one core)
    seed: int = Field(0, ge=0)


class ActiveShootingTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    eval_episodes: int = Field(500, ge=1)            # per split and policy; paper section 3: 500
    eval_splits: list[Split] = Field(default_factory=lambda: ["train", "test"])  # paper Table 2
    # Episode i of every split and policy is seeded eval_seed + i: DRL, stay and scripted fly from the
    # same start poses. Far from the training seeds and from eval.seed (periodic evaluation).
    eval_seed: int = Field(3_000_000, ge=0)
    eval_num_envs: int = Field(8, ge=1, le=64)       # episodes played in lockstep (one forward pass)
    # processes that play the splits at once (one split each; 2 cores: 2). 1: one after the other, here
    eval_workers: int = Field(2, ge=1, le=8)
    checkpoint: Literal["best", "latest"] = "best"   # best: periodic evaluation on training people
    # the goals, on test people and the same episodes
    stay_ratio_target: float = Field(0.3, gt=0.0)      # DRL distance error <= 0.3 x stay's
    scripted_ratio_target: float = Field(1.5, gt=0.0)  # ... and <= 1.5 x the scripted controller's
    # the scripted geometric controller (pixelpilot.worlds.active_shooting.baselines.ScriptedController)
    scripted_angle_weight: float = Field(0.5, ge=0.0)
    scripted_margin: float = Field(0.8, gt=0.0, le=1.0)
    trajectory_episodes: int = Field(8, ge=1, le=64)   # test episodes drawn in the top-down plot
    face_detector: FaceDetectorSettings = Field(default_factory=FaceDetectorSettings)
    # with the face detector: DRL on the true face view (the detector's upper bound) plays the first this
    # many of each split's episodes (the same starts); 0 skips it. Fewer than eval_episodes: its frames
    # cost as much as DRL's own, and it is a diagnostic row, not a Table 2 one
    true_view_episodes: int = Field(100, ge=0)
    # false: evaluate the run already in OUT/run as it stands (e.g. stopped early), without training on
    train: bool = True

    @field_validator("eval_splits")
    @classmethod
    def _splits(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("list each split once, e.g. [train, test]")
        if "test" not in v:
            raise ValueError("must include test (the goals are measured on the test people), e.g. "
                             "[train, test]")
        return v


def split_env(env: EnvConfig, split: str) -> EnvConfig:
    """The evaluation env (eval_kwargs over kwargs) on one split's people, in eq. 4's reward alone
    and at their own sizes (whatever shaping and person_scale_jitter the training env adds)."""
    return env.model_copy(update={"eval_kwargs": {**env.eval_kwargs, "split": split, "shaping": 0.0,
                                                  "shaping_angle": 0.0, "person_scale_jitter": 0.0}})


__all__ = ["ENV_ID", "ActiveShootingTaskConfig", "FaceDetectorSettings", "split_env"]
