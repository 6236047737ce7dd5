"""``pixelpilot run driving``: paper 004 (Aikins, Jagtap and Gao) end to end in the MuJoCo road world.

1. Train the two-branch DQN (one CNN tower per sensor key, ``network.encoders`` may give each its
   own) on ``pixelpilot/Driving-v0`` with the core learner, into ``OUT/run/`` (a rerun on the same
   ``--out`` resumes it, or finds it finished). The run is trained without the ``task:`` section,
   so evaluation and attack settings can change without making it a different run.
2. Evaluate the run's best checkpoint (the periodic evaluation on ``env.eval_kwargs`` roads picks
   it), the scripted lane keeper and a random policy on the same episode seeds of another pool of
   held-out roads (``task.eval_road_seed_offset``): ``OUT/metrics.json`` (per policy the mean return,
   ``mean_speed_kmh``, ``collision_rate``, ``off_road_rate``, ``route_completion`` and the share of
   routes finished, with 95 % CIs over episodes; the issue's goals) and ``OUT/report.md`` (training
   curve, a semantic + LiDAR frame strip, top-down paths, the baselines table).
3. With ``task.attacks`` (default on), the attack study in ``OUT/attack/`` (see
   :mod:`pixelpilot.tasks.driving.attacks`): paper 004's grid over ``task.attack_seed_sets`` seed
   sets through ``run_attack_grid``, Figs. 3-5, action histograms and the paper's two findings.

Choices where the paper is silent are in the configs (``configs/driving.yaml``), the world's
docstrings (:mod:`pixelpilot.worlds.driving.env`) and :mod:`pixelpilot.tasks.driving.attacks`.
The ``task:`` section is validated by :class:`DrivingTaskConfig`.
"""

from __future__ import annotations

import time
from pathlib import Path

from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.reporting.logger import read_progress
from pixelpilot.tasks.common import (check_envs, guide_note, guide_summary, resumable, say_fn, task_run_dir,
                                     train_config)
from pixelpilot.tasks.driving.attacks import run_attack_study
from pixelpilot.tasks.driving.config import (
    DrivingTaskConfig,
    heldout_config,
    load_task_config,
    training_config,
)
from pixelpilot.tasks.driving.evaluate import AEB_POLICY, evaluate_policies
from pixelpilot.tasks.driving.report import write_report
from pixelpilot.tasks.registry import TaskOptions
from pixelpilot.runs import load_state

ATTACK_SUBDIR = "attack"


def goals(results: dict, task: DrivingTaskConfig) -> dict:
    """Issue 13's goals for the DQN alone and, where evaluated, for the DQN with the car's AEB
    (``route_completion_with_aeb``, ``collision_rate_with_aeb``)."""
    out = {}
    for name, suffix in (("dqn", ""), (AEB_POLICY, "_with_aeb")):
        if name not in results:
            continue
        rc, col = results[name]["route_completion"], results[name]["collision_rate"]
        out[f"route_completion{suffix}"] = {"value": rc, "target": f">= {task.route_completion_target}",
                                            "met": bool(rc >= task.route_completion_target)}
        out[f"collision_rate{suffix}"] = {"value": col, "target": f"<= {task.collision_rate_target}",
                                          "met": bool(col <= task.collision_rate_target)}
    return out


def run(options: TaskOptions) -> dict:
    out = Path(options.out)
    cfg, task = load_task_config(options)   # a bad task: value stops here, before anything is written
    cfg = training_config(cfg)
    check_envs(cfg)
    heldout = heldout_config(cfg, task)
    check_envs(heldout)
    say = say_fn(options.quiet)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    run_dir = task_run_dir(out)
    train_config(cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet)
    counters = load_state(run_dir)["counters"]
    say(f"trained {counters['env_steps']:,} env steps in {counters['wall_clock_s']:.0f} s")

    checkpoint = "best" if (run_dir / "checkpoints" / "best").is_dir() else "latest"
    policy = load_policy(run_dir, checkpoint=checkpoint)
    results, traces = evaluate_policies(policy, heldout, task.eval_episodes, task.eval_seed, task.eval_num_envs,
                                        task.trajectory_episodes, task.strip_frames, aeb=task.aeb)
    episodes = read_progress(run_dir / "episodes.jsonl")
    metrics: dict = {
        # headline numbers first (the CLI prints the first scalars)
        "dqn_route_completion": results["dqn"]["route_completion"],
        "dqn_collision_rate": results["dqn"]["collision_rate"],
        "dqn_mean_return": results["dqn"]["mean_return"],
        **({"dqn_aeb_route_completion": results[AEB_POLICY]["route_completion"],
            "dqn_aeb_collision_rate": results[AEB_POLICY]["collision_rate"]} if AEB_POLICY in results else {}),
        "lane_keeper_route_completion": results["lane_keeper"]["route_completion"],
        "lane_keeper_collision_rate": results["lane_keeper"]["collision_rate"],
        "random_route_completion": results["random"]["route_completion"],
        "policies": results,
        "goals": goals(results, task),
        "eval": {"episodes": task.eval_episodes, "seed": task.eval_seed,
                 "road_seed_offset": task.eval_road_seed_offset, "num_roads": task.eval_num_roads},
        "train": {"env_steps": int(counters["env_steps"]), "episodes": len(episodes),
                  "wall_clock_s": float(counters["wall_clock_s"]), "checkpoint": checkpoint,
                  "checkpoint_step": int(policy.step), "guide": guide_summary(cfg)},
        "notes": guide_note(cfg),
    }
    for name in results:
        say(f"{name}: route completion {results[name]['route_completion']:.3f}, collisions "
            f"{results[name]['collision_rate']:.3f}, return {results[name]['mean_return']:.1f}")
    if task.attacks:
        study = run_attack_study(run_dir, out / ATTACK_SUBDIR, task, results["dqn"]["mean_length"], say)
        metrics["attack"] = {"report": f"{ATTACK_SUBDIR}/report.md", "seed_sets": len(study["seed_sets"]),
                             "episodes_per_set": task.attack_episodes,
                             "finding_a_agrees": study["finding_a"]["agrees"],
                             "finding_b_agrees": study["finding_b"]["agrees"],
                             "most_relied_on": study["finding_b"]["most_relied_on"]}
    metrics["wall_clock_s"] = round(time.perf_counter() - t0, 2)
    atomic_write_json(out / "metrics.json", metrics)
    write_report(out, run_dir, metrics, traces)
    say(f"report: {out / 'report.md'}" + (f", {out / ATTACK_SUBDIR / 'report.md'}" if task.attacks else ""))
    return metrics


__all__ = ["DrivingTaskConfig", "run"]
