"""CartPole from its state (no pixels): the sanity check that the learner learns.

Any config without a ``task:`` section runs as this task with ``--config``: trained into ``OUT/run``,
its chosen checkpoint played for ``eval.episodes`` greedy episodes (as ``pixelpilot evaluate`` does),
a training curve and a short report.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict

from pixelpilot.config import RunConfig
from pixelpilot.core.io import atomic_write_text
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.evaluation.policy import Policy
from pixelpilot.reporting.plots import plot_training_curve
from pixelpilot.tasks.protocol import Task, TaskRun


class NoSettings(BaseModel):
    """A generic config has no ``task:`` section."""

    model_config = ConfigDict(extra="forbid")


def training_config(cfg: RunConfig, settings: NoSettings) -> RunConfig:
    return cfg


def evaluate_trained(policy: Policy, cfg: RunConfig, settings: NoSettings, run: TaskRun) -> dict:
    metrics = run_episodes(policy, cfg, cfg.eval.episodes, cfg.eval.seed, cfg.agent.eval_epsilon)
    metrics.update(env_id=cfg.env.id, checkpoint_step=policy.step, checkpoint=run.checkpoint,
                   train_env_steps=int(run.counters["env_steps"]),
                   train_wall_clock_s=round(float(run.counters["wall_clock_s"]), 2))
    return metrics


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    cfg = run.train_cfg
    plot_training_curve(run.run_dir / "progress.jsonl", out / "training_curve.png", title=f"{cfg.name}: {cfg.env.id}")
    lo, hi = metrics["return_ci95"]
    atomic_write_text(out / "report.md", "\n".join([
        f"# {cfg.name}: {cfg.env.id}",
        "",
        f"Trained {metrics['train_env_steps']:,} env steps in {metrics['train_wall_clock_s']:.1f} s (the run: `run/`).",
        "",
        "| metric | value |", "|---|---|",
        f"| evaluation episodes | {metrics['episodes']} (seeds from {metrics['seed']}) |",
        f"| mean return | {metrics['mean_return']:.2f} (95% CI {lo:.2f} to {hi:.2f}) |",
        f"| mean episode length | {metrics['mean_length']:.1f} |",
        "",
        "![training curve](training_curve.png)",
    ]))


TASK = Task(name="cartpole", config="cartpole.yaml", settings=NoSettings, training_config=training_config,
            evaluate=evaluate_trained, report=write_task_report, metric="mean_return")
