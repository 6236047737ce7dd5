"""The robot's camera rig: cameras of any width x height, colour frames in YUV (OpenCV) and, from
MuJoCo's segmentation render, which object each pixel shows, so that every frame comes with its
ground-truth boxes (paper 003 labels its images by hand; here the renderer labels them).

Objects the detector learns (``DETECT_CLASSES``; index 0 is the background, as torchvision wants):

* ``person``   the pedestrians (``ped_*`` geoms),
* ``robot``    the other mobile robots driven by IDM / MOBIL (the road world's traffic, ``car_*``),
* ``obstacle`` parked vehicles standing at the kerb (``parked_*``).

Buildings, trees, poles, road paint and the ground are background. An object's box is the bounding
box of its visible pixels (occluded parts are not guessed); objects showing fewer than
``min_pixels`` pixels, or narrower or lower than ``min_side`` pixels, are not labelled.
"""

from __future__ import annotations

import re

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pixelpilot.worlds.driving.sensors import Camera  # noqa: E402

DETECT_CLASSES: tuple[str, ...] = ("background", "person", "robot", "obstacle")
_PREFIX = {"ped": (1, 1), "car": (2, 1000), "parked": (3, 2000)}   # geom prefix -> (class, instance base)
_NAME = re.compile(r"^(ped|car|parked)_[a-z]+(\d+)$")


def geom_instances(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(ngeom + 1,) detector class and (ngeom + 1,) instance id of each geom id + 1 (0: not an object)."""
    cls = np.zeros(model.ngeom + 1, dtype=np.int64)
    inst = np.zeros(model.ngeom + 1, dtype=np.int64)
    for g in range(model.ngeom):
        m = _NAME.match(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "")
        if m:
            c, base = _PREFIX[m.group(1)]
            cls[g + 1], inst[g + 1] = c, base + int(m.group(2))
    return cls, inst


def boxes_from_instances(instances: np.ndarray, classes: np.ndarray, min_pixels: int = 20,
                         min_side: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (N, 4) float32 [x0, y0, x1, y1] (pixel edges, x1/y1 exclusive) and labels (N,) int64 of
    the objects in an instance image (0 = no object) whose class image gives each pixel's class."""
    ids = np.unique(instances)
    ids = ids[ids > 0]
    boxes, labels = [], []
    for i in ids:
        ys, xs = np.nonzero(instances == i)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        if len(xs) < min_pixels or x1 - x0 < min_side or y1 - y0 < min_side:
            continue
        boxes.append((x0, y0, x1, y1))
        labels.append(int(classes[ys[0], xs[0]]))
    return (np.array(boxes, dtype=np.float32).reshape(-1, 4), np.array(labels, dtype=np.int64))


def rgb_to_yuv(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> YUV with OpenCV (paper 003 section 2.2: 3 YUV channels)."""
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV)


def yuv_to_rgb(yuv: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(yuv), cv2.COLOR_YUV2RGB)


class RigCamera(Camera):
    """Colour frames and object labels of one named camera, ``width`` x ``height`` pixels (the road
    world's camera, with detector labels instead of CARLA tags)."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int, hide_groups=(4, 5)):
        super().__init__(model, width, camera, hide_groups, height=height)
        self.cls_lut, self.inst_lut = geom_instances(model)

    def labels(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) detector class and (H, W) instance id per pixel, from the segmentation render."""
        segid = self.segment_ids(data)
        n = self.scene.ngeom
        geom = np.zeros(n + 2, dtype=np.int64)                           # scene geom + 1 -> model geom + 1
        for i in range(n):
            g = self.scene.geoms[i]
            if g.segid >= 0 and g.objtype == int(mujoco.mjtObj.mjOBJ_GEOM):
                geom[g.segid + 1] = g.objid + 1
        gid = geom[np.minimum(segid, n + 1)]
        return self.cls_lut[gid], self.inst_lut[gid]

    def boxes(self, data: mujoco.MjData, min_pixels: int = 20, min_side: int = 3) -> tuple[np.ndarray, np.ndarray]:
        cls, inst = self.labels(data)
        return boxes_from_instances(inst, cls, min_pixels, min_side)


def box_heatmap(boxes: np.ndarray, scores: np.ndarray, src_hw: tuple[int, int], out_hw: tuple[int, int]) -> np.ndarray:
    """(out_h, out_w) uint8 detection heat map: each box filled with its score x 255 (max where boxes
    overlap), boxes given in a ``src_hw`` image scaled to ``out_hw``."""
    out = np.zeros(out_hw, dtype=np.uint8)
    if len(boxes) == 0:
        return out
    sy, sx = out_hw[0] / src_hw[0], out_hw[1] / src_hw[1]
    b = np.asarray(boxes, dtype=np.float64)
    x0 = np.clip(np.floor(b[:, 0] * sx), 0, out_hw[1] - 1).astype(int)
    x1 = np.clip(np.ceil(b[:, 2] * sx), 1, out_hw[1]).astype(int)
    y0 = np.clip(np.floor(b[:, 1] * sy), 0, out_hw[0] - 1).astype(int)
    y1 = np.clip(np.ceil(b[:, 3] * sy), 1, out_hw[0]).astype(int)
    val = np.clip(np.round(np.asarray(scores, dtype=np.float64) * 255), 0, 255).astype(np.uint8)
    for i in np.argsort(val, kind="stable"):
        out[y0[i]:y1[i], x0[i]:x1[i]] = np.maximum(out[y0[i]:y1[i], x0[i]:x1[i]], val[i])
    return out

__all__ = ["DETECT_CLASSES", "RigCamera", "box_heatmap", "boxes_from_instances", "geom_instances", "rgb_to_yuv", "yuv_to_rgb"]
