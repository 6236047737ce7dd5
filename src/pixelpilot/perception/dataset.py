"""The detector's data set: frames rendered from ``pixelpilot/Robot-v0`` scenarios, labelled
from the segmentation render (:mod:`pixelpilot.worlds.robot.rig`), and the 5-fold split over
scenario seeds.

Each scenario seed is driven by a random policy (forward-heavy, so that the robot meets traffic)
for ``steps_per_seed`` env steps; every ``every`` steps every rig camera (``cameras="all"``, the
paper's 8) or the front ones is rendered in YUV with its boxes. Folds are disjoint sets of scenario
seeds, so no episode (road, traffic, hazard) gives frames to both sides of a split.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write
from pixelpilot.worlds.robot.env import RobotEnv
from pixelpilot.worlds.robot.rig import rgb_to_yuv

POLICY_P = (0.4, 0.15, 0.15, 0.05, 0.25)   # forward, left, right, stop, decelerate


@dataclass
class FrameSet:
    images: np.ndarray                 # (N, H, W, 3) uint8 YUV
    boxes: list[np.ndarray]            # per image (n, 4) float32
    labels: list[np.ndarray]           # per image (n,) int64
    seeds: np.ndarray                  # (N,) scenario seed of each image
    cameras: np.ndarray                # (N,) rig camera index

    def subset(self, keep: np.ndarray) -> FrameSet:
        idx = np.flatnonzero(keep) if keep.dtype == bool else keep
        return FrameSet(self.images[idx], [self.boxes[i] for i in idx], [self.labels[i] for i in idx],
                        self.seeds[idx], self.cameras[idx])

    def __len__(self) -> int:
        return len(self.images)


def folds(seeds, k: int = 5) -> list[np.ndarray]:
    """``k`` disjoint folds of the scenario seeds (contiguous blocks of the sorted unique seeds)."""
    u = np.unique(np.asarray(seeds, dtype=np.int64))
    if len(u) < k:
        raise PixelpilotError(f"{len(u)} scenario seeds cannot make {k} folds; render at least {k} seeds")
    return [np.asarray(f) for f in np.array_split(u, k)]


def render_frames(env_kwargs: dict, seeds, steps_per_seed: int = 30, every: int = 5, cameras: str = "all",
                  policy_seed: int = 0) -> FrameSet:
    env = RobotEnv(**env_kwargs)
    rng = np.random.default_rng(policy_seed)
    imgs, boxes, labels, sd, cams = [], [], [], [], []
    try:
        for seed in seeds:
            env.reset(seed=int(seed), options={"scenario_seed": int(seed)})
            w = env.world
            which = list(range(len(w.rig))) if cameras == "all" else list(env.front)
            for t in range(steps_per_seed):
                if t % every == every - 1:
                    for c in which:
                        imgs.append(rgb_to_yuv(w.rig[c].rgb(w.data)))
                        b, lab = w.rig[c].boxes(w.data)
                        boxes.append(b)
                        labels.append(lab)
                        sd.append(int(seed))
                        cams.append(c)
                _, _, term, trunc, _ = env.step(int(rng.choice(5, p=POLICY_P)))
                if term or trunc:
                    break
    finally:
        env.close()
    if not imgs:
        raise PixelpilotError("the data set rendered no frames; raise steps_per_seed or lower every")
    return FrameSet(np.stack(imgs), boxes, labels, np.array(sd, dtype=np.int64), np.array(cams, dtype=np.int64))


def save_frames(fs: FrameSet, path: Path) -> None:
    counts = np.array([len(b) for b in fs.boxes], dtype=np.int64)
    flat_b = np.concatenate(fs.boxes) if counts.sum() else np.zeros((0, 4), np.float32)
    flat_l = np.concatenate(fs.labels) if counts.sum() else np.zeros(0, np.int64)

    def write(p: Path) -> None:
        with open(p, "wb") as fh:
            np.savez_compressed(fh, images=fs.images, counts=counts, boxes=flat_b, labels=flat_l, seeds=fs.seeds,
                                cameras=fs.cameras)
    atomic_write(path, write)


def load_frames(path: Path) -> FrameSet:
    path = Path(path)
    if not path.is_file():
        raise PixelpilotError(f"{path}: no data set; `pixelpilot detect train --out DIR` renders one")
    try:
        z = np.load(path)
        counts = z["counts"]
        cut = np.cumsum(counts)[:-1]
        return FrameSet(z["images"], list(np.split(z["boxes"], cut)), list(np.split(z["labels"], cut)), z["seeds"],
                        z["cameras"])
    except (KeyError, ValueError, OSError) as exc:
        raise PixelpilotError(f"{path}: not a pixelpilot frame set ({exc}); render it again") from None


__all__ = ["FrameSet", "folds", "load_frames", "render_frames", "save_frames"]
