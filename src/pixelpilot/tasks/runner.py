"""The one runner of every task: ``pixelpilot run TASK`` and each trial of ``pixelpilot sweep --task``.

    load      the config: ``--config`` or the task's packaged one, ``--set``/``--seed``/``--device`` and
              the task's flags applied
    check     its ``task:`` section (the task's model), ``env.id``, the task's own checks, then the
              config it trains and every env built once: bad input stops here, before anything is written
    train     into ``OUT/run``, or resume it: a killed run goes on from its last checkpoint, a finished
              one is found finished and only re-evaluated; ``task.train=false`` (where a task has it)
              evaluates the run as it stands
    pick      the checkpoint: the task's choice (best by default), the latest where the run has no best;
              with ``eval.confirm_episodes`` the best only where it beats the latest on fresh episodes
              (:mod:`pixelpilot.tasks.pick`, recorded as metrics.json's ``checkpoint_pick``)
    evaluate  then ``OUT/metrics.json`` (strict JSON: NaN and inf as null) and ``OUT/report.md``
    videos    ``eval.video_episodes`` episodes of the chosen checkpoint as ``OUT/videos`` (MP4 + GIF),
              listed in metrics.json and shown at the end of report.md: every task's report (0 turns it
              off). A task whose evaluation takes ``run.videos`` records its own first episodes as it plays
              them (illumination); for the others this step plays the first evaluation seeds of the
              evaluation env again

A sweep's trial runs load (from its plan), prepare, train, pick and evaluate, without the report
(and without videos).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixelpilot.config import load_config, validate_section
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.evaluation.record import VideoRequest
from pixelpilot.runs import load_counters
from pixelpilot.runs.outputs import check_output
from pixelpilot.tasks.common import append_to_report, check_envs, dream_lines, resumable, task_videos, train_config
from pixelpilot.tasks.pick import confirm_best, pick_lines
from pixelpilot.tasks.protocol import Task, TaskRun
from pixelpilot.tasks.registry import TaskOptions, cli_overrides, get_task, packaged_config


def load_settings(task: Task, options: TaskOptions) -> TaskRun:
    """The task's config loaded and checked (its settings, its env id, the task's own checks); one-line
    errors. The config it trains is not made yet (``run.train_cfg`` is the loaded config)."""
    path = options.config or packaged_config(task.config)
    for flag, on in options.extra.items():
        if on and flag not in task.flags:
            raise PixelpilotError(f"--{flag} is not a flag of the {task.name} task; drop it")
    flags = [override for flag, override in task.flags.items() if options.extra.get(flag)]
    cfg = load_config(path, cli_overrides(options.overrides, options.seed, options.device) + flags)
    settings = validate_section(task.settings, cfg.task, prefix="task", source=str(path))
    if task.env_id is not None and cfg.env.id != task.env_id:
        raise PixelpilotError(f"{path}: env.id must be {task.env_id} for the {task.name} task; fix env.id")
    run = TaskRun(out=Path(options.out), cfg=cfg, settings=settings, train_cfg=cfg, source=str(path),
                  quiet=options.quiet, extra=dict(options.extra), options=options)
    if task.check is not None:
        task.check(run)
    return run


def load_task(task: Task, options: TaskOptions) -> TaskRun:
    """The task's config loaded and checked, and the config it trains: one-line errors, nothing written."""
    run = load_settings(task, options)
    run.train_cfg = task.training_config(run.cfg, run.settings)
    check_envs(run.train_cfg)
    return run


def train_or_resume(run: TaskRun) -> None:
    """Train ``run.train_cfg`` into ``run.run_dir`` (resuming what it holds) and read its counters."""
    if getattr(run.settings, "train", True):
        try:
            train_config(run.train_cfg, run.run_dir, resume=resumable(run.run_dir), quiet=run.quiet,
                         sleep=run.sleep, on_row=run.on_row, wrap_env=run.wrap_env)
        except BaseException:
            for stop in run.on_failure:  # e.g. a detector training beside the DQN: its checkpoint resumes later
                stop()
            raise
    elif not (run.run_dir / "checkpoints" / "latest.json").is_file():
        raise PixelpilotError(f"task.train=false evaluates the run in {run.run_dir}, but it has no checkpoint; "
                              "train it first (drop task.train=false)")
    run.counters = load_counters(run.run_dir)
    run.say(f"trained {run.counters['env_steps']:,} env steps in {run.counters['wall_clock_s']:.1f} s")


def pick_checkpoint(task: Task, run: TaskRun) -> str:
    best = task.checkpoint(run.settings) == "best" and (run.run_dir / "checkpoints" / "best").is_dir()
    if not best:
        return "latest"
    pick = confirm_best(run.run_dir, run.train_cfg) if run.train_cfg.eval.confirm_episodes else None
    if pick is None:
        return "best"
    run.state["checkpoint_pick"] = pick
    run.say(pick_lines(pick)[-1])
    return pick["chosen"]


def finite(x):
    """NaN / inf -> None and numpy scalars -> Python numbers, recursively (metrics.json is strict JSON)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def train_and_evaluate(task: Task, run: TaskRun) -> dict:
    """Prepare, train or resume, pick the checkpoint and evaluate: the task's metrics."""
    run.out.mkdir(parents=True, exist_ok=True)
    if task.prepare is not None:
        task.prepare(run)
    train_or_resume(run)
    run.checkpoint = pick_checkpoint(task, run)
    policy = load_policy(run.run_dir, checkpoint=run.checkpoint)
    metrics = finite(task.evaluate(policy, run.train_cfg, run.settings, run))
    if "checkpoint_pick" in run.state:
        metrics["checkpoint_pick"] = finite(run.state["checkpoint_pick"])
    return metrics


def run_task(task: str | Task, options: TaskOptions, force: bool = False) -> dict:
    """``pixelpilot run TASK`` (a registered name, or a Task): its ``--out`` must be new, empty or this
    task's folder (or ``--force``)."""
    task = get_task(task) if isinstance(task, str) else task
    check_output(options.out, "run", force)
    run = load_task(task, options)
    if task.study is not None:
        return task.study(run)
    n = run.train_cfg.eval.video_episodes
    run.videos = VideoRequest(n, run.out / "videos") if n else None
    try:
        metrics = train_and_evaluate(task, run)
    except BaseException:
        if run.videos is not None:
            run.videos.abort()
        raise
    policy = load_policy(run.run_dir, checkpoint=run.checkpoint)
    metrics["videos"], video_lines = task_videos(policy, run.train_cfg, run.out, run.videos)
    atomic_write_json(run.out / "metrics.json", metrics)
    task.report(run.out, metrics, run)
    pick = pick_lines(run.state["checkpoint_pick"]) if "checkpoint_pick" in run.state else []
    append_to_report(run.out / "report.md", pick + dream_lines(run.run_dir, run.out) + video_lines)
    return metrics


__all__ = ["finite", "load_settings", "load_task", "pick_checkpoint", "run_task", "train_and_evaluate",
           "train_or_resume"]
