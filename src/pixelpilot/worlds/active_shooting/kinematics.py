"""The drone's motion and the shot's errors: paper 002's nine actions as kinematic velocity commands
(section 2.1: held for ``action_duration``, without AirSim's acceleration lag), eq. 2-3's distance and
angle errors, and whether the face is in the frame. Pure functions of poses; no MuJoCo."""

from __future__ import annotations

import math

import numpy as np

from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig

ACTION_NAMES = ("forward", "backward", "left", "right", "up", "down", "rotate_left", "rotate_right", "stay")
STAY = 8


def apply_action(pos: np.ndarray, yaw: float, action: int, s: ActiveShootingConfig) -> tuple[np.ndarray, float]:
    """The drone pose after ``action`` (kinematic velocity command, body frame for the moves)."""
    move, down, turn = s.step_lengths
    c, sn = math.cos(yaw), math.sin(yaw)
    pos = np.array(pos, dtype=np.float64)
    if action == 0:
        pos[:2] += move * np.array([c, sn])
    elif action == 1:
        pos[:2] -= move * np.array([c, sn])
    elif action == 2:
        pos[:2] += move * np.array([-sn, c])
    elif action == 3:
        pos[:2] -= move * np.array([-sn, c])
    elif action == 4:
        pos[2] += move
    elif action == 5:
        pos[2] -= down
    elif action == 6:
        yaw += turn
    elif action == 7:
        yaw -= turn
    elif action != STAY:
        raise ValueError(f"action must be in 0..8, got {action}")
    return pos, math.atan2(math.sin(yaw), math.cos(yaw))


def look_direction(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw), math.sin(yaw), 0.0])


def errors(pos: np.ndarray, yaw: float, face: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Paper eq. 2 (distance of the camera to the target viewpoint fp) and eq. 3 (angle between the
    camera's look direction and the direction from the camera to the face). Scalar math: this runs
    twice per env step and ten times per scripted decision, where numpy's per-call cost dominates."""
    px, py, pz = float(pos[0]), float(pos[1]), float(pos[2])
    d = math.sqrt((float(target[0]) - px) ** 2 + (float(target[1]) - py) ** 2 + (float(target[2]) - pz) ** 2)
    tx, ty, tz = float(face[0]) - px, float(face[1]) - py, float(face[2]) - pz
    cos = (tx * math.cos(yaw) + ty * math.sin(yaw)) / max(math.sqrt(tx * tx + ty * ty + tz * tz), 1e-12)
    return d, math.acos(max(-1.0, min(1.0, cos)))


def face_in_frame(pos: np.ndarray, yaw: float, face: np.ndarray, fovy_deg: float) -> bool:
    """Whether the face centre projects inside the (square) frame of a level camera."""
    vx, vy, vz = float(face[0]) - float(pos[0]), float(face[1]) - float(pos[1]), float(face[2]) - float(pos[2])
    c, sn = math.cos(yaw), math.sin(yaw)
    z = vx * c + vy * sn
    if z <= 1e-6:
        return False
    t = math.tan(math.radians(fovy_deg) / 2)
    return abs(-vx * sn + vy * c) / z < t and abs(vz) / z < t


__all__ = ["ACTION_NAMES", "STAY", "apply_action", "errors", "face_in_frame", "look_direction"]
