"""The face detector step of ``pixelpilot run active-shooting`` (``task.face_detector``, when the
config's env has ``face_view`` > 0): train torchvision's Faster R-CNN on frames of the training
people (:mod:`.face_finder`), score it on frames of the test people, and hand it to the
evaluation. The detector lives in ``OUT/face-detector/`` (safetensors + JSON, checkpointed): a
killed run renders its frames again (seeded, ~45 s) and resumes the detector; a finished one is
loaded as it is.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from pixelpilot.config import RunConfig, config_from_dict
from pixelpilot.perception.box_metrics import Detections, detection_metrics
from pixelpilot.perception.detector import (DetectorConfig, detector_finished, load_detector, predict,
                                            set_test_proposals, train_detector)
from pixelpilot.tasks.active_shooting.config import FaceDetectorSettings
from pixelpilot.tasks.active_shooting.face_finder import FACE, FaceFrames, box_centres, render_face_frames
from pixelpilot.tasks.active_shooting.face_refiner import (RefinerConfig, load_refiner, refine, refiner_finished,
                                                           render_refiner_crops, train_refiner)

FOLDER = "face-detector"     # the detector's files and the refiner's (detector.*, refiner.*)


class FaceModels(NamedTuple):
    """What finds the face view: the detector, and its refiner (None: ``task.face_detector.refine`` off)."""

    detector: object
    refiner: object | None


def face_view_on(cfg: RunConfig) -> bool:
    return int(cfg.env.kwargs.get("face_view", 0) or 0) > 0


def detector_config(fd: FaceDetectorSettings, size: int) -> DetectorConfig:
    """The detector's training settings. ``fd.threshold`` and ``fd.proposals`` act at inference only, so
    they are not in it: another threshold re-evaluates with the trained detector instead of training
    a new one."""
    return DetectorConfig(arch=fd.arch, num_classes=2, min_size=size, max_size=size, proposals=50,
                          iterations=fd.iterations, batch_size=fd.batch_size, seed=fd.seed,
                          checkpoint_every=max(1, fd.iterations // 10))


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None   # JSON has no NaN: a precision of nothing found is None


def target_centre_errors(pred: Detections, frames: FaceFrames, scale: float, threshold: float) -> np.ndarray:
    """Per frame, source px from the episode's face to the nearest detection scoring ``threshold`` or
    more (inf where none does). Pure."""
    out = np.full(len(frames), np.inf)
    for i, (b, s) in enumerate(zip(pred.boxes, pred.scores, strict=True)):
        keep = s >= threshold
        if keep.any():
            c = box_centres(b[keep], scale)
            out[i] = float(np.sqrt(((c - frames.targets[i]) ** 2).sum(axis=1)).min())
    return out


def refiner_config(fd: FaceDetectorSettings, side: int) -> RefinerConfig:
    # crops moved by up to 10 px (the detector's centre: p90 ~5-9 px), less on a small view
    return RefinerConfig(side=side, max_offset=min(10.0, side / 4), frames=fd.refine_frames, steps=fd.refine_steps,
                         seed=fd.seed)


def load_face_detector(folder: Path, fd: FaceDetectorSettings) -> FaceModels:
    """The trained face detector (and refiner) in ``folder``, set up for inference as ``fd`` says."""
    model = load_detector(Path(folder))[0]
    set_test_proposals(model, fd.proposals)
    return FaceModels(model, load_refiner(Path(folder))[0] if fd.refine else None)


def _settings(cfg: RunConfig, fd: FaceDetectorSettings) -> tuple[dict, int, int, DetectorConfig]:
    kw = {**cfg.env.kwargs, **cfg.env.eval_kwargs, "person_scale_jitter": 0.0}   # the people as they are
    size, source = int(kw.get("size", 84)), int(kw.get("face_view_source", 200))
    return kw, size, source, detector_config(fd, size)


def finished(cfg: RunConfig, fd: FaceDetectorSettings, out: Path) -> bool:
    """Whether OUT/face-detector holds the detector ``fd`` asks for, trained to its last iteration
    (and its refiner, when ``fd.refine``)."""
    kw, _, _, dcfg = _settings(cfg, fd)
    folder = Path(out) / FOLDER
    return detector_finished(folder, dcfg) and (
        not fd.refine or refiner_finished(folder, refiner_config(fd, int(kw.get("face_view", 64)))))


def train_face_detector(cfg: RunConfig, fd: FaceDetectorSettings, out: Path, quiet: bool, say=print) -> FaceModels:
    """The detector (and refiner) in OUT/face-detector: loaded where finished there, else their frames
    rendered (seeded) and they trained (the detector resuming the folder's checkpoint)."""
    kw, _, _, dcfg = _settings(cfg, fd)
    folder = Path(out) / FOLDER
    if detector_finished(folder, dcfg):
        detector, _, meta = load_detector(folder)
        say(f"face detector: {folder} is trained ({meta['step']} iterations)")
    else:
        t0 = time.perf_counter()
        data = render_face_frames({**kw, "split": "train"}, fd.frames, seed=fd.seed + 1)
        say(f"face detector: {len(data)} frames of the training people rendered in {time.perf_counter() - t0:.0f} s; "
            f"training {fd.iterations} iterations")
        detector = train_detector(data.images, data.boxes, data.labels, dcfg, folder=folder, quiet=quiet)[0]
    if not fd.refine:
        return FaceModels(detector, None)
    rcfg = refiner_config(fd, int(kw.get("face_view", 64)))
    if refiner_finished(folder, rcfg):
        return FaceModels(detector, load_refiner(folder)[0])
    t0 = time.perf_counter()
    crops, offsets = render_refiner_crops({**kw, "split": "train"}, rcfg)
    say(f"face refiner: {len(crops)} crops of the training people rendered in {time.perf_counter() - t0:.0f} s; "
        f"training {rcfg.steps} steps")
    return FaceModels(detector, train_refiner(crops, offsets, rcfg, folder=folder, quiet=quiet)[0])


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(3)        # the task was killed: stop too (the folder's last checkpoint resumes it)


def _background_job(cfg_data: dict, fd_data: dict, out: str, parent: int, threads: int) -> None:
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    torch.set_num_threads(threads)
    cfg = config_from_dict(cfg_data, source="active-shooting face detector")
    train_face_detector(cfg, FaceDetectorSettings(**fd_data), Path(out), quiet=True, say=lambda *a, **k: None)


class BackgroundDetector:
    """The face detector trained in a second process while the DQN trains in this one
    (``task.face_detector.background``; on 2 cores one each: the ~6 min of the detector leave the
    end to end time). The child has this process's seeds and settings, so its detector is the one
    :func:`train_face_detector` would train here; it checkpoints into OUT/face-detector as usual and
    ends when this process dies (a killed task resumes both). ``threads``: the torch threads the task
    trains and evaluates on (the run's ``train.torch_threads``); the child takes them too, not torch's
    default of one per core, so the detector does not change with the machine's core count."""

    def __init__(self, cfg: RunConfig, fd: FaceDetectorSettings, out: Path, threads: int = 1):
        import multiprocessing as mp

        self.process = mp.get_context("spawn").Process(
            target=_background_job, args=(cfg.model_dump(mode="json"), fd.model_dump(mode="json"), str(out),
                                          os.getpid(), int(threads)), daemon=True, name="face-detector")
        self.process.start()

    def wait(self) -> int:
        """Wait for the detector; its exit status (0: trained)."""
        self.process.join()
        return int(self.process.exitcode or 0)

    def stop(self) -> None:
        if self.process.is_alive():
            self.process.terminate()
        self.process.join()


def prepare(cfg: RunConfig, fd: FaceDetectorSettings, out: Path, quiet: bool, say=print):
    """(the trained detector in eval mode, its summary for metrics.json)."""
    kw, size, source, _ = _settings(cfg, fd)
    t0 = time.perf_counter()
    models = train_face_detector(cfg, fd, out, quiet, say)
    model = models.detector
    train_s = time.perf_counter() - t0
    set_test_proposals(model, fd.proposals)
    test = render_face_frames({**kw, "split": "test"}, fd.test_frames, seed=fd.seed + 99)
    t1 = time.perf_counter()
    pred = Detections(*predict(model, test.images))
    ms = 1e3 * (time.perf_counter() - t1) / len(test)
    m = detection_metrics(pred, test.boxes, test.labels, (FACE,), threshold=fd.threshold)
    err = target_centre_errors(pred, test, source / size, fd.threshold)
    found = np.isfinite(err)
    summary = {
        "arch": fd.arch, "iterations": fd.iterations, "frames": fd.frames, "threshold": fd.threshold,
        "test_frames": len(test), **{k: _finite(m[k]) for k in ("map50", "recall50", "precision50")},
        "person_face_found": float(found.mean()),
        "person_face_centre_error_px_median": float(np.median(err[found])) if found.any() else None,
        "ms_per_frame": ms, "proposals": fd.proposals, "seconds": round(train_s, 1),
    }
    if models.refiner is not None:   # held out: crops of the test people moved by up to max_offset px
        rcfg = refiner_config(fd, int(kw.get("face_view", 64)))
        crops, offsets = render_refiner_crops({**kw, "split": "test"},
                                              replace(rcfg, frames=max(16, fd.test_frames // 2), seed=fd.seed + 99))
        before = np.hypot(*offsets.T)
        after = np.hypot(*(offsets - refine(models.refiner, crops)).T)
        summary["refiner"] = {"side": rcfg.side, "test_crops": len(crops), "max_offset_px": rcfg.max_offset, "steps": rcfg.steps,
                              "offset_px_median": float(np.median(before)),
                              "error_px_median": float(np.median(after)), "error_px_p90": float(np.percentile(after, 90))}
        say(f"face refiner on the test people: crops moved by a median {np.median(before):.1f} px, found within "
            f"{np.median(after):.2f} px (median; p90 {np.percentile(after, 90):.2f})")
    say(f"face detector on the test people: mAP@0.5 {m['map50']:.3f}, recall {m['recall50']:.3f}, precision "
        f"{m['precision50']:.3f} (nan: nothing found); the person's face found in {found.mean():.1%} of frames, centre error median "
        f"{summary['person_face_centre_error_px_median'] or float('nan'):.1f} px of {source}")
    return models, summary


__all__ = ["FOLDER", "BackgroundDetector", "FaceModels", "refiner_config", "detector_config", "face_view_on", "finished", "load_face_detector", "prepare",
           "target_centre_errors", "train_face_detector"]
