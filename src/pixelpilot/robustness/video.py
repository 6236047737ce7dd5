"""Attack videos: the clean and the attacked episode on the same seed, side by side, one MP4 each.

Both episodes play in one lockstep rollout (slot 0 clean, slot 1 attacked, both reset with the same
seed), so every frame of the video shows the same step of each (an episode of T steps: T frames). The attacked half shows what the
agent saw, the perturbation (|attacked - true reading|, stretched to the full grey range and labelled
with the stretch, so a 4/255 PGD budget is visible) and the world's view; the true reading comes from
a tap wrapped inside the attack. An episode that ends first keeps its last frame.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core.actuators import action_names
from pixelpilot.core.metrics import declared_metrics
from pixelpilot.evaluation.record import PANEL_HEIGHT, env_fps, human_view, make_video_env, status_lines
from pixelpilot.evaluation.rollout import epsilon_greedy, rollout
from pixelpilot.reporting.video import Mp4Writer, compose, panel, sensor_panels, side_by_side
from pixelpilot.robustness.play import Attacker, _Traces
from pixelpilot.robustness.spec import AttackSpec
from pixelpilot.robustness.wrappers import make_attacked_env

VIDEO_ATTACKS = 3  # the default grid's videos: its three most damaging attacks


class TrueReading(gym.Wrapper):
    """Keeps the env's own last observation (the attack wrapped around it changes what the agent sees)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.last: Any = None

    def reset(self, **kwargs):
        self.last, info = self.env.reset(**kwargs)
        return self.last, info

    def step(self, action):
        self.last, *rest = self.env.step(action)
        return (self.last, *rest)


def perturbation_panels(seen: Any, true: Any, height: int) -> list[np.ndarray]:
    """|seen - true| of each image sensor, stretched so its largest difference is white."""
    pairs = seen.items() if isinstance(seen, dict) else [("sensor", seen)]
    out = []
    for key, x in pairs:
        t = true[key] if isinstance(true, dict) else true
        x, t = np.asarray(x), np.asarray(t)
        if x.dtype != np.uint8 or x.ndim != 3:
            continue
        d = np.abs(x.astype(np.int16) - t.astype(np.int16))
        peak = int(d.max())
        gain = 255.0 / peak if peak else 1.0
        out.append(panel(np.clip(d * gain, 0, 255).astype(np.uint8), height,
                         f"|{key} - true| x{gain:.0f}" if peak else f"{key}: untouched"))
    return out


class _PairRecorder:
    """Rollout callback composing slot 0 (clean) and slot 1 (attacked) into one MP4."""

    def __init__(self, envs: list[gym.Env], tap: TrueReading, spec: AttackSpec, path: Path, fps: float,
                 height: int = PANEL_HEIGHT):
        self.envs, self.tap, self.spec, self.height = envs, tap, spec, height
        self.names = action_names(envs[0])
        self.writer = Mp4Writer(path, fps)
        self.halves: dict[int, np.ndarray] = {}
        self.returns = [0.0, 0.0]
        self.steps = [0, 0]
        self.round: list[int] = [0, 1]
        self.declared = declared_metrics(envs[0])
        self.views: dict[int, np.ndarray | None] = {}
        self.true: Any = None

    def _half(self, slot: int, seen: Any, lines: list[str]) -> np.ndarray:
        panels = sensor_panels(seen, self.height)
        if slot == 1:
            panels += perturbation_panels(seen, self.true, self.height)
        view = self.views.get(slot)
        if view is not None:
            panels.append(panel(view, self.height, "view", chw=False))
        return compose(panels, lines)

    def _label(self, slot: int) -> str:
        return "clean" if slot == 0 else f"attacked: {self.spec.text}"

    def transform(self, slots: list[int], batch: Any) -> Any:
        """Before the step: the live slots, their views and the attacked slot's true reading."""
        self.round = list(slots)
        self.views.update({s: human_view(self.envs[s]) for s in slots})
        self.true = self.tap.last
        return batch

    def on_step(self, slot: int, episode: int, seen: Any, action: int, reward: float, info: dict) -> None:
        self.returns[slot] += reward
        self.steps[slot] += 1
        name = self.names[action] if 0 <= action < len(self.names) else str(action)
        head, metrics = status_lines(self.steps[slot], name, reward, self.returns[slot], info, self.declared)
        flag = "  ATTACK ON" if info.get("attack_active") else ""
        self.halves[slot] = self._half(slot, seen, [f"{self._label(slot)}{flag}  {head}", metrics])
        if slot == self.round[-1] and len(self.halves) == 2:
            self.writer.write(side_by_side(self.halves[0], self.halves[1]))


def video_name(spec: AttackSpec, seed: int) -> str:
    return f"{re.sub(r'[^A-Za-z0-9]+', '_', spec.text).strip('_')}_seed{seed}"


def attack_videos(policy, env_cfg, specs: list[AttackSpec], attackers: dict, seeds: list[int], epsilon: float,
                  out: Path) -> list[dict]:
    """For each attack and seed: OUT/<attack>_seed<seed>.mp4 (and .gif); returns what was written."""
    written = []
    for spec in specs:
        for seed in seeds:
            tap = TrueReading(make_video_env(env_cfg))
            envs = [make_video_env(env_cfg),
                    make_attacked_env(tap, spec, attacker=attackers.get(spec.text), defer=True)]
            traces = _Traces(2, 0, False)
            rec = _PairRecorder(envs, tap, spec, Path(out) / f"{video_name(spec, seed)}.mp4", env_fps(envs[0]))
            # the attacker reads traces.active_now (this step's reading attacked or not) before the recorder
            callbacks: list[Any] = [traces, rec]
            if spec.text in attackers:
                callbacks.insert(0, Attacker(attackers[spec.text], traces))
            try:
                ep = rollout(envs, epsilon_greedy(policy, epsilon, np.random.default_rng(seed)), [seed, seed],
                             callbacks)
                mp4 = rec.writer.close()
            except BaseException:
                rec.writer.abort()
                raise
            finally:
                for e in envs:
                    e.close()
            gif = rec.writer.write_gif(mp4.with_suffix(".gif"))
            written.append({"attack": spec.text, "seed": seed, "mp4": mp4.name, "gif": gif.name if gif else None,
                            "frames": rec.writer.frames, "clean_return": float(ep.returns[0]),
                            "attacked_return": float(ep.returns[1])})
    return written


__all__ = ["TrueReading", "VIDEO_ATTACKS", "attack_videos", "perturbation_panels", "video_name"]
