"""Which checkpoint a task evaluates: the periodic evaluation's best, confirmed against the last one.

The periodic evaluation picks ``checkpoints/best`` on a few episodes, and the pick is the maximum of
several noisy means: its own figure is biased upward (the winner's curse) and a checkpoint a hair
ahead on 20 episodes may be behind on 500. With ``eval.confirm_episodes: N`` the runner plays the best
and the last checkpoint again on N fresh episodes of the same evaluation env (seeds right after the
periodic evaluation's, so neither saw them when it was picked), scores both by ``eval.best_metric``
and keeps the best only where it is ahead there; a tie goes to the last (more training). Off (0),
the best is taken as the periodic evaluation found it. The record is kept in ``run/checkpoint_pick.json``
and read back by a rerun while the checkpoints, the episodes and the metric are the same (a rerun
re-evaluates without playing them again).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json, read_json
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


PICK_FILE = "checkpoint_pick.json"


def kept_record(path: Path, expect: dict[str, Any], steps: dict[str, int]) -> dict | None:
    """The record a former pick kept, where it is for the same checkpoints, episodes and metric and its
    choice follows from its figures (an untrusted file: anything else is played again)."""
    try:
        rec = read_json(path, "checkpoint pick", "it is played again")
    except PixelpilotError:
        return None
    try:
        same = all(rec[k] == v for k, v in expect.items()) and all(rec[c]["step"] == s for c, s in steps.items())
        figures = [float(rec[c][expect["metric"]]) for c in ("best", "latest")]
        higher = bool(rec["higher_is_better"])
    except (KeyError, TypeError, ValueError):
        return None
    chosen = "best" if confirmed(*figures, higher) else "latest"
    return rec if same and rec.get("chosen") == chosen else None


def confirm_best(run_dir, cfg: RunConfig) -> dict[str, Any] | None:
    """Play ``best`` and ``latest`` on ``eval.confirm_episodes`` fresh episodes; the record of the choice
    (each candidate's step and figure, the episodes' seeds, the one chosen), kept in the run folder.
    None where the best is the last checkpoint (nothing to choose)."""
    ec, name = cfg.eval, cfg.eval.best_metric
    expect = {"metric": name, "episodes": ec.confirm_episodes, "seed": confirm_seed(cfg)}
    policies = {c: load_policy(run_dir, checkpoint=c) for c in ("best", "latest")}
    if policies["best"].step == policies["latest"].step:
        return None
    path = Path(run_dir) / PICK_FILE
    kept = kept_record(path, expect, {c: p.step for c, p in policies.items()}) if path.is_file() else None
    if kept is not None:
        return kept
    record: dict[str, Any] = dict(expect)
    for checkpoint, policy in policies.items():
        m = run_episodes(policy, cfg, ec.confirm_episodes, expect["seed"], cfg.agent.eval_epsilon)
        figure = float(m.get(name, np.nan))
        record[checkpoint] = {"step": policy.step, name: figure if np.isfinite(figure) else None,
                              "mean_return": m["mean_return"], "return_ci95": m["return_ci95"]}
    higher = metric_direction(cfg)
    keep = confirmed(*(np.nan if record[c][name] is None else record[c][name] for c in ("best", "latest")), higher)
    record["higher_is_better"] = higher
    record["chosen"] = "best" if keep else "latest"
    atomic_write_json(path, record)
    return record


def pick_lines(record: dict) -> list[str]:
    """report.md's lines on the choice."""
    name = record["metric"]
    b, la = record["best"], record["latest"]
    fig = {c: "n/a" if record[c][name] is None else f"{record[c][name]:.4g}" for c in ("best", "latest")}
    return ["", "## Checkpoint choice", "",
            f"The periodic evaluation's best (step {b['step']:,}) and the last checkpoint (step {la['step']:,}) "
            f"played again on {record['episodes']} fresh episodes (seeds {record['seed']:,} on): {name} "
            f"{fig['best']} against {fig['latest']}; evaluated: **{record['chosen']}** "
            "(the best only where it is ahead; eval.confirm_episodes)."]


__all__ = ["PICK_FILE", "confirm_best", "confirm_seed", "confirmed", "kept_record", "pick_lines"]
