"""Which checkpoint a task evaluates: the periodic evaluation's best, confirmed against the last one.

The periodic evaluation picks ``checkpoints/best`` on a few episodes, and the pick is the maximum of
several noisy means: its own figure is biased upward (the winner's curse) and a checkpoint a hair
ahead on 20 episodes may be behind on 500. With ``eval.confirm_episodes: N`` the runner plays the best
and the last checkpoint again on N fresh episodes of the same evaluation env (seeds right after the
periodic evaluation's, so neither saw them when it was picked), scores both by ``eval.best_metric``
and keeps the best only where it is ahead there; a tie goes to the last (more training). Off (0),
the best is taken as the periodic evaluation found it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.core.metrics import declared_metrics, higher_is_better
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.evaluation.policy import load_policy


def confirmed(best: float, latest: float, higher: bool) -> bool:
    """Whether the best checkpoint's confirmation figure is strictly ahead of the last one's."""
    if not np.isfinite(best):
        return False
    if not np.isfinite(latest):
        return True
    return best > latest if higher else best < latest


def confirm_seed(cfg: RunConfig) -> int:
    """The first confirmation episode's seed: right after the periodic evaluation's episodes."""
    return cfg.eval.seed + cfg.eval.episodes


def metric_direction(cfg: RunConfig) -> bool:
    env = make_env(cfg.env, evaluation=True)
    try:
        return higher_is_better(cfg.eval.best_metric, declared_metrics(env))
    finally:
        env.close()


def confirm_best(run_dir, cfg: RunConfig) -> dict[str, Any]:
    """Play ``best`` and ``latest`` on ``eval.confirm_episodes`` fresh episodes; the record of the choice
    (each candidate's step and figure, the episodes' seeds, the one chosen)."""
    ec, name = cfg.eval, cfg.eval.best_metric
    seed = confirm_seed(cfg)
    record: dict[str, Any] = {"metric": name, "episodes": ec.confirm_episodes, "seed": seed}
    for checkpoint in ("best", "latest"):
        policy = load_policy(run_dir, checkpoint=checkpoint)
        m = run_episodes(policy, cfg, ec.confirm_episodes, seed, cfg.agent.eval_epsilon)
        record[checkpoint] = {"step": policy.step, name: float(m.get(name, np.nan)),
                              "mean_return": m["mean_return"], "return_ci95": m["return_ci95"]}
    higher = metric_direction(cfg)
    keep = confirmed(record["best"][name], record["latest"][name], higher)
    record["higher_is_better"] = higher
    record["chosen"] = "best" if keep else "latest"
    return record


def pick_lines(record: dict) -> list[str]:
    """report.md's lines on the choice."""
    name = record["metric"]
    b, la = record["best"], record["latest"]
    return ["", "## Checkpoint choice", "",
            f"The periodic evaluation's best (step {b['step']:,}) and the last checkpoint (step {la['step']:,}) "
            f"played again on {record['episodes']} fresh episodes (seeds {record['seed']:,} on): {name} "
            f"{b[name]:.4g} against {la[name]:.4g}; evaluated: **{record['chosen']}** "
            "(the best only where it is ahead; eval.confirm_episodes)."]


__all__ = ["confirm_best", "confirm_seed", "confirmed", "pick_lines"]
