"""The trained detector as the DQN's sensor front end.

``DetectorHeatmapObservation`` wraps one ``pixelpilot/Robot-v0`` (made with
``detection_channel=True``) and replaces the heat map channel, which the env fills from the
segmentation render (a perfect detector), with the boxes of a trained detector on the same
front-camera frames (YUV, full camera resolution), each box filled with its score where the score
passes ``threshold``. ``DetectorHeatmapVector`` does the same to every sub-env of a synchronous
vector env in one detector batch (training with the detector in the loop). The observation space
is unchanged, so a DQN trained on either heat map plays with the other.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.perception.detector import predict
from pixelpilot.worlds.robot.env import RobotEnv
from pixelpilot.worlds.robot.rig import box_heatmap, rgb_to_yuv


def _robot(env: gym.Env, who: str) -> RobotEnv:
    base = env.unwrapped
    if not isinstance(base, RobotEnv) or not base.cfg.detection_channel:
        raise PixelpilotError(f"{who} needs pixelpilot/Robot-v0 with detection_channel=true; "
                              "set env.kwargs.detection_channel: true")
    return base


def write_heatmaps(bases: list[RobotEnv], obs: np.ndarray, model, threshold: float) -> list[list[tuple]]:
    """Replace the heat map channel of ``obs[i]`` (one observation per env of ``bases``) with the
    detector's boxes on env i's current front frames, in one detector batch; returns the detections
    (boxes, scores, labels) per env and front camera."""
    frames = np.stack([rgb_to_yuv(f) for b in bases for f in b.front_rgb])
    boxes, scores, labels = predict(model, frames)
    dets = list(zip(boxes, scores, labels, strict=True))
    out, k = [], 0
    for i, base in enumerate(bases):
        c = base.cfg
        mine = dets[k:k + len(base.front_rgb)]
        k += len(base.front_rgb)
        for j, (b, s, _) in enumerate(mine):
            keep = s >= threshold
            obs[i, 3, :, j * c.obs_width:(j + 1) * c.obs_width] = box_heatmap(
                b[keep], s[keep], frames.shape[1:3], (c.obs_height, c.obs_width))
        out.append(mine)
    return out


class DetectorHeatmapObservation(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, model, threshold: float = 0.5):
        super().__init__(env)
        _robot(env, "DetectorHeatmapObservation")
        self.model, self.threshold = model, float(threshold)
        self.detect_s = 0.0          # time spent in the detector (for the loop's FPS)
        self.detections: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def observation(self, obs: np.ndarray) -> np.ndarray:
        out = obs.copy()[None]
        t0 = time.perf_counter()
        self.detections = write_heatmaps([self.env.unwrapped], out, self.model, self.threshold)[0]
        self.detect_s += time.perf_counter() - t0
        return out[0]


class DetectorHeatmapVector(gym.vector.VectorObservationWrapper):
    """Every sub-env's heat map from the detector, for a ``SyncVectorEnv`` of Robot-v0 (the
    sub-envs' frames must be readable in this process: ``env.vectorization: sync``)."""

    def __init__(self, env: gym.vector.VectorEnv, model, threshold: float = 0.5):
        super().__init__(env)
        subs = getattr(env.unwrapped, "envs", None)
        if not isinstance(env.unwrapped, gym.vector.SyncVectorEnv) or not subs:
            raise PixelpilotError("the detector in the training loop needs env.vectorization: sync "
                                  "(it reads every sub-env's camera frames); set env.vectorization: sync")
        self.bases = [_robot(e, "DetectorHeatmapVector") for e in subs]
        self.model, self.threshold = model, float(threshold)
        self.detect_s = 0.0

    def observations(self, observations: np.ndarray) -> np.ndarray:
        out = np.array(observations, copy=True)
        t0 = time.perf_counter()
        write_heatmaps(self.bases, out, self.model, self.threshold)
        self.detect_s += time.perf_counter() - t0
        return out


__all__ = ["DetectorHeatmapObservation", "DetectorHeatmapVector", "write_heatmaps"]
