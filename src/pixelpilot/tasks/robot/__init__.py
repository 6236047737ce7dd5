"""Paper 003: a Double DQN drives a mobile robot on a detector's boxes; Table 1 by k-fold cross-validation.

``pixelpilot run robot``:


1. Render the data set (:mod:`pixelpilot.perception.dataset`): ``task.scenario_seeds`` scenarios,
   every rig camera every ``task.every`` steps, boxes from the segmentation render -> ``OUT/data/``.
2. Per fold k of the scenario seeds (disjoint): train the Faster R-CNN from scratch on the frames
   of the other folds (``OUT/detector/fold{k}/``, resumable) and measure on fold k's frames:
   mAP@0.5, recall@0.5 and precision at the operating threshold (``task.detector.threshold``).
   Detection accuracy in Table 1 is that recall (the share of objects found), precision beside it.
3. Train the Double DQN once on scenario seeds ``task.train_seed_offset``.. (none in any fold),
   into ``OUT/run/``, with the heat map of ``task.train_heatmap``: ``faster_rcnn`` (default) puts
   fold 0's detector in the training loop (the DQN learns from the boxes it will get, misses and
   false alarms included; the ``small`` detector costs ~10 ms a frame), ``segmentation`` trains on
   the env's boxes from the segmentation render (a perfect detector).
4. Per fold k: the DQN drives ``task.eval_episodes_per_fold`` of fold k's scenarios (cut-in and
   hard-braking ones first) with fold k's detector in the loop (``task.loop_detector``): collision
   rate, mean speed, braking distance (brake onset to stop) and total stopping distance (hazard
   onset to stop) with the speeds, their ratio to v^2 / (2 a_max), and the loop's FPS.
5. ``OUT/metrics.json``, ``OUT/report.md`` (Table 1 beside the paper's, detections drawn on held-out
   frames, distance vs speed plot, FPS).
"""

from __future__ import annotations

from pathlib import Path
from time import perf_counter

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.evaluation.policy import Policy
from pixelpilot.perception.dataset import folds, load_frames, render_frames, save_frames
from pixelpilot.perception.detector import load_detector, measure_fps
from pixelpilot.perception.observation import DetectorHeatmapVector
from pixelpilot.tasks.protocol import Task, TaskRun
from pixelpilot.tasks.robot.config import ENV_ID, RobotTaskConfig, training_config, world_kwargs
from pixelpilot.tasks.robot.evaluate import closed_loop, fold_row, hazard_first, summarise
from pixelpilot.tasks.robot.detectors import fold_detectors, train_folds_in_parallel
from pixelpilot.tasks.robot.report import write_report
from pixelpilot.worlds.robot.env import RobotConfig
from pixelpilot.worlds.robot.rig import DETECT_CLASSES

PAPER = {"detection_accuracy": 93.1, "range": (91.9, 94.0), "braking_m": 6.5, "total_m": 8.7, "fps": "5-10"}


def check(run: TaskRun) -> None:
    task, cfg = run.settings, run.cfg
    for name in ("loop_detector", "train_heatmap"):
        if getattr(task, name) not in ("faster_rcnn", "segmentation"):
            raise PixelpilotError(f"task.{name}={getattr(task, name)!r} is invalid; pass faster_rcnn or segmentation")
    if task.scenario_seeds < task.folds:
        raise PixelpilotError(f"task.scenario_seeds={task.scenario_seeds} cannot make {task.folds} folds; "
                              "pass at least task.folds seeds")
    if task.train_seed_offset < task.scenario_seeds:
        raise PixelpilotError("task.train_seed_offset overlaps the CV seeds; pass an offset >= task.scenario_seeds")
    task.detector.detector_config()
    if not cfg.env.kwargs.get("detection_channel", True):
        raise PixelpilotError("env.kwargs.detection_channel must be true for the robot task; set it to true")
    RobotConfig.from_kwargs(world_kwargs(cfg))  # bad env kwargs stop here, before anything is written


def prepare(run: TaskRun) -> None:
    """Render the frames, train and score the fold detectors; fold 0's in the training loop if asked."""
    task, out = run.settings, run.out
    kw = world_kwargs(run.train_cfg)
    data_file = out / "data" / "frames.npz"
    if not data_file.is_file():
        run.say(f"rendering {task.scenario_seeds} scenarios ...")
        save_frames(render_frames(kw, range(task.scenario_seeds), task.steps_per_seed, task.every), data_file)
    data = load_frames(data_file)
    seed_folds = folds(range(task.scenario_seeds), task.folds)
    trained_s = train_folds_in_parallel(out, data_file, seed_folds, task, run.say)
    run.state.update(data=data, seed_folds=seed_folds,
                     det_rows=fold_detectors(out, data, seed_folds, task, run.say, trained_s))
    if task.train_heatmap == "faster_rcnn":
        front_end = load_detector(out / "detector" / "fold0")[0]
        run.wrap_env = lambda envs: DetectorHeatmapVector(envs, front_end, task.detector.threshold)


def drive_folds(policy: Policy, cfg: RunConfig, task: RobotTaskConfig, run: TaskRun) -> tuple[list, list]:
    """Per fold: the DQN on its held-out scenarios with its detector in the loop."""
    kw, env_cfg = world_kwargs(cfg), RobotConfig.from_kwargs(world_kwargs(cfg))
    episodes, rows = [], []
    for k, held in enumerate(run.state["seed_folds"]):
        model = load_detector(run.out / "detector" / f"fold{k}")[0] if task.loop_detector == "faster_rcnn" else None
        seeds = hazard_first(held, tuple(env_cfg.scenarios), env_cfg.lanes_forward, env_cfg.road_pool,
                             task.eval_episodes_per_fold)
        eps = [{**e, "fold": k} for e in closed_loop(policy, kw, seeds, model, task.detector.threshold)]
        episodes += eps
        rows.append(fold_row(k, eps, run.state["det_rows"][k]))
        stops = sum(e["stopped"] for e in eps)
        run.say(f"fold {k}: collisions {rows[-1]['collision_rate']:.2f}, stops {stops}/{len(eps)}, "
                f"loop {rows[-1]['loop_fps']:.1f} FPS")
    return episodes, rows


def goals(task: RobotTaskConfig, recall, precision, col, loop_fps) -> dict:
    return {"recall_precision": {"value": [recall, precision],
                                 "target": f">= {task.recall_target} and >= {task.precision_target}",
                                 "met": bool((recall or 0) >= task.recall_target
                                             and (precision or 0) >= task.precision_target)},
            "hazard_collision_rate": {"value": col, "target": f"<= {task.collision_target}",
                                      "met": bool(col is not None and col <= task.collision_target)},
            "loop_fps": {"value": loop_fps, "target": f">= {task.loop_fps_target}",
                         "met": bool(loop_fps is not None and loop_fps >= task.loop_fps_target)}}


def evaluate_trained(policy: Policy, cfg: RunConfig, task: RobotTaskConfig, run: TaskRun) -> dict:
    env_cfg = RobotConfig.from_kwargs(world_kwargs(cfg))
    data, det_rows = run.state["data"], run.state["det_rows"]
    episodes, fold_rows = drive_folds(policy, cfg, task, run)
    model0 = run.state["model0"] = load_detector(run.out / "detector" / "fold0")[0]
    fps = {f"detector_fps_{n}_thread{'s' if n > 1 else ''}": measure_fps(model0, data.images[0], n) for n in (1, 2)}
    hazard_eps = [e for e in episodes if e["scenario"] != "free"]
    recall = summarise([r["recall50"] for r in det_rows])
    every = {k: summarise([r[f"{k}_all"] for r in det_rows])["mean"] for k in ("recall50", "precision50", "map50")}
    precision = summarise([r["precision50"] for r in det_rows])
    col = float(np.mean([e["collision"] for e in hazard_eps])) if hazard_eps else None
    loop_fps = summarise([r["loop_fps"] for r in fold_rows])["mean"]
    return {
        "detection_recall50": recall["mean"], "detection_precision50": precision["mean"],
        "map50": summarise([r["map50"] for r in det_rows])["mean"],
        "min_object_height": task.min_object_height, "detection_recall50_all": every["recall50"],
        "detection_precision50_all": every["precision50"], "map50_all": every["map50"],
        "hazard_collision_rate": col, "collision_rate": float(np.mean([e["collision"] for e in episodes])),
        "braking_distance_m": summarise([e.get("braking_distance_m") for e in episodes]),
        "total_stopping_distance_m": summarise([e.get("total_stopping_distance_m") for e in episodes]),
        "braking_ratio_to_minimum": summarise([e.get("braking_ratio") for e in episodes]),
        "mean_speed_kmh": float(np.mean([e["mean_speed_kmh"] for e in episodes])),
        "loop_fps": loop_fps, **fps,
        "detection_recall50_range": [recall["min"], recall["max"]],
        "by_class": {name: {k: summarise([r[k][name] for r in det_rows])["mean"]
                            for k in ("ap50", "recall50_class", "precision50_class")}
                     | {"gt_boxes": int(sum(r["gt_boxes_class"][name] for r in det_rows))}
                     for name in DETECT_CLASSES[1:]},
        "folds": fold_rows, "detector_folds": det_rows, "episodes": episodes,
        "loop_detector": task.loop_detector, "dqn_observation_heatmap_in_training": task.train_heatmap,
        "paper": PAPER, "goals": goals(task, recall["mean"], precision["mean"], col, loop_fps),
        "train": {"env_steps": int(run.counters["env_steps"]), "wall_clock_s": float(run.counters["wall_clock_s"])},
        "data": {"images": len(data), "boxes": int(sum(len(b) for b in data.boxes)),
                 "camera": [env_cfg.camera_width, env_cfg.camera_height], "cameras": env_cfg.cameras},
        "wall_clock_s": round(perf_counter() - run.started, 2),
    }


def write_task_report(out: Path, metrics: dict, run: TaskRun) -> None:
    a_max = RobotConfig.from_kwargs(world_kwargs(run.train_cfg)).a_max
    write_report(out, metrics, run.state["data"], run.state["seed_folds"], run.state["model0"], a_max,
                 run.settings.detector.threshold)


# the weights training ended with, as this task has always evaluated them
TASK = Task(name="robot", config="robot.yaml", settings=RobotTaskConfig, env_id=ENV_ID, check=check, prepare=prepare,
            training_config=training_config, evaluate=evaluate_trained, report=write_task_report,
            checkpoint=lambda task: "latest", metric="collision_rate", mode="min")

__all__ = ["TASK", "RobotTaskConfig", "fold_detectors", "train_folds_in_parallel"]
