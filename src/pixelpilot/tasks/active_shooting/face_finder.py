"""The drone's face detector and the face view it hands the DQN (paper 002 with paper 003's order:
a detector first, then the controller on what it found).

``ActiveShooting-v0`` with ``face_view`` > 0 observes ``{"frame", "face"}``, the ``face`` crop cut
around the face's true place (a perfect detector: what the DQN trains on). Here the place comes from
a detector instead:

* **data** (:func:`render_face_frames`): the drone camera's frames (the ``frame`` the agent sees, the
  env's ``size``) along the scripted controller's paths with a share of random actions, labelled
  with every face turned toward the camera (:meth:`DroneWorld.face_boxes`, one class), drawn from
  the training people only;
* **detector**: torchvision's Faster R-CNN of :mod:`pixelpilot.perception.detector` (``small``: its
  stride-4 features and 6-48 px anchors fit faces of 10-30 px in an 84 px frame), trained from scratch;
* **view** (:class:`DetectedFaceViews`, a rollout callback for envs in lockstep; :class:`DetectedFaceView`,
  a wrapper of one env): each frame goes through the detector; of the faces scoring
  ``threshold`` or more the one nearest the face followed so far (at an episode's start, the one
  nearest the frame's centre: the drone starts pointing at its person) is the face; its box centre,
  scaled to the ``face_view_source`` render, centres the crop. No face found: the crop stays where
  it was. With ``face_range`` the env's ``range`` (a rangefinder aimed at the view's centre) is read
  again along the ray through the found centre. With a face refiner (:mod:`.face_refiner`) the
  centre of each find is corrected on the source render's crop around it first. The views record the crop centre's error
  against the true face, in source pixels.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.perception.detector import predict
from pixelpilot.tasks.active_shooting.face_refiner import crop_offset, refine
from pixelpilot.worlds.active_shooting.baselines import ScriptedController
from pixelpilot.worlds.active_shooting.camera import crop_around
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

FACE = 1   # the detector's one class (0 is torchvision's background)


@dataclass
class FaceFrames:
    images: np.ndarray             # (N, H, W, 3) uint8 RGB, the agent's frame
    boxes: list[np.ndarray]        # per image (n, 4) float32 faces turned toward the camera
    labels: list[np.ndarray]       # per image (n,) int64, all FACE
    targets: np.ndarray            # (N, 2) the episode's person's face centre in the source render (col, row)
    people: np.ndarray             # (N,) whose episode the frame is from

    def __len__(self) -> int:
        return len(self.images)


def render_face_frames(env_kwargs: dict, frames: int, seed: int = 0, p_random: float = 0.5,
                       max_steps: int = 60) -> FaceFrames:
    """``frames`` labelled frames of ``ActiveShooting-v0`` (``env_kwargs``, its face view on) along the
    scripted controller's paths, each step a random action with probability ``p_random``, episodes
    cut at ``max_steps`` steps (approaches, not held shots, make most of the frames)."""
    env = ActiveShootingEnv(**{**env_kwargs, "max_steps": max_steps, "shaping": 0.0, "shaping_angle": 0.0})
    if not env.settings.face_view:
        env.close()
        raise PixelpilotError("the face detector's data needs the face view; set env.kwargs.face_view (e.g. 64)")
    ctrl, rng, s = ScriptedController(env.settings), np.random.default_rng(seed), env.settings
    imgs, boxes, labels, targets, people = [], [], [], [], []
    try:
        obs, _ = env.reset(seed=seed)
        episode = 0
        while len(imgs) < frames:
            slot = env._slot
            b, _ = env.world.face_boxes(slot, s.size)
            imgs.append(obs["frame"].transpose(1, 2, 0))
            boxes.append(b)
            labels.append(np.full(len(b), FACE, np.int64))
            targets.append(env.world.face_pixel(slot))
            people.append(slot.person)
            a = ctrl(env.ground_truth()) if rng.random() >= p_random else int(rng.integers(9))
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                episode += 1
                obs, _ = env.reset(seed=seed + 1000 * episode + 1)
    finally:
        env.close()
    return FaceFrames(np.stack(imgs), boxes, labels, np.array(targets, np.float64), np.array(people))


def box_centres(boxes: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(k, 2) centres (column, row) of [x0, y0, x1, y1] boxes, times ``scale``. Pure."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2], axis=1) * scale


def pick_face(centres: np.ndarray, previous: tuple[float, float] | None, middle: float
              ) -> tuple[float, float] | None:
    """The detected centre (k, 2) nearest ``previous`` (or the frame's middle when there is none);
    None when nothing was detected. Pure."""
    if len(centres) == 0:
        return None
    ref = np.array(previous if previous is not None else (middle, middle))
    best = int(np.argmin(((centres - ref) ** 2).sum(axis=1)))
    return float(centres[best, 0]), float(centres[best, 1])


class DetectedFaceViews:
    """The face view from a trained face detector instead of the ground truth (module docstring), for
    a list of ``ActiveShooting-v0`` envs with ``face_view`` > 0 played in lockstep: a rollout callback
    (:func:`pixelpilot.evaluation.rollout.rollout`) whose ``transform`` runs the detector once on the
    frames of every live env (one batched forward pass, ~1.4x less time a frame than one by one) and
    swaps each ``face`` for the crop around what it found. The envs' own observations keep the true
    crop; the agent acts on these. Records, over every view it made, the crop centre's distance to
    the true face (source px), the misses and the detector's time."""

    def __init__(self, envs, model, threshold: float = 0.5, refiner=None):
        bases = [e.unwrapped for e in envs]
        if not bases or not all(isinstance(b, ActiveShootingEnv) and b.settings.face_view for b in bases):
            raise PixelpilotError("the detected face view needs pixelpilot/ActiveShooting-v0 with face_view > 0; "
                                  "set env.kwargs.face_view (e.g. 64)")
        self.bases, self.model, self.threshold, self.refiner = bases, model, float(threshold), refiner
        s = bases[0].settings
        self.scale, self.middle, self.side = s.face_view_source / s.size, s.face_view_source / 2, s.face_view
        self.centres: list[tuple[float, float] | None] = [None] * len(bases)   # per env, the face followed
        self.detect_s = 0.0                # seconds in the detector and the refiner
        self.errors: list[float] = []      # crop centre to the true face, source px, per view
        self.detector_errors: list[float] = []   # the same for the detector's own centre (refiner or not)
        self.misses = 0                    # views where no face passed the threshold

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        self.centres[slot] = None

    def views(self, slots: list[int], frames: np.ndarray) -> list[np.ndarray | None]:
        """The face crops (C, side, side) of envs ``slots`` from their agent frames (k, 3, H, W) uint8;
        None for an env whose camera is off."""
        on = [j for j, s in enumerate(slots) if self.bases[s].camera_on]
        out: list[np.ndarray | None] = [None] * len(slots)
        if not on:
            return out
        t0 = time.perf_counter()
        boxes, scores, _ = predict(self.model, np.asarray(frames)[on].transpose(0, 2, 3, 1), batch_size=len(on))
        self.detect_s += time.perf_counter() - t0
        found_at: dict[int, tuple[float, float]] = {}
        for j, b, sc in zip(on, boxes, scores, strict=True):
            slot = slots[j]
            found = pick_face(box_centres(b[sc >= self.threshold], self.scale), self.centres[slot], self.middle)
            if found is None:
                self.misses += 1
                self.centres[slot] = self.centres[slot] or (self.middle, self.middle)
            else:
                found_at[j] = self.centres[slot] = found
        if self.refiner is not None and found_at:   # one batched pass over the crops around the finds
            self.centres_refined(slots, found_at)
        for j in on:
            slot, base = slots[j], self.bases[slots[j]]
            true = base.world.face_pixel(base._slot)
            c = self.centres[slot]
            self.errors.append(math.hypot(c[0] - true[0], c[1] - true[1]))
            d = found_at.get(j, c)
            self.detector_errors.append(math.hypot(d[0] - true[0], d[1] - true[1]))
            out[j] = crop_around(base.source_frame, c, self.side)
        return out

    def centres_refined(self, slots: list[int], found_at: dict[int, tuple[float, float]]) -> None:
        """The face refiner (pixelpilot.tasks.active_shooting.face_refiner) on the crops around the detector's
        finds: each centre becomes the crop's middle plus the offset it reads."""
        js = sorted(found_at)
        crops, middles = [], []
        for j in js:
            src = self.bases[slots[j]].source_frame
            (c0, r0), _ = crop_offset(found_at[j], found_at[j], self.side, src.shape[2], src.shape[1])
            crops.append(src[:, r0:r0 + self.side, c0:c0 + self.side])
            middles.append((c0 + self.side / 2, r0 + self.side / 2))
        t0 = time.perf_counter()
        offsets = refine(self.refiner, np.stack(crops))
        self.detect_s += time.perf_counter() - t0
        for j, m, o in zip(js, middles, offsets, strict=True):
            self.centres[slots[j]] = (m[0] + float(o[0]), m[1] + float(o[1]))

    def transform(self, slots: list[int], batch: dict) -> dict:
        crops = self.views(slots, batch["frame"])
        if all(c is None for c in crops):
            return batch
        face = np.array(batch["face"], copy=True)
        ranged = "range" in batch        # face_range: the rangefinder aims where this view looks
        reach = np.array(batch["range"], copy=True) if ranged else None
        for j, c in enumerate(crops):
            if c is not None:
                face[j] = c
                if ranged:
                    base = self.bases[slots[j]]
                    reach[j] = base.world.range_at(base._slot, self.centres[slots[j]])
        return {**batch, "face": face, **({"range": reach} if ranged else {})}


class DetectedFaceView(gym.Wrapper):
    """:class:`DetectedFaceViews` on one env, as a wrapper (its observations are the detected view;
    the observation space is unchanged, so a DQN trained on the true face view plays with it)."""

    def __init__(self, env: gym.Env, model, threshold: float = 0.5, refiner=None):
        super().__init__(env)
        self.finder = DetectedFaceViews([env], model, threshold, refiner)

    centre = property(lambda self: self.finder.centres[0])
    errors = property(lambda self: self.finder.errors)
    misses = property(lambda self: self.finder.misses)
    detect_s = property(lambda self: self.finder.detect_s)

    def _view(self, obs: dict) -> dict:
        batch = {k: np.asarray(v)[None] for k, v in obs.items()}
        return {k: v[0] for k, v in self.finder.transform([0], batch).items()}

    def reset(self, **kwargs):
        self.finder.on_reset(0, 0, None, {})
        obs, info = self.env.reset(**kwargs)
        return self._view(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._view(obs), reward, terminated, truncated, info


__all__ = ["FACE", "DetectedFaceView", "DetectedFaceViews", "box_centres", "FaceFrames", "pick_face", "render_face_frames"]
