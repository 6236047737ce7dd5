"""Episode videos of an evaluation: a rollout callback that writes one H.264 MP4 (and a GIF) per episode.

Each frame shows every sensor the agent sees (what it acted on), beside the world's own view for a
person: its third-person or top-down camera where it has one (``render_overview()``, the drone's
outside camera), else ``env.render()`` of an env made with ``render_mode="rgb_array"`` (the driving
and robot worlds' chase camera, the navigation grid, the illumination camera); below them the step,
the action's name, the reward, the return so far and the world's declared metrics on that step.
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
from pixelpilot.core.metrics import InfoMetric, declared_metrics
from pixelpilot.envs import make_env
from pixelpilot.reporting.video import Mp4Writer, compose, panel, sensor_panels

PANEL_HEIGHT = 192  # the default size: sensors (32-84 px) scaled up by whole-ish factors, a view beside them


def make_video_env(cfg: EnvConfig) -> gym.Env:
    """The evaluation env with ``render_mode="rgb_array"`` where it takes one (else as it is)."""
    try:
        return make_env(cfg, evaluation=True, render_mode="rgb_array")
    except Exception:  # noqa: BLE001  (an env without render_mode: record its sensors only)
        return make_env(cfg, evaluation=True)


def human_view(env: gym.Env) -> np.ndarray | None:
    """The world's view for a person (module docstring), HWC uint8, or None."""
    base = env.unwrapped
    overview = getattr(base, "render_overview", None)
    if callable(overview):
        return overview()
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


def episode_frame(seen: Any, view: np.ndarray | None, lines: list[str], height: int = PANEL_HEIGHT) -> np.ndarray:
    panels = sensor_panels(seen, height)
    if view is not None:
        panels.append(panel(view, height, "view", chw=False))
    return compose(panels, lines)


@dataclass
class _Take:
    writer: Mp4Writer
    seed: int
    ret: float = 0.0
    steps: int = 0
    view: np.ndarray | None = None


@dataclass
class EpisodeVideos:
    """Rollout callback: records episodes ``0..count-1`` of the rollout into ``out``
    (``episode_<seed>.mp4`` and ``.gif``); ``written`` lists (seed, mp4, gif, frames, return)."""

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
    declared: tuple[InfoMetric, ...] = ()

    def __post_init__(self):
        self.out = Path(self.out)
        self.declared = declared_metrics(self.envs[0])

    def _name(self, a: int) -> str:
        return self.action_names[a] if 0 <= a < len(self.action_names) else str(a)

    def on_reset(self, slot: int, episode: int, obs: Any, info: dict) -> None:
        self._slot_take[slot] = episode
        if episode >= self.count:
            return
        self._takes[episode] = _Take(Mp4Writer(self.out / f"episode_{self.seeds[episode]}.mp4", self.fps),
                                     self.seeds[episode])

    def transform(self, slots: list[int], batch: Any) -> Any:
        for s in slots:  # the view the agent's reading belongs to: before the step
            take = self._takes.get(self._slot_take.get(s, -1))
            if take is not None:
                take.view = human_view(self.envs[s])
        return batch

    def on_step(self, slot: int, episode: int, seen: Any, action: int, reward: float, info: dict) -> None:
        take = self._takes.get(episode)
        if take is None:
            return
        take.ret += reward
        take.steps += 1
        lines = status_lines(take.steps, self._name(action), reward, take.ret, info, self.declared)
        take.writer.write(episode_frame(seen, take.view, lines, self.height))

    def on_end(self, slot: int, episode: int, info: dict) -> None:
        take = self._takes.pop(episode, None)
        if take is None:
            return
        mp4 = take.writer.close()
        gif = take.writer.write_gif(mp4.with_suffix(".gif"))
        self.written.append({"seed": take.seed, "mp4": mp4.name, "gif": gif.name if gif else None,
                             "frames": take.writer.frames, "return": take.ret})

    def abort(self) -> None:
        for take in self._takes.values():
            take.writer.abort()
        self._takes.clear()


def env_fps(env: gym.Env) -> float:
    """The world's decision rate, at least 10 frames a second (illumination decides twice a second: its
    500-step episode plays in 50 s rather than four minutes)."""
    fps = (getattr(env.unwrapped, "metadata", None) or {}).get("render_fps")
    return max(float(fps or 0.0), 10.0)


__all__ = ["EpisodeVideos", "PANEL_HEIGHT", "env_fps", "episode_frame", "human_view", "make_video_env",
           "status_lines"]
