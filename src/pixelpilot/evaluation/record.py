"""Episode videos of an evaluation: a rollout callback that writes one H.264 MP4 (and a GIF) per episode.

Each frame shows every sensor the agent sees (what it acted on), beside the world's own view for a
person: a view the world already drew this step where it has one (``video_view()``: the drone's
200 px render its face view is cut from), else its third-person or top-down camera
(``render_overview()``, a second render per step), else ``env.render()`` of an env made with
``render_mode="rgb_array"`` (the driving and robot worlds' chase camera); a view that is one of the
sensors pixel for pixel (the illumination camera, the navigation grid: what those agents see) is
shown once, as that sensor. Below them the step, the action's name, the reward, the return so far
and the world's declared metrics on that step.
A frame is one agent step: the reading the agent acted on and the world's view at that moment (drawn
before the step), the action it chose and what the step gave; an episode of T steps gives T frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.config import EnvConfig
from pixelpilot.core.actuators import action_names
from pixelpilot.core.metrics import InfoMetric, declared_metrics
from pixelpilot.envs import make_env
from pixelpilot.reporting.video import FrameWorker, episode_frame

PANEL_HEIGHT = 192  # the default size: sensors (32-84 px) scaled up by whole-ish factors, a view beside them


def make_video_env(cfg: EnvConfig) -> gym.Env:
    """The evaluation env with ``render_mode="rgb_array"`` where it takes one (else as it is)."""
    try:
        return make_env(cfg, evaluation=True, render_mode="rgb_array")
    except Exception:  # noqa: BLE001  (an env without render_mode: record its sensors only)
        return make_env(cfg, evaluation=True)


def human_view(env: gym.Env) -> np.ndarray | None:
    """The world's view for a person (module docstring), HWC uint8, or None: first a view the world
    already has this step (``video_view()``, e.g. the drone's full-size render its face view is cut
    from: no second render per step), then its outside camera, then its render."""
    base = env.unwrapped
    for name in ("video_view", "render_overview"):
        fn = getattr(base, name, None)
        view = fn() if callable(fn) else None
        if view is not None:
            return view
    if getattr(env, "render_mode", None) == "rgb_array" or getattr(base, "render_mode", None) == "rgb_array":
        view = env.render()
        return None if view is None else np.asarray(view)
    return None


def _fmt(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def status_lines(step: int, name: str, reward: float | None, ret: float, info: dict,
                 declared: tuple[InfoMetric, ...]) -> list[str]:
    head = f"step {step}" + ("" if reward is None else f"  action {name}  reward {reward:.3g}  return {ret:.3g}")
    metrics = "  ".join(f"{m.name} {_fmt(info[m.key])}" for m in declared if m.key in info)
    return [head, metrics]


def as_numpy(seen: Any) -> Any:
    """A reading as numpy (the frame worker has no torch)."""
    return {k: np.asarray(v) for k, v in seen.items()} if isinstance(seen, dict) else np.asarray(seen)


def shows_a_sensor(view: np.ndarray, seen: Any) -> bool:
    """Whether the world's view is one of the agent's image sensors, pixel for pixel (the illumination
    camera's render is the very image the agent sees): a video then shows it once."""
    for x in (seen.values() if isinstance(seen, dict) else [seen]):
        x = np.asarray(x)
        if x.ndim == 3 and x.shape[1:] == view.shape[:2] and x.shape[0] == view.shape[2] \
                and np.array_equal(x.transpose(1, 2, 0), view):
            return True
    return False


@dataclass
class _Take:
    key: int
    seed: int
    ret: float = 0.0
    steps: int = 0
    view: np.ndarray | None = None
    view_is_sensor: bool = False  # decided on the first frame (shows_a_sensor): no view drawn after it


@dataclass
class EpisodeVideos:
    """Rollout callback: records episodes ``0..count-1`` of the rollout into ``out``
    (``episode_<seed>.mp4`` and ``.gif``); after :meth:`finish`, ``written`` lists (seed, mp4, gif,
    frames, return). The frames are drawn and encoded by a :class:`FrameWorker` beside the rollout."""

    envs: list[gym.Env]
    seeds: list[int]
    count: int
    out: Path
    action_names: list[str]
    fps: float = 10.0
    height: int = PANEL_HEIGHT
    written: list[dict] = field(default_factory=list)
    _takes: dict[int, _Take] = field(default_factory=dict)
    _slot_take: dict[int, int] = field(default_factory=dict)
    _closed: list[_Take] = field(default_factory=list)
    declared: tuple[InfoMetric, ...] = ()
    worker: FrameWorker = field(default_factory=FrameWorker)

    def __post_init__(self):
        self.out = Path(self.out)
        self.declared = declared_metrics(self.envs[0])

    def _name(self, a: int) -> str:
        return self.action_names[a] if 0 <= a < len(self.action_names) else str(a)

    def on_reset(self, slot: int, episode: int, obs: Any, info: dict) -> None:
        self._slot_take[slot] = episode
        if episode >= self.count:
            return
        key = self.worker.open(self.out / f"episode_{self.seeds[episode]}.mp4", self.fps)
        self._takes[episode] = _Take(key, self.seeds[episode])

    def transform(self, slots: list[int], batch: Any) -> Any:
        for s in slots:  # the view the agent's reading belongs to: before the step
            take = self._takes.get(self._slot_take.get(s, -1))
            if take is not None and not take.view_is_sensor:
                take.view = human_view(self.envs[s])
        return batch

    def on_step(self, slot: int, episode: int, seen: Any, action: int, reward: float, info: dict) -> None:
        take = self._takes.get(episode)
        if take is None:
            return
        take.ret += reward
        take.steps += 1
        if take.steps == 1 and take.view is not None and shows_a_sensor(take.view, seen):
            take.view_is_sensor, take.view = True, None
        lines = status_lines(take.steps, self._name(action), reward, take.ret, info, self.declared)
        self.worker.frame(take.key, "episode", as_numpy(seen), take.view, lines, self.height)

    def on_end(self, slot: int, episode: int, info: dict) -> None:
        take = self._takes.pop(episode, None)
        if take is not None:
            self.worker.close(take.key)
            self._closed.append(take)

    def finish(self) -> list[dict]:
        """Wait for the videos of the episodes that ended; ``written``, in seed order."""
        try:
            done = self.worker.results()
        finally:
            self.worker.shutdown()
        for take in self._closed:
            r = done[take.key]
            self.written.append({"seed": take.seed, "mp4": Path(r["mp4"]).name,
                                 "gif": Path(r["gif"]).name if r["gif"] else None, "frames": r["frames"],
                                 "return": take.ret})
        self.written.sort(key=lambda v: v["seed"])
        return self.written


@dataclass
class VideoRequest:
    """Videos asked of a rollout that is played anyway (a task's own evaluation): its first ``count``
    episodes into ``out``. :meth:`recorder` makes the rollout's callback (it only watches: the episodes
    are those played without it), :meth:`finish` waits for the files; ``videos`` stays None until a
    rollout took the request."""

    count: int
    out: Path
    videos: EpisodeVideos | None = None

    def recorder(self, envs: list[gym.Env], seeds: list[int]) -> EpisodeVideos:
        worker = FrameWorker().start()  # it starts while the first steps are played
        self.videos = EpisodeVideos(envs, seeds, min(self.count, len(seeds)), Path(self.out), action_names(envs[0]),
                                    env_fps(envs[0]), worker=worker)
        return self.videos

    def finish(self) -> list[dict]:
        """What was written (seed order), once on disk; [] if no rollout took the request."""
        return [] if self.videos is None else self.videos.finish()

    def abort(self) -> None:
        """Drop what is not finished (a failed evaluation) and end the worker."""
        if self.videos is not None:
            self.videos.worker.shutdown()


def env_fps(env: gym.Env) -> float:
    """The world's decision rate, at least 10 frames a second (illumination decides twice a second: its
    500-step episode plays in 50 s rather than four minutes)."""
    fps = (getattr(env.unwrapped, "metadata", None) or {}).get("render_fps")
    return max(float(fps or 0.0), 10.0)


__all__ = ["EpisodeVideos", "PANEL_HEIGHT", "VideoRequest", "as_numpy", "env_fps", "episode_frame", "human_view",
           "make_video_env", "shows_a_sensor", "status_lines"]
