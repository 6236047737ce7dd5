"""Paper 000: a DQN dims two lamps so that a camera's images of parked vehicles stay in the quality zone.

``pixelpilot run illumination`` renders the studio data set (or reuses the cache, or loads the user's
captures), calibrates the quality shift c on the training vehicles' training images, trains the DQN
with the core learner, evaluates it and the baselines with the paper's section IV protocol, and
writes ``metrics.json`` and the report.

The ``task:`` section is validated by :class:`IlluminationTaskConfig`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.evaluation.policy import Policy
from pixelpilot.tasks.illumination.config import ENV_ID, IlluminationTaskConfig
from pixelpilot.tasks.illumination.data import prepare_run, protocol_envs, training_data
from pixelpilot.tasks.illumination.protocol import Trace, run_protocol, trace_metrics
from pixelpilot.tasks.illumination.report import write_report
from pixelpilot.tasks.protocol import Task, TaskRun
from pixelpilot.worlds.illumination.baselines import (feedback_policy, no_action_policy, oracle_policy,
                                                    random_policy, tune_feedback)
from pixelpilot.worlds.illumination.quality import image_stats


def training_config(cfg: RunConfig, task: IlluminationTaskConfig) -> RunConfig:
    """What the DQN trains: the data rendered (or cached) and c calibrated into the env kwargs."""
    return prepare_run(cfg, task, say=lambda *a: None, quiet=True)[0]


def prepare(run: TaskRun) -> None:
    kw = run.train_cfg.env.kwargs
    run.say(f"dataset: {len(kw['manifests'])} manifests; quality shift c = {kw['quality']['c']:.4f}; "
            f"training reward: q >= {kw.get('reward_margin', 0.0):.4f}")


def _group_metrics(traces: list[Trace]) -> tuple[dict, dict]:
    return trace_metrics(traces).as_dict(), {tr.vehicle: trace_metrics([tr]).as_dict() for tr in traces}


def _evaluate_all(task, manifests, quality, train_data, policy, say, record=None) -> tuple[dict, dict, dict]:
    """The DQN and the baselines on the same sequences (paper section IV): metrics and traces.
    ``record``: a video recorder for the DQN's run (:func:`run_protocol`); it only watches."""
    T = task.eval_iterations
    groups = {"test": (task.train_vehicles, "test"), "unseen": (task.unseen_vehicles, "all")}
    envs = {g: protocol_envs(task, manifests, quality, vs, split, T) for g, (vs, split) in groups.items() if vs}
    # feedback controller tuned on the training vehicles' training images; each candidate is scored on
    # two sequences other than the evaluation's, so the choice does not hinge on where one sequence's
    # abrupt jumps land
    tune_envs = protocol_envs(task, manifests, quality, task.train_vehicles, "train", task.feedback_tune_iterations)
    _, _, mean_l = image_stats(train_data.images, quality.threshold)
    setpoint, deadband, tune_frac = tune_feedback(
        lambda p: float(np.mean([trace_metrics(run_protocol(tune_envs, p, seed=task.eval_seed + k)).in_zone_fraction
                                 for k in (1, 2)])),
        mean_l[train_data.in_zone])
    say(f"feedback controller: setpoint L* {setpoint}, deadband {deadband} (in zone {tune_frac:.3f} on training images)")
    policies = {"dqn": lambda: (lambda obs, info: policy.act(obs)), "random": lambda: random_policy(task.eval_seed),
                "no_action": lambda: no_action_policy(), "feedback": lambda: feedback_policy(setpoint, deadband),
                "oracle": lambda: oracle_policy([e.data for es in envs.values() for e in es], task.step_size)}
    traces: dict[str, dict[str, list[Trace]]] = {}
    metrics: dict = {"baselines": {}}
    # All groups' envs step in one lockstep run (one network forward per step for all vehicles).
    all_envs = [e for es in envs.values() for e in es]
    bounds, start = {}, 0
    for g, es in envs.items():
        bounds[g] = (start, start + len(es))
        start += len(es)
    for name, make in policies.items():
        all_traces = run_protocol(all_envs, make(), seed=task.eval_seed, record=record if name == "dqn" else None)
        traces[name] = {}
        entry: dict = {"per_vehicle": {}}
        for g, (a, b) in bounds.items():
            traces[name][g] = all_traces[a:b]
            entry[g], per = _group_metrics(all_traces[a:b])
            entry["per_vehicle"].update(per)
        if name == "dqn":
            metrics.update(entry["test"])
            metrics["test"] = entry["test"]
            if "unseen" in entry:
                metrics["unseen"] = entry["unseen"]
            metrics["per_vehicle"] = entry["per_vehicle"]
        else:
            metrics["baselines"][name] = entry
    feedback = {"setpoint": setpoint, "deadband": deadband, "tune_in_zone_fraction": tune_frac}
    return metrics, traces, feedback


def _goals(test: dict, unseen: dict, train_s: float) -> dict:
    return {
        "in_zone_fraction_test": {"value": test["in_zone_fraction"], "target": ">= 0.95",
                                  "met": test["in_zone_fraction"] >= 0.95},
        "in_zone_fraction_unseen": {"value": unseen.get("in_zone_fraction"), "target": ">= 0.90",
                                    "met": bool(unseen) and unseen["in_zone_fraction"] >= 0.90},
        "recovery_ratio_test": {"value": test["recovery_ratio"], "target": "<= 1.2",
                                "met": test["recovery_ratio"] is not None and test["recovery_ratio"] <= 1.2},
        "training_wall_clock_s": {"value": train_s, "target": "<= 600", "met": train_s <= 600},
    }


def _checkpoint_note(best: bool, step: int) -> str:
    if best:
        return (f"evaluated: the best periodic checkpoint (step {step:,}), picked on the training vehicles' training "
                "images played as the protocol plays them (the test images are first seen here)")
    return f"evaluated: the last checkpoint (step {step:,})"


def _notes(task, quality, feedback: dict, unseen: dict) -> list[str]:
    q = quality
    return [f"feedback controller tuned on training images: setpoint mean L* = {feedback['setpoint']}, "
            f"deadband = {feedback['deadband']}",
            f"recovery ratio on unseen vehicles: {unseen.get('recovery_ratio')}",
            f"quality metric: q = {q.w1} E/{q.entropy_scale:g} + {q.w2} w(level) L + c; w = N({q.mu}, {q.sigma}) "
            f"scaled to {'peak 1' if q.weight_norm == 'peak' else 'the raw pdf'}; level = {q.combined_level} of the "
            f"two lamps; L = share of pixels with L* >= {q.threshold:g} (0-255); c calibrated so that each training "
            f"vehicle has >= {q.zone_fraction:.0%} of its training images in the zone",
            f"abrupt changes jump to the top or bottom {task.abrupt_band:.0%} of the sorted settings; "
            f"training reward action cost {task.action_cost}",
            "recovery_steps_optimal_mean: fewest moves to a setting with an in-zone capture (a lower bound); "
            "reversals: an increase right after a decrease or vice versa, chosen on an in-zone image"]


def evaluate_trained(policy: Policy, cfg: RunConfig, task: IlluminationTaskConfig, run: TaskRun) -> dict:
    manifests, quality, train_data = training_data(cfg, task)
    train_s = float(run.counters["wall_clock_s"])
    t_eval = time.perf_counter()
    run.say(f"evaluating the {run.checkpoint} checkpoint (step {policy.step:,})")
    # the report's videos: the DQN's first sequences (the test vehicles'), recorded as the protocol plays them
    record = run.videos.recorder if run.videos is not None else None
    metrics, traces, feedback = _evaluate_all(task, manifests, quality, train_data, policy, run.say, record)
    test, unseen = metrics["test"], metrics.get("unseen", {})
    metrics.update({
        "goals": _goals(test, unseen, train_s),
        "train_vehicles": list(task.train_vehicles), "unseen_vehicles": list(task.unseen_vehicles),
        "iterations": task.eval_iterations, "abrupt_interval": task.eval_abrupt_interval, "step_size": task.step_size,
        "quality": {"c": quality.c, "w1": quality.w1, "w2": quality.w2, "zone_fraction": quality.zone_fraction,
                    "train_images_in_zone": float(train_data.in_zone.mean())},
        "feedback": feedback,
        "training": {"wall_clock_s": train_s, "env_steps": int(run.counters["env_steps"])},
        "checkpoint": run.checkpoint, "checkpoint_step": int(policy.step),
        "dataset": {"manifests": manifests, "resolution": task.resolution,
                    "settings": int(train_data.shape[1]), "captures": task.captures},
        "eval_s": time.perf_counter() - t_eval,
    })
    notes = [_checkpoint_note(run.checkpoint == "best", policy.step), *_notes(task, quality, feedback, unseen)]
    run.state.update(train_data=train_data, traces=traces["dqn"], notes=notes)
    return metrics


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    traces = run.state["traces"]
    write_report(out, metrics, run.state["train_data"], traces["test"], traces.get("unseen", []),
                 run.run_dir / "progress.jsonl", run.state["notes"])
    test, unseen = metrics["test"], metrics.get("unseen", {})
    run.say(f"in zone: test {test['in_zone_fraction']:.3f}, unseen {unseen.get('in_zone_fraction')}; "
            f"recovery ratio {test['recovery_ratio']}; report: {out / 'report.md'}")


TASK = Task(name="illumination", config="illumination.yaml", settings=IlluminationTaskConfig, env_id=ENV_ID,
            training_config=training_config, prepare=prepare, evaluate=evaluate_trained, report=write_task_report,
            checkpoint=lambda task: task.checkpoint, metric="in_zone_fraction")

__all__ = ["TASK", "IlluminationTaskConfig", "training_config"]
