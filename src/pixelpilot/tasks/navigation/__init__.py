"""Paper 001: a DQN finds its way through generated grid layouts, optionally with dream worlds (--dream).

``pixelpilot run navigation [--dream]`` trains the paper's DQN on generated layouts (real only, or
with wake/sleep dream phases), evaluates it on held-out test layouts, and writes ``metrics.json`` and
``report.md`` with the training curve, success rate against real env steps, the paper's Table 2
(mean reward per block of episodes), frames of the agent on a test layout, and, for dream runs,
dream samples beside real frames. ``navigation-compare`` (:mod:`pixelpilot.tasks.navigation.compare`)
trains both variants on several seeds at the same real-step budget.

The ``task:`` section is validated by :class:`NavigationTaskConfig`; it stays in the run's config.
"""

from __future__ import annotations

from pathlib import Path
from time import perf_counter

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.dreams.schedule import DreamSchedule
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.evaluation.policy import Policy
from pixelpilot.reporting.logger import read_progress
from pixelpilot.tasks.common import guide_note, guide_summary
from pixelpilot.tasks.navigation.config import ENV_ID, NavigationTaskConfig, dream_config, test_config
from pixelpilot.tasks.navigation.report import write_report
from pixelpilot.tasks.protocol import Task, TaskRun
from pixelpilot.runs import load_state


def table2(episodes: list[dict], block: int) -> list[dict]:
    """Paper Table 2: mean training reward of each block of ``block`` episodes (episode index of the
    block's last episode, as the paper lists 99, 199, ...)."""
    r = np.array([e["return"] for e in episodes], dtype=np.float64)
    rows = []
    for end in range(block, len(r) + 1, block):
        rows.append({"episode": end - 1, "reward": float(r[end - block:end].mean()),
                     "step": int(episodes[end - 1]["step"])})
    return rows


def steps_to_target(evals: list[dict], target: float) -> int | None:
    """Real env steps at the first periodic evaluation whose success rate reaches ``target``."""
    for row in evals:
        if row.get("success_rate") is not None and row["success_rate"] >= target:
            return int(row["step"])
    return None


def check(run: TaskRun) -> None:
    if run.settings.dream_enabled:
        dream_config(run.settings, run.source)  # its one-line errors before any work


def prepare(run: TaskRun, dream: bool | None = None) -> None:
    """The sleep phase of a dream run (the wake/sleep schedule hooks into training)."""
    if run.settings.dream_enabled if dream is None else dream:
        device = run.train_cfg.train.device if run.train_cfg.train.device != "auto" else "cpu"
        run.sleep = DreamSchedule(run.train_cfg, dream_config(run.settings, run.source), run.run_dir,
                                  device=device, say=run.say)


def counters_of(run_dir: Path) -> dict:
    """The run's counters, with the dream schedule's step and phase counts where it has them."""
    state = load_state(run_dir)
    sleep = state.get("sleep") or {}
    return {**state["counters"], "dream_env_steps": int(sleep.get("dream_steps", 0)),
            "sleep_phases": int(sleep.get("phases", 0))}


def summarize(run_dir: Path, task: NavigationTaskConfig, m: dict, sleep, dream: bool) -> dict:
    """The test layouts' figures, the run's counters, Table 2 and the goal."""
    counters = counters_of(run_dir)
    evals = read_progress(run_dir / "evaluations.jsonl")
    success = m.get("success_rate", 0.0)
    metrics = {
        "success_rate": success, "collision_rate": m.get("collision_rate", 0.0),
        "timeout_rate": 1.0 - success - m.get("collision_rate", 0.0),
        "mean_reward": m["mean_return"], "reward_ci95": m["return_ci95"], "mean_steps": m["mean_length"],
        "real_env_steps": int(counters["env_steps"]), "train_wall_clock_s": float(counters["wall_clock_s"]),
        "eval_episodes": m["episodes"], "eval_layouts": "test", "checkpoint": m["checkpoint"],
        "checkpoint_step": m["checkpoint_step"], "action_distribution": m["action_distribution"],
        "steps_to_target": steps_to_target(evals, task.compare_target), "target": task.compare_target,
        "table2": table2(read_progress(run_dir / "episodes.jsonl"), task.table2_block),
        "goals": {"success_rate": {"value": success, "target": f">= {task.success_target}",
                                   "met": success >= task.success_target}},
    }
    if dream:
        metrics["dream_env_steps"] = int(counters["dream_env_steps"])
        metrics["sleep_phases"] = int(counters["sleep_phases"])
        vf = sleep.valid_fraction if sleep is not None else None
        metrics["dream_valid_fraction"] = float(vf) if vf is not None else 0.0
        metrics["dream_parse_counts"] = dict(sleep.counts) if sleep is not None else {}
    return metrics


def on_test_layouts(policy: Policy, task: NavigationTaskConfig, checkpoint: str) -> dict:
    """The policy on the held-out test layouts (never trained on, never used to pick a checkpoint)."""
    m = run_episodes(policy, test_config(policy.config), task.eval_episodes, task.eval_seed)
    return {**m, "checkpoint": checkpoint, "checkpoint_step": policy.step}


def evaluate_trained(policy: Policy, cfg: RunConfig, task: NavigationTaskConfig, run: TaskRun) -> dict:
    m = on_test_layouts(policy, task, run.checkpoint)
    metrics = summarize(run.run_dir, task, m, run.sleep, task.dream_enabled)
    metrics["guide"], metrics["notes"] = guide_summary(cfg), guide_note(cfg)
    metrics["wall_clock_s"] = round(perf_counter() - run.started, 2)
    return metrics


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    write_report(out, run.run_dir, metrics, run.settings)
    run.say(f"test layouts: success {metrics['success_rate']:.3f}, collisions {metrics['collision_rate']:.3f}, "
            f"mean reward {metrics['mean_reward']:.1f}; report: {out / 'report.md'}")


TASK = Task(name="navigation", config="navigation.yaml", settings=NavigationTaskConfig, env_id=ENV_ID,
            check=check, prepare=prepare, training_config=lambda cfg, task: cfg, evaluate=evaluate_trained,
            report=write_task_report, metric="success_rate", flags={"dream": "task.dream_enabled=true"})

__all__ = ["TASK", "NavigationTaskConfig", "steps_to_target", "summarize", "table2"]
