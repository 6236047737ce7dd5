"""``pixelpilot run navigation [--dream]``: paper 001 end to end.

Train the paper's DQN on generated layouts (real only, or with wake/sleep dream phases), evaluate
it on held-out test layouts, and write ``metrics.json`` and ``report.md`` with the training curve,
success rate against real env steps, the paper's Table 2 (mean reward per block of episodes),
frames of the agent on a test layout, and, for dream runs, dream samples beside real frames.

``pixelpilot run navigation-compare`` trains both variants on several seeds at the same real-step
budget and compares them (success against real env steps with 95% confidence intervals, and the
real steps each needs to reach the target success rate).

The ``task:`` section is validated by :class:`NavigationTaskConfig`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pixelpilot.config import RunConfig, load_config
from pixelpilot.core.io import atomic_write_json
from pixelpilot.dreams.schedule import DreamSchedule
from pixelpilot.evaluation.evaluate import bootstrap_ci, load_policy, run_episodes
from pixelpilot.reporting.logger import read_progress
from pixelpilot.runs.folder import RUN_SUBDIR
from pixelpilot.tasks.common import check_envs, guide_note, guide_summary, resumable, say_fn, train_config
from pixelpilot.tasks.navigation.config import (
    NavigationTaskConfig,
    default_config_path,
    dream_config,
    load_task_config,
    test_config,
)
from pixelpilot.tasks.navigation.report import write_comparison, write_report
from pixelpilot.tasks.registry import TaskOptions, cli_overrides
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


THRESHOLDS = [0.5, 0.6, 0.7, 0.8, 0.9]


def steps_to_target(evals: list[dict], target: float) -> int | None:
    """Real env steps at the first periodic evaluation whose success rate reaches ``target``."""
    for row in evals:
        if row.get("success_rate") is not None and row["success_rate"] >= target:
            return int(row["step"])
    return None


def train_variant(cfg: RunConfig, task: NavigationTaskConfig, run_dir: Path, dream: bool, quiet: bool,
                  source: str, say=print):
    sleep = None
    if dream:
        sleep = DreamSchedule(cfg, dream_config(task, source), run_dir, device=cfg.train.device
                              if cfg.train.device != "auto" else "cpu", say=say)
    return train_config(cfg, run_dir, resume=resumable(run_dir), quiet=quiet, sleep=sleep), sleep


def counters_of(run_dir: Path) -> dict:
    """The run's counters, with the dream schedule's step and phase counts where it has them."""
    state = load_state(run_dir)
    sleep = state.get("sleep") or {}
    return {**state["counters"], "dream_env_steps": int(sleep.get("dream_steps", 0)),
            "sleep_phases": int(sleep.get("phases", 0))}


def evaluate_test(run_dir: Path, task: NavigationTaskConfig) -> dict:
    best = (run_dir / "checkpoints" / "best").is_dir()
    policy = load_policy(run_dir, checkpoint="best" if best else "latest")
    m = run_episodes(policy, test_config(policy.config), task.eval_episodes, task.eval_seed)
    m["checkpoint"] = "best" if best else "latest"
    m["checkpoint_step"] = policy.step
    return m


def run(options: TaskOptions) -> dict:
    out = Path(options.out)
    cfg, task = load_task_config(options)
    source = str(options.config or default_config_path())
    if task.dream_enabled:
        dream_config(task, source)  # validate before any work
    check_envs(cfg)
    out.mkdir(parents=True, exist_ok=True)
    say = say_fn(options.quiet)
    run_dir = out / RUN_SUBDIR
    t0 = time.perf_counter()
    result, sleep = train_variant(cfg, task, run_dir, task.dream_enabled, options.quiet, source, say)
    counters = counters_of(run_dir)
    say(f"trained {counters['env_steps']:,} real env steps"
        + (f" + {counters.get('dream_env_steps', 0):,} dream steps" if task.dream_enabled else "")
        + f" in {counters['wall_clock_s']:.1f} s")
    m = evaluate_test(run_dir, task)
    metrics = summarize(run_dir, task, m, counters, sleep)
    metrics["guide"], metrics["notes"] = guide_summary(cfg), guide_note(cfg)
    metrics["wall_clock_s"] = round(time.perf_counter() - t0, 2)
    atomic_write_json(out / "metrics.json", metrics)
    write_report(out, run_dir, metrics, task)
    say(f"test layouts: success {metrics['success_rate']:.3f}, collisions {metrics['collision_rate']:.3f}, "
        f"mean reward {metrics['mean_reward']:.1f}; report: {out / 'report.md'}")
    return metrics


def summarize(run_dir: Path, task: NavigationTaskConfig, m: dict, counters: dict, sleep,
              dream: bool | None = None) -> dict:
    evals = read_progress(run_dir / "evaluations.jsonl")
    episodes = read_progress(run_dir / "episodes.jsonl")
    metrics = {
        "success_rate": m.get("success_rate", 0.0), "collision_rate": m.get("collision_rate", 0.0),
        "timeout_rate": 1.0 - m.get("success_rate", 0.0) - m.get("collision_rate", 0.0),
        "mean_reward": m["mean_return"], "reward_ci95": m["return_ci95"], "mean_steps": m["mean_length"],
        "real_env_steps": int(counters["env_steps"]), "train_wall_clock_s": float(counters["wall_clock_s"]),
        "eval_episodes": m["episodes"], "eval_layouts": "test", "checkpoint": m["checkpoint"],
        "checkpoint_step": m["checkpoint_step"], "action_distribution": m["action_distribution"],
        "steps_to_target": steps_to_target(evals, task.compare_target), "target": task.compare_target,
        "table2": table2(episodes, task.table2_block),
        "goals": {"success_rate": {"value": m.get("success_rate", 0.0), "target": f">= {task.success_target}",
                                   "met": m.get("success_rate", 0.0) >= task.success_target}},
    }
    if task.dream_enabled if dream is None else dream:
        metrics["dream_env_steps"] = int(counters.get("dream_env_steps", 0))
        metrics["sleep_phases"] = int(counters.get("sleep_phases", 0))
        vf = sleep.valid_fraction if sleep is not None else None
        metrics["dream_valid_fraction"] = float(vf) if vf is not None else 0.0
        metrics["dream_parse_counts"] = dict(sleep.counts) if sleep is not None else {}
    return metrics


# ---------------------------------------------------------------------------------------------
# real-only vs dream-augmented, several seeds, the same real-step budget


def run_compare(options: TaskOptions) -> dict:
    out = Path(options.out)
    cfg0, task = load_task_config(TaskOptions(out=out, config=options.config, overrides=options.overrides,
                                              device=options.device, quiet=options.quiet))
    source = str(options.config or default_config_path())
    dream_config(task, source)
    check_envs(cfg0)
    out.mkdir(parents=True, exist_ok=True)
    say = say_fn(options.quiet)
    seeds = [options.seed] if options.seed is not None else task.compare_seeds
    variants: dict = {"real": [], "dream": []}
    # the comparison's own settings do not belong to the runs' configs (a rerun resumes them)
    run_overrides = [o for o in options.overrides if not o.split("=", 1)[0].strip().startswith("task.compare_")]
    for seed in seeds:
        for name in ("real", "dream"):
            cfg = load_config(options.config or default_config_path(),
                              cli_overrides(run_overrides, seed, options.device))
            run_dir = out / f"{name}-seed{seed}"
            say(f"[{name} seed {seed}] training")
            t0 = time.perf_counter()
            _, sleep = train_variant(cfg, task, run_dir, name == "dream", options.quiet, source, say)
            m = evaluate_test(run_dir, task)
            counters = counters_of(run_dir)
            row = summarize(run_dir, task, m, counters, sleep, dream=name == "dream")
            row["guide"] = guide_summary(cfg)
            row.update(seed=seed, wall_clock_s=round(time.perf_counter() - t0, 2),
                       evals=[{k: r.get(k) for k in ("step", "success_rate", "mean_return", "dream_env_steps")}
                              for r in read_progress(run_dir / "evaluations.jsonl")])
            row.pop("table2", None)
            variants[name].append(row)
            say(f"[{name} seed {seed}] success {row['success_rate']:.3f}, steps to {task.compare_target:.2f}: "
                f"{row['steps_to_target']}")
    summary: dict = {"seeds": seeds, "target": task.compare_target, "thresholds": THRESHOLDS}
    for name, rows in variants.items():
        sr = np.array([r["success_rate"] for r in rows])
        reached = [r["steps_to_target"] for r in rows]
        summary[name] = {
            # real steps each seed needed to reach each validation success level (None: never)
            "steps_to_threshold": {str(t): [steps_to_target(r["evals"], t) for r in rows] for t in THRESHOLDS},
            "success_rate_mean": float(sr.mean()), "success_rate_ci95": list(bootstrap_ci(sr)),
            "steps_to_target": reached,
            "steps_to_target_mean": (float(np.mean(reached)) if all(x is not None for x in reached) else None),
            "real_env_steps": int(np.mean([r["real_env_steps"] for r in rows])),
            "dream_env_steps": int(np.mean([r.get("dream_env_steps", 0) for r in rows])),
            "wall_clock_s_mean": float(np.mean([r["train_wall_clock_s"] for r in rows])),  # training, all sessions
        }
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
    atomic_write_json(out / "comparison.json", summary)
    write_comparison(out, summary)
    return {k: v for k, v in summary.items() if k != "runs"}


__all__ = ["NavigationTaskConfig", "run", "run_compare", "steps_to_target", "table2"]
