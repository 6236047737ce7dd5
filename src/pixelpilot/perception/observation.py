"""``DetectorHeatmapObservation``: the trained detector as the DQN's sensor front end.

Wraps ``pixelpilot/RobotDrive-v0`` (made with ``detection_channel=True``) and replaces the heat map
channel, which the env fills from the segmentation render (a perfect detector), with the boxes of
a trained detector on the same front-camera frames (YUV, full camera resolution), each box filled
with its score where the score passes ``threshold``. The observation space is unchanged, so a DQN
trained on either heat map plays with the other.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.perception.detector import predict
from pixelpilot.worlds.robot.env import RobotDriveEnv
from pixelpilot.worlds.robot.rig import box_heatmap, rgb_to_yuv


class DetectorHeatmapObservation(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, model, threshold: float = 0.5):
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, RobotDriveEnv) or not base.cfg.detection_channel:
            raise PixelpilotError("DetectorHeatmapObservation needs pixelpilot/RobotDrive-v0 with "
                                  "detection_channel=true; set env.kwargs.detection_channel: true")
        self.model, self.threshold = model, float(threshold)
        self.detect_s = 0.0          # time spent in the detector (for the loop's FPS)
        self.detections: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def observation(self, obs: np.ndarray) -> np.ndarray:
        base: RobotDriveEnv = self.env.unwrapped
        c = base.cfg
        frames = np.stack([rgb_to_yuv(f) for f in base.front_rgb])
        t0 = time.perf_counter()
        boxes, scores, labels = predict(self.model, frames)
        self.detect_s += time.perf_counter() - t0
        self.detections = list(zip(boxes, scores, labels, strict=True))
        out = obs.copy()
        for j, (b, s, _) in enumerate(self.detections):
            keep = s >= self.threshold
            out[3, :, j * c.obs_width:(j + 1) * c.obs_width] = box_heatmap(
                b[keep], s[keep], frames.shape[1:3], (c.obs_height, c.obs_width))
        return out


__all__ = ["DetectorHeatmapObservation"]
