"""``pixelpilot run active-shooting``: paper 002 (drone active shooting) end to end, issue 12.

Train the paper's DQN (dueling Nature CNN with prioritized replay, the core learner) on the ten
training people of ``pixelpilot/ActiveShooting-v0``, keep the run in ``OUT/run/``, then play the
trained agent, the stay baseline (paper Table 2) and the scripted geometric controller (an upper
bound that reads the face pose) on the same seeded episodes of the train and the test people, and
write ``OUT/metrics.json`` (per policy and split: distance and angle errors, reward, success rate,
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

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import load_policy
from pixelpilot.tasks.active_shooting.config import (
    ActiveShootingTaskConfig,
    default_config_path,
    load_task_config,
    split_env,
    training_config,
)
from pixelpilot.tasks.active_shooting.episodes import POLICIES, TRUE_VIEW, evaluate_policies
from pixelpilot.tasks.active_shooting.face import FOLDER as FACE_FOLDER
from pixelpilot.tasks.active_shooting.face import BackgroundDetector, face_view_on
from pixelpilot.tasks.active_shooting.face import finished as face_detector_finished
from pixelpilot.tasks.active_shooting.face import prepare as prepare_face_detector
from pixelpilot.tasks.active_shooting.report import PAPER_TABLE2, write_report
from pixelpilot.tasks.common import (check_envs, guide_note, guide_summary, resumable, say_fn, task_run_dir,
                                     train_config)
from pixelpilot.tasks.registry import TaskOptions
from pixelpilot.runs import auto_threads, load_counters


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


def face_view_note(cfg, face_summary: dict | None) -> str:
    """What DRL saw, in words (metrics.json and the report)."""
    fv = int(cfg.env.kwargs.get("face_view", 0) or 0)
    if not fv:
        return "the whole frame"
    where = ("found by the task's face detector (its upper bound, the view cut around the face's true place, "
             f"is the {TRUE_VIEW} row)" if face_summary else
             "cut around the face's true place (a perfect face detector: task.face_detector.enabled is false)")
    seen = f"the whole frame and a {fv} px face view of the {cfg.env.kwargs.get('face_view_source', 200)} px render, {where}"
    if cfg.env.kwargs.get("face_range"):
        seen += ("; and a rangefinder's reading along the ray through the view's centre (face_range, not in the "
                 "paper)")
        if "range" in cfg.network.encoders:
            seen += ", read through an MLP of its own (network.encoders.range)"
    return seen


def notes(settings, train_kwargs: dict) -> list[str]:
    s = settings
    shaping = {k: train_kwargs[k] for k in ("shaping", "shaping_angle", "shaping_gamma") if k in train_kwargs}
    listed = ", ".join(f"{k} {v:g}" for k, v in shaping.items())
    trained_on = "training reward: eq. 4 alone"
    if shaping.get("shaping") or shaping.get("shaping_angle"):
        trained_on = (f"training reward: eq. 4 plus the world's shaping ({listed}; not in the paper, see "
                      "worlds/active_shooting/settings.py); every evaluation: eq. 4 alone")
    return [
        trained_on,
        f"frames {s.size}x{s.size} RGB (paper 200x200); fovy {s.fovy:g} deg; target viewpoint fp "
        f"{s.shot_distance} m in front of the face along its normal (the paper gives no distance)",
        "theta (eq. 3) is the angle between the camera axis and the direction to the face; frontal-ness "
        "is measured by d, since fp lies on the face normal (pixelpilot/worlds/active_shooting/world.py)",
        f"start poses: fp plus an offset uniform in +-{s.start_box[0]} m along the normal, "
        f"+-{s.start_box[1]} m across, +-{s.start_box[2]} m up, pointing at the face (as the world draws "
        "them)",
        "mean distance error: d on an episode's last step, averaged over episodes (an episode that fails "
        "ends with its failing d); success: the last step inside d1 and theta1",
        "the DRL checkpoint is picked on periodic evaluations of the training people only; the test "
        "people are seen first here",
    ]


def run(options: TaskOptions) -> dict:
    t_start = time.perf_counter()
    out = Path(options.out)
    cfg, task = load_task_config(options)
    train_cfg = training_config(cfg)
    check_envs(train_cfg)
    for split in task.eval_splits:
        make_env(split_env(cfg.env, split), evaluation=True).close()
    say = say_fn(options.quiet)
    run_dir = task_run_dir(out)
    detector_on = face_view_on(cfg) and task.face_detector.enabled
    beside = None
    if task.train:
        if detector_on and task.face_detector.background and not face_detector_finished(cfg, task.face_detector, out):
            say(f"face detector: training in a second process beside the DQN, into {out / FACE_FOLDER}")
            beside = BackgroundDetector(cfg, task.face_detector, out, cfg.train.torch_threads or auto_threads())
        try:
            train_config(train_cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet)
        except BaseException:
            if beside is not None:
                beside.stop()      # its last checkpoint resumes with the run
            raise
    elif not (run_dir / "checkpoints" / "latest.json").is_file():
        raise PixelpilotError(f"task.train=false evaluates the run in {run_dir}, but it has no checkpoint; "
                              "train it first (drop task.train=false)")
    counters = load_counters(run_dir)
    torch.set_num_threads(cfg.train.torch_threads or auto_threads())  # as in training (also task.train=false)
    say(f"trained {counters['env_steps']:,} env steps in {counters['wall_clock_s']:.0f} s")
    best = task.checkpoint == "best" and (run_dir / "checkpoints" / "best").is_dir()
    policy = load_policy(run_dir, checkpoint="best" if best else "latest")
    face_model, face_summary = None, None
    if beside is not None:
        code = beside.wait()
        if code:
            say(f"face detector: its process ended with exit status {code}; training it here")
    if detector_on:
        face_model, face_summary = prepare_face_detector(cfg, task.face_detector, out, options.quiet, say)
        face_summary["trained_beside_dqn"] = beside is not None and beside.process.exitcode == 0
    t_eval = time.perf_counter()
    workers = {"run_dir": run_dir, "checkpoint": "best" if best else "latest", "quiet": options.quiet,
               "face_dir": str(out / FACE_FOLDER) if face_model is not None else None,
               "threads": cfg.train.torch_threads or 1}
    metrics, recorders = evaluate_policies(cfg, task, policy, say, face_model=face_model, workers=workers)
    eval_s = time.perf_counter() - t_eval
    env = make_env(split_env(cfg.env, "test"), evaluation=True)
    settings = env.unwrapped.settings
    env.close()
    g = goals(metrics, task)
    summary = {
        "drl_test_distance_error": metrics["drl"]["test"]["mean_distance_error"],
        "stay_test_distance_error": metrics["stay"]["test"]["mean_distance_error"],
        "scripted_test_distance_error": metrics["scripted"]["test"]["mean_distance_error"],
        "drl_vs_stay": g["drl_vs_stay"]["value"], "drl_vs_scripted": g["drl_vs_scripted"]["value"],
        "train_env_steps": int(counters["env_steps"]),
    }
    if TRUE_VIEW in metrics:
        summary[f"{TRUE_VIEW}_test_distance_error"] = metrics[TRUE_VIEW]["test"]["mean_distance_error"]
    full = {
        **summary, **metrics, "goals": g,
        "paper_table2": {f"{p}/{s}": {"mean_reward": r, "mean_distance_error": d}
                         for (p, s), (r, d) in PAPER_TABLE2.items()},
        "checkpoint": "best" if best else "latest", "checkpoint_step": policy.step,
        "eval_episodes": task.eval_episodes, "eval_seed": task.eval_seed,
        "eval_splits": list(task.eval_splits),
        "training": {"env_steps": int(counters["env_steps"]), "total_timesteps": cfg.train.total_timesteps,
                     "wall_clock_s": float(counters["wall_clock_s"]),
                     "updates": int(counters.get("updates", 0)), "guide": guide_summary(cfg)},
        "eval_wall_clock_s": round(eval_s, 1),
        "face_view": face_view_note(cfg, face_summary),
        "face_detector": face_summary,
        "wall_clock_s": round(time.perf_counter() - t_start, 1),  # this invocation (a resume: its part only)
    }
    extra = []
    if counters["env_steps"] < cfg.train.total_timesteps:
        extra.append(f"the run stopped at {counters['env_steps']:,} of train.total_timesteps "
                     f"{cfg.train.total_timesteps:,} env steps (evaluated with task.train=false)")
    write_report(out, run_dir, full, recorders, settings,
                 extra + guide_note(cfg) + notes(settings, dict(cfg.env.kwargs)))
    full["wall_clock_s"] = round(time.perf_counter() - t_start, 1)
    atomic_write_json(out / "metrics.json", full)
    errs = ", ".join(f"{p} {summary[f'{p}_test_distance_error']:.3f} m" for p in POLICIES)
    say(f"test people, distance error: {errs}; report: {out / 'report.md'}")
    return full


__all__ = ["ActiveShootingTaskConfig", "default_config_path", "goals", "run"]
