"""What a task is: its settings, the config it trains, its evaluation and its report.

A task module builds one :class:`Task` and names it ``TASK``; :mod:`pixelpilot.tasks.registry` lists
the modules and :mod:`pixelpilot.tasks.runner` does everything the tasks share (load, check, train or
resume, pick the checkpoint, metrics.json, report.md), so a task module holds only what is its own.
A :class:`TaskRun` carries one run of a task through those steps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel

from pixelpilot.config import RunConfig
from pixelpilot.evaluation.policy import Policy
from pixelpilot.evaluation.record import VideoRequest
from pixelpilot.runs.folder import RUN_SUBDIR


@dataclass
class TaskRun:
    """One run of a task: where it writes, what it trains, and what its steps hand each other."""

    out: Path                      # OUT: metrics.json, report.md, figures and the run in OUT/run
    cfg: RunConfig                 # the loaded config, its task: section included
    settings: Any                  # the task's validated ``task:`` section
    train_cfg: RunConfig           # what the DQN trains (Task.training_config)
    source: str = "config"         # the config file, for one-line errors
    quiet: bool = False
    extra: dict = field(default_factory=dict)          # task-specific CLI flags (e.g. dream=True)
    options: Any = None                                # the TaskOptions it was loaded from (a study rereads them)
    # training hooks a task's prepare may set: a training-env wrapper (a sensor front end) and a sleep
    # phase (dream worlds); a sweep's trial sets on_row (its reporter to Ray Tune)
    wrap_env: Callable | None = None
    sleep: Any = None
    on_row: Callable[[str, dict], None] | None = None
    on_failure: list[Callable[[], None]] = field(default_factory=list)  # called if training raises
    counters: dict = field(default_factory=dict)       # the run's counters once trained (env_steps, wall_clock_s)
    checkpoint: str = "latest"                         # the checkpoint evaluated
    state: dict = field(default_factory=dict)          # what prepare and evaluate hand the report (data, traces)
    # the report's videos, set by run_task: a task's evaluate may hand ``videos.recorder`` to the rollout of the
    # trained policy's own episodes, which records the first eval.video_episodes as they are played; where no
    # rollout takes it, the runner plays those episodes again for the videos
    videos: VideoRequest | None = None
    started: float = field(default_factory=time.perf_counter)   # for the wall clock of this invocation

    @property
    def run_dir(self) -> Path:
        return self.out / RUN_SUBDIR

    def say(self, *parts) -> None:
        if not self.quiet:
            print(*parts, flush=True)


def best_checkpoint(settings: Any) -> str:
    """The default choice: the best periodic evaluation's weights (the runner falls back to the latest
    where the run has none)."""
    return "best"


@dataclass(frozen=True)
class Task:
    """A task: the steps that are its own; :func:`pixelpilot.tasks.runner.run_task` does the rest.

    - ``settings``: the pydantic model of its ``task:`` section (extra keys refused).
    - ``training_config(cfg, settings)``: the config the DQN trains (e.g. its data rendered into the env
      kwargs, its ``task:`` section removed so evaluation settings never make it another run).
    - ``evaluate(policy, cfg, settings, run) -> metrics``: the trained policy (``cfg``: the config it
      trained) scored by the task's own protocol; ``metric`` names its headline number (a sweep's score,
      better when higher with ``mode="max"``).
    - ``report(out, metrics, run)``: report.md and figures into ``out``.
    - optional: ``check(run)`` (checks of ``run.cfg`` beyond the model, before anything is written or
      rendered), ``prepare(run)``
      (work before training: data, detectors, training hooks), ``checkpoint(settings)`` ("best" or
      "latest"), ``flags`` (a CLI flag -> the override it stands for), ``study(run)`` (a task made of
      several runs, e.g. a comparison: replaces train, evaluate and report).
    """

    name: str
    config: str                                    # the packaged default config (src/pixelpilot/configs/)
    settings: type[BaseModel]
    training_config: Callable[[RunConfig, Any], RunConfig]
    evaluate: Callable[[Policy, RunConfig, Any, TaskRun], dict]
    report: Callable[[Path, dict, TaskRun], None]
    metric: str = "mean_return"
    mode: Literal["max", "min"] = "max"
    env_id: str | None = None                      # the env its config must train (None: any)
    check: Callable[[TaskRun], None] | None = None
    prepare: Callable[[TaskRun], None] | None = None
    checkpoint: Callable[[Any], str] = best_checkpoint
    flags: dict[str, str] = field(default_factory=dict)
    study: Callable[[TaskRun], dict] | None = None


def without_task_section(cfg: RunConfig, settings: Any = None) -> RunConfig:
    """The config without its ``task:`` section: the run's identity (its config digest) then covers only
    what training reads, so a rerun with other evaluation settings re-evaluates the same run."""
    return cfg.model_copy(update={"task": {}})


__all__ = ["Task", "TaskRun", "best_checkpoint", "without_task_section"]
