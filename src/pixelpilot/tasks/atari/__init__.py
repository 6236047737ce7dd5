"""The ``atari`` task: ``pixelpilot run atari --set env.id=ALE/Breakout-v5``.

Trains ``configs/atari-pqn.yaml`` (or ``--config configs/atari-dqn.yaml``) on one ALE game, then
evaluates the chosen checkpoint with the standard protocol (Machado et al. 2018): sticky actions as v5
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

from pixelpilot.config import RunConfig, load_config, validate_section
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import episode_summary
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.evaluation.rollout import epsilon_greedy, rollout
from pixelpilot.tasks.atari.report import FrameGrabber, plot_curves, save_frames, write_report
from pixelpilot.tasks.common import check_envs, resumable, task_run_dir, train_config
from pixelpilot.tasks.registry import TaskOptions, cli_overrides, packaged_config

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


def training_config(options: TaskOptions) -> RunConfig:
    """What ``pixelpilot run atari`` trains (its config with --set/--seed/--device applied)."""
    path = options.config or packaged_config("atari-pqn.yaml")
    cfg = load_config(path, cli_overrides(options.overrides, options.seed, options.device))
    if not cfg.env.id.startswith("ALE/"):
        raise PixelpilotError(f"{path}: the atari task plays ALE games; set env.id=ALE/<Game>-v5, e.g. "
                              "--set env.id=ALE/Breakout-v5")
    return cfg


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


def evaluate(run_dir: Path, cfg: RunConfig, task: AtariTask, checkpoint: str, out: Path) -> dict:
    """Whole games of the chosen checkpoint on the evaluation env; the first game's frames saved."""
    policy = load_policy(run_dir, "cpu", checkpoint)
    seeds = [cfg.eval.seed + i for i in range(task.eval_episodes)]
    envs = [make_env(cfg.env, evaluation=True)]
    grab = FrameGrabber(task.frames)
    try:
        ep = rollout(envs, epsilon_greedy(policy, cfg.agent.eval_epsilon, np.random.default_rng(cfg.eval.seed)), seeds, [grab])
        n_actions = int(envs[0].action_space.n)
    finally:
        envs[0].close()
    if task.frames:
        save_frames(grab.frames, out / "frames.png")
    return {"seed": seeds[0], "epsilon": cfg.agent.eval_epsilon, "checkpoint": checkpoint,
            "checkpoint_step": policy.step, **episode_summary(ep, n_actions)}


def run(options: TaskOptions) -> dict:
    cfg = training_config(options)
    task = validate_section(AtariTask, cfg.task, prefix="task")
    out = Path(options.out)
    run_dir = task_run_dir(out)
    check_envs(cfg)
    proto = protocol(cfg)
    result = train_config(cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet)
    best = cfg.eval.interval > 0 and (run_dir / "checkpoints" / "best").is_dir()
    metrics = evaluate(run_dir, cfg, task, "best" if best else "latest", out)
    ref = reference_scores(cfg.env.id)
    metrics.update(env_id=cfg.env.id, game=game_name(cfg.env.id), protocol=proto, reference=ref,
                   human_normalised=normalised(metrics["mean_return"], ref),
                   scores_source=json.loads(SCORES.read_text())["source"],
                   train_env_steps=result.env_steps, train_wall_clock_s=round(result.wall_clock_s, 2))
    plot_curves(run_dir, out / "learning_curve.png", f"{cfg.name}: {cfg.env.id}")
    atomic_write_json(out / "metrics.json", metrics)
    write_report(out / "report.md", cfg, metrics, frames=bool(task.frames))
    return metrics


__all__ = ["AtariTask", "game_name", "normalised", "protocol", "reference_scores", "run", "training_config"]
