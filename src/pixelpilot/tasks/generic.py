"""Generic tasks: train, evaluate and report on a config (the CartPole sanity task lives here)."""

from __future__ import annotations

from pathlib import Path

from pixelpilot.config import RunConfig, load_config
from pixelpilot.core.errors import ConfigError
from pixelpilot.core.io import atomic_write_json, atomic_write_text
from pixelpilot.evaluation.evaluate import evaluate_run, load_policy
from pixelpilot.reporting.plots import plot_training_curve
from pixelpilot.tasks.common import check_envs, resumable, task_run_dir, task_videos, train_config
from pixelpilot.tasks.registry import TaskOptions, cli_overrides

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def task_overrides(options: TaskOptions) -> list[str]:
    return cli_overrides(options.overrides, options.seed, options.device)


def generic_config(options: TaskOptions, default_config: Path) -> RunConfig:
    """The config of a generic task: it has no task settings, so a task: key is a mistake, not ignored."""
    cfg = load_config(options.config or default_config, task_overrides(options))
    if cfg.task:
        key = next(iter(cfg.task))
        raise ConfigError(f"{options.config or default_config}: unknown key 'task.{key}' (this task has no task "
                          "settings); remove it or check its spelling")
    return cfg


def run_config(options: TaskOptions, default_config: Path) -> dict:
    """Train into OUT/run (resuming if it holds an unfinished run), evaluate, plot, write OUT/report.md."""
    cfg = generic_config(options, default_config)
    out = Path(options.out)
    run_dir = task_run_dir(out)
    check_envs(cfg)
    result = train_config(cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet)
    best = cfg.eval.interval > 0 and (run_dir / "checkpoints" / "best").is_dir()
    metrics = evaluate_run(run_dir, write=False, checkpoint="best" if best else "latest")
    metrics.update(train_env_steps=result.env_steps, train_wall_clock_s=round(result.wall_clock_s, 2))
    metrics["videos"], video_lines = task_videos(load_policy(run_dir, checkpoint=metrics["checkpoint"]), cfg, out)
    atomic_write_json(out / "metrics.json", metrics)
    plot_training_curve(run_dir / "progress.jsonl", out / "training_curve.png", title=f"{cfg.name}: {cfg.env.id}")
    lo, hi = metrics["return_ci95"]
    atomic_write_text(out / "report.md", "\n".join([
        f"# {cfg.name}: {cfg.env.id}",
        "",
        f"Trained {result.env_steps:,} env steps in {result.wall_clock_s:.1f} s (the run: `run/`).",
        "",
        "| metric | value |", "|---|---|",
        f"| evaluation episodes | {metrics['episodes']} (seeds from {metrics['seed']}) |",
        f"| mean return | {metrics['mean_return']:.2f} (95% CI {lo:.2f} to {hi:.2f}) |",
        f"| mean episode length | {metrics['mean_length']:.1f} |",
        "",
        "![training curve](training_curve.png)",
        "",
        *video_lines,
    ]))
    return metrics


def cartpole_training_config(options: TaskOptions) -> RunConfig:
    """What ``pixelpilot run cartpole`` trains (a sweep's trials train it)."""
    return generic_config(options, CONFIG_DIR / "cartpole.yaml")


def run_cartpole(options: TaskOptions) -> dict:
    return run_config(options, CONFIG_DIR / "cartpole.yaml")
