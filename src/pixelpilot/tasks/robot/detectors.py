"""The robot task's fold detectors: per fold k of the scenario seeds, a Faster R-CNN trained from
scratch on the other folds' frames (``OUT/detector/fold{k}/``, resumable) and scored on fold k's."""

from __future__ import annotations

import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from pixelpilot.perception.dataset import load_frames
from pixelpilot.perception.detector import detector_finished, train_detector
from pixelpilot.tasks.robot.config import RobotTaskConfig
from pixelpilot.tasks.robot.detect import fold_scores
from pixelpilot.worlds.robot.rig import DETECT_CLASSES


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


__all__ = ["fold_detectors", "train_folds_in_parallel"]
