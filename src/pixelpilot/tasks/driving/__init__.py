"""Paper 004: a two-branch DQN drives on camera and LiDAR, then is attacked (MuJoCo road world).

``pixelpilot run driving`` reproduces Aikins, Jagtap and Gao end to end:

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

from pathlib import Path
from time import perf_counter

from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.evaluation.policy import Policy
from pixelpilot.reporting.logger import read_progress
from pixelpilot.tasks.common import check_envs, guide_note, guide_summary
from pixelpilot.tasks.driving.attacks import run_attack_study
from pixelpilot.tasks.driving.config import ENV_ID, MAX_SEED, DrivingTaskConfig, heldout_config
from pixelpilot.tasks.driving.evaluate import AEB_POLICY, evaluate_policies, policy_names
from pixelpilot.tasks.driving.report import write_report
from pixelpilot.tasks.protocol import Task, TaskRun, without_task_section

ATTACK_SUBDIR = "attack"


def check(run: TaskRun) -> None:
    task = run.settings
    if task.eval_seed + task.eval_episodes > MAX_SEED:
        raise PixelpilotError(f"task.eval_seed={task.eval_seed}: the episode seeds run past {MAX_SEED}; "
                              "pass a smaller seed")
    last = task.attack_seed + (task.attack_seed_sets - 1) * task.attack_seed_stride + task.attack_episodes
    if last > MAX_SEED:
        raise PixelpilotError(f"task.attack_seed={task.attack_seed}: the attack seed sets run past {MAX_SEED}; "
                              "pass a smaller attack_seed or attack_seed_stride")
    check_envs(heldout_config(run.cfg, task))


def _goal(value: float, target: float, at_least: bool) -> dict:
    return {"value": value, "target": f"{'>=' if at_least else '<='} {target}",
            "met": bool(value >= target if at_least else value <= target)}


def goals(results: dict, task: DrivingTaskConfig) -> dict:
    """Issue 43's goals: for the DQN alone route completion and collisions; where evaluated, for the same
    DQN with the car's AEB its route completion, collisions (``aeb_collision_rate_target``) and the share
    of steps the AEB braked in (``aeb_step_share_with_aeb``)."""
    out = {}
    for name, suffix, col_target in (("dqn", "", task.collision_rate_target),
                                     (AEB_POLICY, "_with_aeb", task.aeb_collision_rate_target)):
        if name not in results:
            continue
        m = results[name]
        out[f"route_completion{suffix}"] = _goal(m["route_completion"], task.route_completion_target, True)
        out[f"collision_rate{suffix}"] = _goal(m["collision_rate"], col_target, False)
    if AEB_POLICY in results:
        out["aeb_step_share_with_aeb"] = _goal(results[AEB_POLICY]["aeb_step_share"], task.aeb_step_share_target, False)
    return out


def evaluate_trained(policy: Policy, cfg: RunConfig, task: DrivingTaskConfig, run: TaskRun) -> dict:
    """The DQN, the lane keeper and a random policy on held-out roads; then the attack study."""
    results, run.state["traces"] = evaluate_policies(policy, heldout_config(cfg, task), task.eval_episodes,
                                                     task.eval_seed, task.eval_num_envs, task.trajectory_episodes,
                                                     task.strip_frames, policy_names(aeb=task.aeb))
    counters = run.counters
    metrics: dict = {
        # headline numbers first (the CLI prints the first scalars)
        "dqn_route_completion": results["dqn"]["route_completion"],
        "dqn_collision_rate": results["dqn"]["collision_rate"],
        "dqn_mean_return": results["dqn"]["mean_return"],
        **({"dqn_aeb_route_completion": results[AEB_POLICY]["route_completion"],
            "dqn_aeb_collision_rate": results[AEB_POLICY]["collision_rate"],
            "dqn_aeb_step_share": results[AEB_POLICY]["aeb_step_share"]} if AEB_POLICY in results else {}),
        "lane_keeper_route_completion": results["lane_keeper"]["route_completion"],
        "lane_keeper_collision_rate": results["lane_keeper"]["collision_rate"],
        "random_route_completion": results["random"]["route_completion"],
        "policies": results,
        "goals": goals(results, task),
        "eval": {"episodes": task.eval_episodes, "seed": task.eval_seed,
                 "road_seed_offset": task.eval_road_seed_offset, "num_roads": task.eval_num_roads},
        "train": {"env_steps": int(counters["env_steps"]), "episodes": len(read_progress(run.run_dir / "episodes.jsonl")),
                  "wall_clock_s": float(counters["wall_clock_s"]), "checkpoint": run.checkpoint,
                  "checkpoint_step": int(policy.step), "guide": guide_summary(cfg)},
        "notes": guide_note(cfg),
    }
    for name in results:
        run.say(f"{name}: route completion {results[name]['route_completion']:.3f}, collisions "
                f"{results[name]['collision_rate']:.3f}, return {results[name]['mean_return']:.1f}")
    if task.attacks:
        study = run_attack_study(run.run_dir, run.out / ATTACK_SUBDIR, task, results["dqn"]["mean_length"], run.say)
        metrics["attack"] = {"report": f"{ATTACK_SUBDIR}/report.md", "seed_sets": len(study["seed_sets"]),
                             "episodes_per_set": task.attack_episodes,
                             "finding_a_agrees": study["finding_a"]["agrees"],
                             "finding_b_agrees": study["finding_b"]["agrees"],
                             "most_relied_on": study["finding_b"]["most_relied_on"]}
    metrics["wall_clock_s"] = round(perf_counter() - run.started, 2)
    return metrics


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    write_report(out, run.run_dir, metrics, run.state["traces"])
    run.say(f"report: {out / 'report.md'}" + (f", {out / ATTACK_SUBDIR / 'report.md'}" if "attack" in metrics else ""))


TASK = Task(name="driving", config="driving.yaml", settings=DrivingTaskConfig, env_id=ENV_ID, check=check,
            training_config=without_task_section, evaluate=evaluate_trained, report=write_task_report,
            metric="dqn_route_completion")

__all__ = ["TASK", "DrivingTaskConfig", "goals"]
