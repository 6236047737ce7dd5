"""Camera geometry of the drone's square pinhole frames: a world point's pixel (:func:`project`),
a pixel's ray (:func:`pixel_ray`, its inverse) and the crop around a pixel (:func:`crop_around`).
Pure functions; the face view, the face boxes and the rangefinder are built on them."""

from __future__ import annotations

import math

import numpy as np


def crop_around(frame: np.ndarray, centre: tuple[float, float], side: int) -> np.ndarray:
    """The ``side`` x ``side`` window of a [3, H, W] frame centred on (column, row), shifted to stay
    inside the frame (a face at the edge is then off the crop's centre, never padded). Pure."""
    h, w = frame.shape[-2:]
    c0 = int(np.clip(round(centre[0] - side / 2), 0, w - side))
    r0 = int(np.clip(round(centre[1] - side / 2), 0, h - side))
    return np.ascontiguousarray(frame[:, r0:r0 + side, c0:c0 + side])


def project(point: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray, size: int, fovy_deg: float
            ) -> tuple[float, float]:
    """(column, row) of a world point in a square pinhole frame of a MuJoCo camera (it looks along its
    -z with +y up; ``cam_mat`` its 3x3 rotation, as ``data.cam_xmat``). Pure."""
    v = np.asarray(cam_mat, dtype=np.float64).reshape(3, 3).T @ (np.asarray(point, np.float64) - cam_pos)
    depth = max(-float(v[2]), 1e-6)
    f = (size / 2) / math.tan(math.radians(fovy_deg) / 2)
    return size / 2 + f * float(v[0]) / depth, size / 2 - f * float(v[1]) / depth


def pixel_ray(pixel: tuple[float, float], cam_mat: np.ndarray, size: int, fovy_deg: float) -> np.ndarray:
    """The unit world direction from a MuJoCo camera through (column, row) of its square pinhole frame:
    the inverse of :func:`project` (every point along it projects to ``pixel``). Pure."""
    f = (size / 2) / math.tan(math.radians(fovy_deg) / 2)
    x, y = (pixel[0] - size / 2) / f, (size / 2 - pixel[1]) / f
    ray = np.asarray(cam_mat, dtype=np.float64).reshape(3, 3) @ np.array([x, y, -1.0])
    return ray / np.linalg.norm(ray)


__all__ = ["crop_around", "pixel_ray", "project"]
