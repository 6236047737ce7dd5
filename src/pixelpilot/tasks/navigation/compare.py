"""Paper 001's question: does training with dream worlds need fewer real env steps? Both, several seeds.

``pixelpilot run navigation-compare`` trains the real-only and the dream-augmented variant of the
navigation task on each of ``task.compare_seeds`` at the same real-step budget (``OUT/real-seedN/``,
``OUT/dream-seedN/``), evaluates each on the test layouts, and compares them: success against real env
steps with 95% confidence intervals, and the real steps each needs to reach the target success rate
(``OUT/comparison.json``, ``OUT/comparison.md``). A sweep of this task trains the navigation config.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from pixelpilot.config import load_config
from pixelpilot.core.io import atomic_write_json
from pixelpilot.dreams.schedule import DreamSchedule
from pixelpilot.evaluation.evaluate import bootstrap_ci
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.reporting.logger import read_progress
from pixelpilot.tasks.common import guide_summary, resumable, train_config
from pixelpilot.tasks.navigation import TASK as NAVIGATION
from pixelpilot.tasks.navigation import on_test_layouts, steps_to_target, summarize
from pixelpilot.tasks.navigation.config import dream_config
from pixelpilot.tasks.navigation.report import write_comparison
from pixelpilot.tasks.protocol import TaskRun
from pixelpilot.tasks.registry import cli_overrides

THRESHOLDS = [0.5, 0.6, 0.7, 0.8, 0.9]


def one_variant(run: TaskRun, seed: int, name: str) -> dict:
    """Train (or resume) and evaluate one variant on one seed: its summary row."""
    options = run.options
    # the comparison's own settings do not belong to the runs' configs (a rerun resumes them)
    overrides = [o for o in options.overrides if not o.split("=", 1)[0].strip().startswith("task.compare_")]
    cfg = load_config(run.source, cli_overrides(overrides, seed, options.device))
    run_dir = run.out / f"{name}-seed{seed}"
    run.say(f"[{name} seed {seed}] training")
    t0 = time.perf_counter()
    sleep = None
    if name == "dream":
        device = cfg.train.device if cfg.train.device != "auto" else "cpu"
        sleep = DreamSchedule(cfg, dream_config(run.settings, run.source), run_dir, device=device, say=run.say)
    train_config(cfg, run_dir, resume=resumable(run_dir), quiet=run.quiet, sleep=sleep)
    best = (run_dir / "checkpoints" / "best").is_dir()
    checkpoint = "best" if best else "latest"
    m = on_test_layouts(load_policy(run_dir, checkpoint=checkpoint), run.settings, checkpoint)
    row = summarize(run_dir, run.settings, m, sleep, dream=name == "dream")
    row["guide"] = guide_summary(cfg)
    row.update(seed=seed, wall_clock_s=round(time.perf_counter() - t0, 2),
               evals=[{k: r.get(k) for k in ("step", "success_rate", "mean_return", "dream_env_steps")}
                      for r in read_progress(run_dir / "evaluations.jsonl")])
    row.pop("table2", None)
    run.say(f"[{name} seed {seed}] success {row['success_rate']:.3f}, steps to {run.settings.compare_target:.2f}: "
            f"{row['steps_to_target']}")
    return row


def variant_summary(rows: list[dict]) -> dict:
    sr = np.array([r["success_rate"] for r in rows])
    reached = [r["steps_to_target"] for r in rows]
    return {
        # real steps each seed needed to reach each validation success level (None: never)
        "steps_to_threshold": {str(t): [steps_to_target(r["evals"], t) for r in rows] for t in THRESHOLDS},
        "success_rate_mean": float(sr.mean()), "success_rate_ci95": list(bootstrap_ci(sr)),
        "steps_to_target": reached,
        "steps_to_target_mean": (float(np.mean(reached)) if all(x is not None for x in reached) else None),
        "real_env_steps": int(np.mean([r["real_env_steps"] for r in rows])),
        "dream_env_steps": int(np.mean([r.get("dream_env_steps", 0) for r in rows])),
        "wall_clock_s_mean": float(np.mean([r["train_wall_clock_s"] for r in rows])),  # training, all sessions
    }


def compare(run: TaskRun) -> dict:
    dream_config(run.settings, run.source)  # its one-line errors before any work
    run.out.mkdir(parents=True, exist_ok=True)
    seeds = [run.options.seed] if run.options.seed is not None else run.settings.compare_seeds
    variants = {name: [one_variant(run, seed, name) for seed in seeds] for name in ("real", "dream")}
    summary: dict = {"seeds": seeds, "target": run.settings.compare_target, "thresholds": THRESHOLDS}
    summary.update({name: variant_summary(rows) for name, rows in variants.items()})
    real_t, dream_t = summary["real"]["steps_to_target_mean"], summary["dream"]["steps_to_target_mean"]
    summary["real_steps_ratio"] = (dream_t / real_t) if real_t and dream_t else None
    # the same ratio at every level both variants reached on all seeds
    summary["real_steps_ratio_by_threshold"] = {}
    for t in THRESHOLDS:
        a, b = summary["real"]["steps_to_threshold"][str(t)], summary["dream"]["steps_to_threshold"][str(t)]
        if a and b and all(x is not None for x in a + b):
            summary["real_steps_ratio_by_threshold"][str(t)] = float(np.mean(b) / np.mean(a))
    summary["goal"] = {"target": "dream reaches the target with <= 0.5x the real steps of real-only",
                       "met": bool(summary["real_steps_ratio"] is not None and summary["real_steps_ratio"] <= 0.5)}
    summary["runs"] = variants
    atomic_write_json(run.out / "comparison.json", summary)
    write_comparison(run.out, summary)
    return {k: v for k, v in summary.items() if k != "runs"}


# the navigation task's protocol (a sweep of this task trains and scores it), run as a comparison
TASK = replace(NAVIGATION, name="navigation-compare", flags={}, study=compare)

__all__ = ["TASK", "THRESHOLDS", "compare"]
