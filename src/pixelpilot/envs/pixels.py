"""``RenderedObservation``: any env that renders ``rgb_array`` frames as a pixel env, for the configs'
``env.wrappers`` (``pixelpilot.envs.pixels:RenderedObservation``), e.g. CartPole seen from its picture.

The observation becomes the rendered frame, shrunk to ``size`` x ``size`` by area averaging (thin
parts such as a pole stay visible as grey, where nearest-neighbour would drop them), grey or RGB,
uint8 (C, H, W) as every pixelpilot network takes. The env's own state is no longer observed; the
reward and the ends are the env's. Stack frames with ``replay.frame_stack`` where motion matters.
"""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError


class RenderedObservation(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, size: int = 48, grey: bool = True):
        super().__init__(env)
        if env.render_mode != "rgb_array":
            raise PixelpilotError(f"RenderedObservation draws env.render(); {env.spec.id if env.spec else env} was made "
                                  f"with render_mode={env.render_mode!r}: add render_mode: rgb_array to env.kwargs")
        if size < 8:
            raise PixelpilotError(f"RenderedObservation: size={size} is too small to see anything; use >= 8")
        self.size, self.grey = int(size), bool(grey)
        self.observation_space = gym.spaces.Box(0, 255, (1 if grey else 3, self.size, self.size), np.uint8)

    def observation(self, observation) -> np.ndarray:
        frame = cv2.resize(self.env.render(), (self.size, self.size), interpolation=cv2.INTER_AREA)
        if self.grey:
            return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)[None]
        return np.ascontiguousarray(frame.transpose(2, 0, 1))


__all__ = ["RenderedObservation"]
