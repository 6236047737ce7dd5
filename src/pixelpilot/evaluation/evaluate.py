"""Evaluation: a policy on seeded, unseen episodes of the run's evaluation env."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.core.actuators import action_names
from pixelpilot.core.io import atomic_write_json
from pixelpilot.core.metrics import declared_metrics
from pixelpilot.envs import make_env
from pixelpilot.evaluation.policy import Policy, load_policy
from pixelpilot.evaluation.record import EpisodeVideos, env_fps, make_video_env
from pixelpilot.evaluation.rollout import Episodes, epsilon_greedy, rollout
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.reporting.video import FrameWorker


def episode_summary(ep: Episodes, n_actions: int) -> dict:
    """Return statistics, the action distribution and the world's declared metrics of a rollout."""
    r = ep.returns
    lo, hi = bootstrap_ci(r)
    return {
        "episodes": int(r.size), "mean_return": float(r.mean()), "std_return": float(r.std()),
        "return_ci95": [lo, hi], "min_return": float(r.min()), "max_return": float(r.max()),
        "mean_length": float(ep.lengths.mean()),
        "action_distribution": ep.action_distribution(n_actions).tolist(),
        "returns": [float(x) for x in r],
        **ep.summary,
    }


# the numbers every evaluation's metrics.json holds, whatever the world
EVALUATION_FIGURES = ("episodes", "mean_return", "std_return", "min_return", "max_return", "mean_length",
                      "checkpoint_step")


def evaluation_figures(cfg: RunConfig) -> list[str]:
    """The numbers an evaluation of ``cfg``'s runs writes: the return statistics and the metrics its
    evaluation env declares (what a sweep's table may read)."""
    env = make_env(cfg.env, evaluation=True)
    try:
        return [*EVALUATION_FIGURES, *(m.name for m in declared_metrics(env))]
    finally:
        env.close()


def run_episodes(policy, cfg: RunConfig, episodes: int, seed: int, epsilon: float = 0.0,
                 num_envs: int | None = None, video: int = 0, video_dir: Path | None = None) -> dict:
    """Play ``episodes`` episodes on the evaluation env, episode i seeded with ``seed + i``
    (``num_envs`` of them at once, default ``eval.num_envs``; the results do not depend on it at
    epsilon 0). ``video`` > 0: the first ``video`` episodes also as MP4 + GIF in ``video_dir``
    (:mod:`pixelpilot.evaluation.record`); the metrics then list them under ``videos``."""
    n = max(1, min(num_envs or cfg.eval.num_envs, episodes))
    worker = FrameWorker().start() if video else None  # it starts while the envs are made
    seeds = [seed + i for i in range(episodes)]
    envs, videos = [], None
    try:
        envs += [make_video_env(cfg.env) if video else make_env(cfg.env, evaluation=True) for _ in range(n)]
        if video:
            videos = EpisodeVideos(envs, seeds, min(video, episodes), video_dir, action_names(envs[0]),
                                   env_fps(envs[0]), worker=worker)
        ep = rollout(envs, epsilon_greedy(policy, epsilon, np.random.default_rng(seed)), seeds,
                     [videos] if videos is not None else [])
        n_actions = int(envs[0].action_space.n)
        if videos is not None:
            videos.finish()
    except BaseException:
        if worker is not None:
            worker.shutdown()  # the videos not finished are dropped
        raise
    finally:
        for e in envs:
            e.close()
    extra = {"videos": videos.written} if videos is not None else {}
    return {"seed": seed, "epsilon": epsilon, **episode_summary(ep, n_actions), **extra}


def evaluate_run(run_dir: str | Path, episodes: int | None = None, seed: int | None = None,
                 epsilon: float | None = None, device: str = "cpu", write: bool = True,
                 checkpoint: str = "latest", video: int = 0) -> dict:
    """``video`` > 0: the first ``video`` episodes also as RUN/videos/episode_<seed>.mp4 (and .gif)."""
    policy = load_policy(run_dir, device, checkpoint)
    cfg = policy.config
    metrics = run_episodes(policy, cfg, episodes or cfg.eval.episodes,
                           cfg.eval.seed if seed is None else seed,
                           cfg.agent.eval_epsilon if epsilon is None else epsilon,
                           video=video, video_dir=Path(run_dir) / "videos")
    metrics.update(env_id=cfg.env.id, checkpoint_step=policy.step, checkpoint=checkpoint)
    if write:
        atomic_write_json(Path(run_dir) / "metrics.json", metrics)
    return metrics


__all__ = ["EVALUATION_FIGURES", "Policy", "bootstrap_ci", "episode_summary", "evaluate_run", "evaluation_figures", "load_policy", "run_episodes"]
