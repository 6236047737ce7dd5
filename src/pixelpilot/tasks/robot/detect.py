"""``pixelpilot detect train|eval``: the robot's detector alone, on one fold of the robot task's data.

``train`` renders the data set into ``OUT/data/frames.npz`` (unless it is there), trains the Faster
R-CNN from scratch on every fold but ``--fold`` (``OUT/detector/``, resumable: a killed run goes on
from its last checkpoint) and evaluates it; ``eval`` evaluates a trained one again. Both write
``OUT/metrics.json``: mAP@0.5, recall@0.5 and precision at the operating threshold on the held-out
fold, and the detector's FPS on one CPU thread and on two. Settings come from the robot task's
config (``task.detector``, ``task.scenario_seeds``, ...; ``--set`` changes them).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json
from pixelpilot.perception.box_metrics import Detections, detection_metrics
from pixelpilot.perception.dataset import folds, load_frames, render_frames, save_frames
from pixelpilot.perception.detector import load_detector, measure_fps, predict, train_detector
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.robot.config import world_kwargs
from pixelpilot.tasks.runner import load_task
from pixelpilot.worlds.robot.rig import DETECT_CLASSES


def _setup(options: TaskOptions, fold: int):
    run = load_task(get_task("robot"), options)  # the robot task's checks, its env kwargs among them
    cfg, task = run.cfg, run.settings
    kw = world_kwargs(cfg)
    if not 0 <= fold < task.folds:
        raise PixelpilotError(f"--fold {fold}: pass a fold in 0..{task.folds - 1}")
    return cfg, task, kw


def fold_scores(model, ev, task) -> dict:
    """The detector's scores on held-out frames: mAP@0.5, recall@0.5 and precision at the operating
    threshold on the objects at least ``task.min_object_height`` px tall, and the same on every object
    (``*_all``)."""
    pred = Detections(*predict(model, ev.images))
    classes = tuple(range(1, len(DETECT_CLASSES)))
    m = detection_metrics(pred, ev.boxes, ev.labels, classes, task.detector.threshold,
                          min_height=task.min_object_height)
    every = detection_metrics(pred, ev.boxes, ev.labels, classes, task.detector.threshold)
    m.update({f"{k}_all": every[k] for k in ("map50", "recall50", "precision50", "gt_boxes")})
    m["ap50_all"] = every["ap50"]
    m["min_object_height"] = task.min_object_height
    return m


def _evaluate(out: Path, model, data, held, task, fold: int, extra: dict) -> dict:
    ev = data.subset(np.isin(data.seeds, held))
    m = fold_scores(model, ev, task)
    metrics = {"map50": m["map50"], "recall50": m["recall50"], "precision50": m["precision50"],
               "min_object_height": m["min_object_height"], "map50_all": m["map50_all"],
               "recall50_all": m["recall50_all"], "precision50_all": m["precision50_all"],
               "fps_1_thread": measure_fps(model, data.images[0], 1),
               "fps_2_threads": measure_fps(model, data.images[0], 2),
               "threshold": m["threshold"], "ap50": {DETECT_CLASSES[c]: v for c, v in m["ap50"].items()},
               "fold": fold, "test_seeds": [int(x) for x in held], "test_images": len(ev), "gt_boxes": m["gt_boxes"],
               "gt_boxes_all": m["gt_boxes_all"], "arch": task.detector.arch, **extra}
    metrics = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in metrics.items()}
    metrics["ap50"] = {k: (None if not np.isfinite(v) else v) for k, v in metrics["ap50"].items()}
    metrics["ap50_all"] = {DETECT_CLASSES[c]: (None if not np.isfinite(v) else v) for c, v in m["ap50_all"].items()}
    for k in ("recall50_class", "precision50_class"):
        metrics[k] = {DETECT_CLASSES[c]: (None if not np.isfinite(v) else v) for c, v in m[k].items()}
    atomic_write_json(out / "metrics.json", metrics)
    return metrics


def detect_train(options: TaskOptions, fold: int = 0) -> dict:
    out = Path(options.out)
    _, task, kw = _setup(options, fold)
    data_file = out / "data" / "frames.npz"
    if not data_file.is_file():
        save_frames(render_frames(kw, range(task.scenario_seeds), task.steps_per_seed, task.every), data_file)
    data = load_frames(data_file)
    held = folds(range(task.scenario_seeds), task.folds)[fold]
    train = data.subset(~np.isin(data.seeds, held))
    t0 = time.perf_counter()
    model, losses = train_detector(train.images, train.boxes, train.labels, task.detector.detector_config(seed=fold),
                                   out / "detector", quiet=options.quiet)
    extra = {"train_images": len(train), "train_s": round(time.perf_counter() - t0, 1),
             "loss_first": float(np.mean(losses[:10])) if losses else None,
             "loss_last": float(np.mean(losses[-10:])) if losses else None}
    return _evaluate(out, model, data, held, task, fold, extra)


def detect_eval(options: TaskOptions, fold: int = 0) -> dict:
    out = Path(options.out)
    _, task, _ = _setup(options, fold)
    data = load_frames(out / "data" / "frames.npz")
    model, _, meta = load_detector(out / "detector")
    held = folds(range(task.scenario_seeds), task.folds)[fold]
    return _evaluate(out, model, data, held, task, fold, {"checkpoint_step": int(meta["step"])})


__all__ = ["detect_eval", "detect_train", "fold_scores"]
