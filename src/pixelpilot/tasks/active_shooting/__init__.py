"""Paper 002: a drone flies to a frontal, well-framed shot of a person's face from its camera's pixels.

``pixelpilot run active-shooting`` (issue 12) trains the paper's DQN (dueling Nature CNN with
prioritized replay, the core learner) on the ten training people of ``pixelpilot/ActiveShooting-v0``, keeps the run in ``OUT/run/``, then plays the
trained agent, the stay baseline (paper Table 2) and the scripted geometric controller (an upper
bound that reads the face pose) on the same seeded episodes of the train and the test people, and
writes ``OUT/metrics.json`` (per policy and split: distance and angle errors, reward, success rate,
steps; the goals with met / not met) and ``OUT/report.md`` (Table 2 beside the paper's, training
curve, first/last frames per test person, paths seen from above).

A rerun on the same ``--out`` resumes an unfinished run, or finds it finished, and re-evaluates; the
``task:`` section (validated by :class:`ActiveShootingTaskConfig`) is not part of the run's config,
so ``--set task.eval_episodes=N`` re-evaluates the same run.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs import make_env
from pixelpilot.evaluation.policy import Policy
from pixelpilot.tasks.active_shooting.config import ENV_ID, ActiveShootingTaskConfig, split_env
from pixelpilot.tasks.active_shooting.episodes import POLICIES, TRUE_VIEW, evaluate_policies
from pixelpilot.tasks.active_shooting.face import FOLDER as FACE_FOLDER
from pixelpilot.tasks.active_shooting.face import BackgroundDetector, face_view_on
from pixelpilot.tasks.active_shooting.face import finished as face_detector_finished
from pixelpilot.tasks.active_shooting.face import prepare as prepare_face_detector
from pixelpilot.tasks.active_shooting.descriptions import face_view_note, notes
from pixelpilot.tasks.active_shooting.report import PAPER_TABLE2, write_report
from pixelpilot.tasks.common import guide_note, guide_summary
from pixelpilot.tasks.protocol import Task, TaskRun, without_task_section
from pixelpilot.runs import auto_threads


def check(run: TaskRun) -> None:
    # the task evaluates each split's people itself: training must see the training people only
    for section in ("kwargs", "eval_kwargs"):
        kw = getattr(run.cfg.env, section)
        if "people" in kw or kw.get("split", "train") != "train":
            raise PixelpilotError(f"{run.source}: env.{section} must use the train split (the task evaluates the "
                                  f"test people itself); remove env.{section}.people and set split: train")
    for split in run.settings.eval_splits:
        make_env(split_env(run.cfg.env, split), evaluation=True).close()


def prepare(run: TaskRun) -> None:
    """With the face view, the face detector trains in a second process while the DQN trains."""
    cfg, task = run.train_cfg, run.settings
    run.state["beside"] = None
    if (task.train and face_view_on(cfg) and task.face_detector.enabled and task.face_detector.background
            and not face_detector_finished(cfg, task.face_detector, run.out)):
        run.say(f"face detector: training in a second process beside the DQN, into {run.out / FACE_FOLDER}")
        beside = run.state["beside"] = BackgroundDetector(cfg, task.face_detector, run.out,
                                                          cfg.train.torch_threads or auto_threads())
        run.on_failure.append(beside.stop)      # its last checkpoint resumes with the run


def face_detector(cfg: RunConfig, task: ActiveShootingTaskConfig, run: TaskRun):
    """The trained face detector (waited for, or trained here) and its summary; (None, None) without one."""
    beside = run.state["beside"]
    if beside is not None:
        code = beside.wait()
        if code:
            run.say(f"face detector: its process ended with exit status {code}; training it here")
    if not (face_view_on(cfg) and task.face_detector.enabled):
        return None, None
    model, summary = prepare_face_detector(cfg, task.face_detector, run.out, run.quiet, run.say)
    summary["trained_beside_dqn"] = beside is not None and beside.process.exitcode == 0
    return model, summary


def goals(metrics: dict, task: ActiveShootingTaskConfig) -> dict:
    """The issue's goals on the test people (the same episodes for every policy)."""
    d = {p: metrics[p]["test"]["mean_distance_error"] for p in POLICIES}
    vs_stay = d["drl"] / d["stay"] if d["stay"] > 0 else None
    vs_scripted = d["drl"] / d["scripted"] if d["scripted"] > 0 else None
    return {
        "drl_vs_stay": {"what": "DRL distance error / stay's", "value": vs_stay,
                        "target": f"<= {task.stay_ratio_target}",
                        "met": vs_stay is not None and vs_stay <= task.stay_ratio_target},
        "drl_vs_scripted": {"what": "DRL distance error / scripted controller's", "value": vs_scripted,
                            "target": f"<= {task.scripted_ratio_target}",
                            "met": vs_scripted is not None and vs_scripted <= task.scripted_ratio_target},
    }


def evaluate_trained(policy: Policy, cfg: RunConfig, task: ActiveShootingTaskConfig, run: TaskRun) -> dict:
    torch.set_num_threads(cfg.train.torch_threads or auto_threads())  # as in training (also task.train=false)
    face_model, face_summary = face_detector(cfg, task, run)
    t_eval = time.perf_counter()
    workers = {"run_dir": run.run_dir, "checkpoint": run.checkpoint, "quiet": run.quiet,
               "face_dir": str(run.out / FACE_FOLDER) if face_model is not None else None,
               "threads": cfg.train.torch_threads or 1}
    metrics, run.state["recorders"] = evaluate_policies(cfg, task, policy, run.say, face_model=face_model,
                                                        workers=workers)
    eval_s = time.perf_counter() - t_eval
    env = make_env(split_env(cfg.env, "test"), evaluation=True)
    settings = run.state["settings"] = env.unwrapped.settings
    env.close()
    g = goals(metrics, task)
    counters = run.counters
    summary = {f"{p}_test_distance_error": metrics[p]["test"]["mean_distance_error"] for p in POLICIES}
    summary.update(drl_vs_stay=g["drl_vs_stay"]["value"], drl_vs_scripted=g["drl_vs_scripted"]["value"],
                   train_env_steps=int(counters["env_steps"]))
    if TRUE_VIEW in metrics:
        summary[f"{TRUE_VIEW}_test_distance_error"] = metrics[TRUE_VIEW]["test"]["mean_distance_error"]
    extra = []
    if counters["env_steps"] < cfg.train.total_timesteps:
        extra.append(f"the run stopped at {counters['env_steps']:,} of train.total_timesteps "
                     f"{cfg.train.total_timesteps:,} env steps (evaluated with task.train=false)")
    run.state["notes"] = extra + guide_note(cfg) + notes(settings, dict(cfg.env.kwargs))
    return {
        **summary, **metrics, "goals": g,
        "paper_table2": {f"{p}/{s}": {"mean_reward": r, "mean_distance_error": d}
                         for (p, s), (r, d) in PAPER_TABLE2.items()},
        "checkpoint": run.checkpoint, "checkpoint_step": policy.step,
        "eval_episodes": task.eval_episodes, "eval_seed": task.eval_seed,
        "eval_splits": list(task.eval_splits),
        "training": {"env_steps": int(counters["env_steps"]), "total_timesteps": cfg.train.total_timesteps,
                     "wall_clock_s": float(counters["wall_clock_s"]),
                     "updates": int(counters.get("updates", 0)), "guide": guide_summary(cfg)},
        "eval_wall_clock_s": round(eval_s, 1),
        "face_view": face_view_note(cfg, face_summary),
        "face_detector": face_summary,
        "wall_clock_s": round(time.perf_counter() - run.started, 1),  # this invocation (a resume: its part only)
    }


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    write_report(out, run.run_dir, metrics, run.state["recorders"], run.state["settings"], run.state["notes"])
    errs = ", ".join(f"{p} {metrics[f'{p}_test_distance_error']:.3f} m" for p in POLICIES)
    run.say(f"test people, distance error: {errs}; report: {out / 'report.md'}")


TASK = Task(name="active-shooting", config="active-shooting.yaml", settings=ActiveShootingTaskConfig, env_id=ENV_ID,
            check=check, prepare=prepare, training_config=without_task_section, evaluate=evaluate_trained,
            report=write_task_report, checkpoint=lambda task: task.checkpoint, metric="drl_test_distance_error",
            mode="min")

__all__ = ["TASK", "ActiveShootingTaskConfig", "goals"]
