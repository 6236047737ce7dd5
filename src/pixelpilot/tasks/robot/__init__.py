"""``pixelpilot run robot``: paper 003 (detector-guided mobile robot) end to end, Table 1 by k-fold CV.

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

import time
from pathlib import Path

import numpy as np

from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.perception.dataset import folds, load_frames, render_frames, save_frames
from pixelpilot.perception.detector import detector_finished, load_detector, measure_fps, train_detector
from pixelpilot.perception.observation import DetectorHeatmapVector
from pixelpilot.runs.checkpoints import Checkpointer
from pixelpilot.tasks.common import resumable, say_fn, task_run_dir, train_config
from pixelpilot.tasks.registry import TaskOptions
from pixelpilot.tasks.robot.config import RobotTaskConfig, load_task_config, training_config, world_kwargs
from pixelpilot.tasks.robot.detect import fold_scores
from pixelpilot.tasks.robot.evaluate import closed_loop, hazard_first
from pixelpilot.tasks.robot.report import write_report
from pixelpilot.worlds.robot.env import RobotConfig
from pixelpilot.worlds.robot.rig import DETECT_CLASSES

PAPER = {"detection_accuracy": 93.1, "range": (91.9, 94.0), "braking_m": 6.5, "total_m": 8.7, "fps": "5-10"}


def _train_fold(data_file: str, held: list[int], dcfg, folder: str) -> float:
    """One fold's detector in a worker process (it reads the frames itself: nothing large is pickled);
    returns the seconds its training took."""
    data = load_frames(Path(data_file))
    train = data.subset(~np.isin(data.seeds, held))
    t0 = time.perf_counter()
    train_detector(train.images, train.boxes, train.labels, dcfg, Path(folder), quiet=True)
    return time.perf_counter() - t0


def train_folds_in_parallel(out: Path, data_file: Path, seed_folds, task: RobotTaskConfig, say) -> dict[int, float]:
    """Train the folds' detectors ``task.detector_workers`` at a time, each in its own process on
    ``detector.threads`` threads; each writes its checkpoints to its fold folder, which
    :func:`fold_detectors` then resumes (already finished: no iteration left) and scores. Returns the
    training seconds of each fold trained here."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    todo = [k for k in range(len(seed_folds))
            if not detector_finished(out / "detector" / f"fold{k}", task.detector.detector_config(seed=k))]
    if len(todo) < 2 or task.detector_workers < 2:
        return {}
    seconds = {}
    say(f"training {len(todo)} fold detectors, {min(task.detector_workers, len(todo))} at a time ...")
    with ProcessPoolExecutor(min(task.detector_workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
        jobs = {pool.submit(_train_fold, str(data_file), [int(x) for x in seed_folds[k]],
                            task.detector.detector_config(seed=k), str(out / "detector" / f"fold{k}")): k for k in todo}
        for job in as_completed(jobs):
            seconds[jobs[job]] = job.result()
            say(f"fold {jobs[job]}: detector trained ({seconds[jobs[job]]:.0f} s)")
    return seconds


def fold_detectors(out: Path, data, seed_folds, task: RobotTaskConfig, say,
                   trained_s: dict[int, float] | None = None) -> list[dict]:
    """Train (or resume) and score each fold's detector; ``trained_s``: the seconds of folds trained
    elsewhere (:func:`train_folds_in_parallel`), reported as their training time."""
    rows = []
    for k, held in enumerate(seed_folds):
        test = np.isin(data.seeds, held)
        train, ev = data.subset(~test), data.subset(test)
        folder = out / "detector" / f"fold{k}"
        dcfg = task.detector.detector_config(seed=k)
        t0 = time.perf_counter()
        model, losses = train_detector(train.images, train.boxes, train.labels, dcfg, folder, quiet=True)
        train_s = (trained_s or {}).get(k, 0.0) + time.perf_counter() - t0
        m = fold_scores(model, ev, task)
        rows.append({"fold": k, "seeds": [int(x) for x in held], "train_images": len(train), "test_images": len(ev),
                     "loss_first": float(np.mean(losses[:10])) if losses else None,
                     "loss_last": float(np.mean(losses[-10:])) if losses else None, "train_s": round(train_s, 1),
                     **m, "ap50": {DETECT_CLASSES[c]: v for c, v in m["ap50"].items()},
                     **{k: {DETECT_CLASSES[c]: v for c, v in m[k].items()}
                        for k in ("recall50_class", "precision50_class", "gt_boxes_class")},
                     "ap50_all": {DETECT_CLASSES[c]: v for c, v in m["ap50_all"].items()}})
        say(f"fold {k}: detector mAP@0.5 {m['map50']:.3f}, recall@0.5 {m['recall50']:.3f}, "
            f"precision {m['precision50']:.3f} ({len(ev)} held-out frames)")
    return rows


def finite(x):
    """NaN / inf -> None, recursively (metrics.json is strict JSON)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def summarise(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return {"mean": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": len(v)}


def run(options: TaskOptions) -> dict:
    out = Path(options.out)
    cfg, task = load_task_config(options)
    train_cfg = training_config(cfg, task)
    kw = world_kwargs(cfg)
    env_cfg = RobotConfig.from_kwargs(kw)          # bad env kwargs stop here, before anything is written
    say = say_fn(options.quiet)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)

    data_file = out / "data" / "frames.npz"
    if not data_file.is_file():
        say(f"rendering {task.scenario_seeds} scenarios ...")
        save_frames(render_frames(kw, range(task.scenario_seeds), task.steps_per_seed, task.every), data_file)
    data = load_frames(data_file)
    seed_folds = folds(range(task.scenario_seeds), task.folds)
    trained_s = train_folds_in_parallel(out, data_file, seed_folds, task, say)
    det_rows = fold_detectors(out, data, seed_folds, task, say, trained_s)

    run_dir = task_run_dir(out)
    wrap = None
    if task.train_heatmap == "faster_rcnn":
        front_end = load_detector(out / "detector" / "fold0")[0]
        wrap = lambda envs: DetectorHeatmapVector(envs, front_end, task.detector.threshold)
    train_config(train_cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet, wrap_env=wrap)
    policy = load_policy(run_dir, checkpoint="latest")
    counters = Checkpointer.load(Checkpointer(run_dir).latest(), "cpu")[2]["counters"]
    say(f"DQN: {counters['env_steps']:,} env steps in {counters['wall_clock_s']:.0f} s")

    episodes, fold_rows = [], []
    for k, held in enumerate(seed_folds):
        model = load_detector(out / "detector" / f"fold{k}")[0] if task.loop_detector == "faster_rcnn" else None
        seeds = hazard_first(held, tuple(env_cfg.scenarios), env_cfg.lanes_forward, env_cfg.road_pool,
                             task.eval_episodes_per_fold)
        eps = closed_loop(policy, kw, seeds, model, task.detector.threshold)
        for e in eps:
            e["fold"] = k
        episodes += eps
        stopped = [e for e in eps if e["stopped"]]
        hazard = [e for e in eps if e["scenario"] != "free"]
        steps, wall = sum(e["steps"] for e in eps), sum(e["loop_s"] for e in eps)
        det = det_rows[k]
        fold_rows.append({
            "fold": k, "detection_recall50": det["recall50"], "detection_precision50": det["precision50"],
            "map50": det["map50"], "recall50_all": det["recall50_all"], "precision50_all": det["precision50_all"],
            "episodes": len(eps), "hazard_episodes": len(hazard),
            "collision_rate": float(np.mean([e["collision"] for e in eps])),
            "hazard_collision_rate": float(np.mean([e["collision"] for e in hazard])) if hazard else None,
            "mean_speed_kmh": float(np.mean([e["mean_speed_kmh"] for e in eps])),
            "braking_distance_m": summarise([e["braking_distance_m"] for e in stopped])["mean"],
            "total_stopping_distance_m": summarise([e["total_stopping_distance_m"] for e in stopped])["mean"],
            "hazard_speed_kmh": summarise([e["hazard_speed_kmh"] for e in stopped])["mean"],
            "braking_ratio": summarise([e["braking_ratio"] for e in stopped])["mean"],
            "loop_fps": steps / wall if wall > 0 else None})
        say(f"fold {k}: collisions {fold_rows[-1]['collision_rate']:.2f}, stops {len(stopped)}/{len(eps)}, "
            f"loop {fold_rows[-1]['loop_fps']:.1f} FPS")

    model0 = load_detector(out / "detector" / "fold0")[0]
    frame = data.images[0]
    fps = {"detector_fps_1_thread": measure_fps(model0, frame, 1), "detector_fps_2_threads": measure_fps(model0, frame, 2)}
    hazard_eps = [e for e in episodes if e["scenario"] != "free"]
    recall = summarise([r["recall50"] for r in det_rows])
    every = {k: summarise([r[f"{k}_all"] for r in det_rows])["mean"] for k in ("recall50", "precision50", "map50")}
    precision = summarise([r["precision50"] for r in det_rows])
    col = float(np.mean([e["collision"] for e in hazard_eps])) if hazard_eps else None
    loop_fps = summarise([r["loop_fps"] for r in fold_rows])["mean"]
    metrics = {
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
        "paper": PAPER,
        "goals": {
            "recall_precision": {"value": [recall["mean"], precision["mean"]],
                                 "target": f">= {task.recall_target} and >= {task.precision_target}",
                                 "met": bool((recall["mean"] or 0) >= task.recall_target
                                             and (precision["mean"] or 0) >= task.precision_target)},
            "hazard_collision_rate": {"value": col, "target": f"<= {task.collision_target}",
                                      "met": bool(col is not None and col <= task.collision_target)},
            "loop_fps": {"value": loop_fps, "target": f">= {task.loop_fps_target}",
                         "met": bool(loop_fps is not None and loop_fps >= task.loop_fps_target)}},
        "train": {"env_steps": int(counters["env_steps"]), "wall_clock_s": float(counters["wall_clock_s"])},
        "data": {"images": len(data), "boxes": int(sum(len(b) for b in data.boxes)),
                 "camera": [env_cfg.camera_width, env_cfg.camera_height], "cameras": env_cfg.cameras},
    }
    metrics["wall_clock_s"] = round(time.perf_counter() - t0, 2)
    metrics = finite(metrics)
    atomic_write_json(out / "metrics.json", metrics)
    write_report(out, metrics, data, seed_folds, model0, env_cfg.a_max, task.detector.threshold)
    return metrics


__all__ = ["RobotTaskConfig", "run"]
