"""Atari: one ALE game from its pixels, scored whole games by the standard protocol, raw and human-normalised.

``pixelpilot run atari --set env.id=ALE/Breakout-v5`` trains ``configs/atari-pqn.yaml`` (or
``--config configs/atari-dqn.yaml``) on one ALE game, then evaluates the chosen checkpoint with the standard protocol (Machado et al. 2018): sticky actions as v5
has them (repeat_action_probability 0.25), up to 30 no-op starts, at most 108,000 frames per game,
whole games with the game's own score (the training-only wrappers, episodic life and reward clipping,
left out). Reports the raw score and the human-normalised one, (score - random) / (human - random),
from the published random and human scores shipped in ``scores.json`` (which names its source), the
learning curve against env steps and against wall clock, and a few of the frames the agent saw.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import episode_summary
from pixelpilot.evaluation.policy import Policy
from pixelpilot.evaluation.rollout import epsilon_greedy, rollout
from pixelpilot.tasks.atari.report import FrameGrabber, plot_curves, save_frames, write_report
from pixelpilot.tasks.protocol import Task, TaskRun

SCORES = Path(__file__).resolve().parent / "scores.json"
# the standard protocol's settings (Machado et al. 2018, section 5; Mnih et al. 2015 for the no-ops)
STICKY = 0.25
NOOP_MAX = 30
MAX_FRAMES = 108_000


class AtariTask(BaseModel):
    """The ``task:`` section of an Atari config (all optional)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    eval_episodes: int = Field(10, ge=1)   # CleanRL's evaluation plays 10 episodes
    frames: int = Field(4, ge=0, le=16)    # frames of the first evaluation game saved into frames.png


def game_name(env_id: str) -> str:
    """``ALE/MontezumaRevenge-v5`` -> ``montezuma_revenge`` (the scores table's key)."""
    name = env_id.removeprefix("ALE/").split("-v")[0]
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def reference_scores(env_id: str) -> dict | None:
    """{"random": ..., "human": ...} of the game, or None for a game the published tables lack."""
    return json.loads(SCORES.read_text())["games"].get(game_name(env_id))


def normalised(score: float, ref: dict | None) -> float | None:
    return None if ref is None else (score - ref["random"]) / (ref["human"] - ref["random"])


def check(run: TaskRun) -> None:
    if not run.cfg.env.id.startswith("ALE/"):
        raise PixelpilotError(f"{run.source}: the atari task plays ALE games; set env.id=ALE/<Game>-v5, e.g. "
                              "--set env.id=ALE/Breakout-v5")


def _wrapper_setting(env, attr: str):
    while env is not None:
        if hasattr(env, attr):
            return getattr(env, attr)
        env = getattr(env, "env", None)
    return None


def protocol(cfg: RunConfig) -> dict:
    """The evaluation env's settings as the emulator and wrappers hold them, and whether they are the
    standard protocol's."""
    env = make_env(cfg.env, evaluation=True)
    try:
        ale = env.unwrapped.ale
        got = {"repeat_action_probability": round(float(ale.getFloat("repeat_action_probability")), 4),
               "noop_max": _wrapper_setting(env, "noop_max"),
               "max_frames": int(ale.getInt("max_num_frames_per_episode")),
               "frame_skip": _wrapper_setting(env, "frame_skip")}
    finally:
        env.close()
    got["standard"] = (got["repeat_action_probability"] == STICKY and got["noop_max"] == NOOP_MAX
                       and got["max_frames"] == MAX_FRAMES)
    return got


def prepare(run: TaskRun) -> None:
    run.state["protocol"] = protocol(run.train_cfg)


def evaluate_trained(policy: Policy, cfg: RunConfig, task: AtariTask, run: TaskRun) -> dict:
    """Whole games of the chosen checkpoint on the evaluation env; the first game's frames kept."""
    seeds = [cfg.eval.seed + i for i in range(task.eval_episodes)]
    envs = [make_env(cfg.env, evaluation=True)]
    grab = run.state["frames"] = FrameGrabber(task.frames)
    try:
        act = epsilon_greedy(policy, cfg.agent.eval_epsilon, np.random.default_rng(cfg.eval.seed))
        ep = rollout(envs, act, seeds, [grab])
        n_actions = int(envs[0].action_space.n)
    finally:
        envs[0].close()
    ref = reference_scores(cfg.env.id)
    metrics = {"seed": seeds[0], "epsilon": cfg.agent.eval_epsilon, "checkpoint": run.checkpoint,
               "checkpoint_step": policy.step, **episode_summary(ep, n_actions)}
    metrics.update(env_id=cfg.env.id, game=game_name(cfg.env.id), protocol=run.state["protocol"], reference=ref,
                   human_normalised=normalised(metrics["mean_return"], ref),
                   scores_source=json.loads(SCORES.read_text())["source"],
                   train_env_steps=int(run.counters["env_steps"]),
                   train_wall_clock_s=round(float(run.counters["wall_clock_s"]), 2))
    return metrics


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    cfg, frames = run.train_cfg, run.settings.frames
    if frames:
        save_frames(run.state["frames"].frames, out / "frames.png")
    plot_curves(run.run_dir, out / "learning_curve.png", f"{cfg.name}: {cfg.env.id}")
    write_report(out / "report.md", cfg, metrics, frames=bool(frames))


TASK = Task(name="atari", config="atari-pqn.yaml", settings=AtariTask, check=check, prepare=prepare,
            training_config=lambda cfg, task: cfg, evaluate=evaluate_trained, report=write_task_report)

__all__ = ["TASK", "AtariTask", "game_name", "normalised", "protocol", "reference_scores"]
