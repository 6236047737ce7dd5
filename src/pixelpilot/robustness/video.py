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
from pixelpilot.evaluation.record import PANEL_HEIGHT, as_numpy, env_fps, human_view, make_video_env, status_lines
from pixelpilot.evaluation.rollout import epsilon_greedy, rollout
from pixelpilot.reporting.video import FrameWorker, perturbation_panels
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


class _PairRecorder:
    """Rollout callback: slot 0 (clean) and slot 1 (attacked) as one MP4, drawn by a FrameWorker."""

    def __init__(self, envs: list[gym.Env], tap: TrueReading, spec: AttackSpec, worker: FrameWorker, path: Path,
                 fps: float):
        self.envs, self.tap, self.spec, self.worker = envs, tap, spec, worker
        self.key = worker.open(path, fps)
        self.names = action_names(envs[0])
        self.halves: dict[int, tuple] = {}  # slot -> what its half of the frame is drawn from
        self.returns = [0.0, 0.0]
        self.steps = [0, 0]
        self.round: list[int] = [0, 1]
        self.declared = declared_metrics(envs[0])
        self.views: dict[int, np.ndarray | None] = {}
        self.true: Any = None

    def _label(self, slot: int) -> str:
        return "clean" if slot == 0 else f"attacked: {self.spec.text}"

    def transform(self, slots: list[int], batch: Any) -> Any:
        """Before the step: the live slots, their views and the attacked slot's true reading."""
        self.round = list(slots)
        self.views.update({s: human_view(self.envs[s]) for s in slots})
        self.true = as_numpy(self.tap.last)
        return batch

    def on_step(self, slot: int, episode: int, seen: Any, action: int, reward: float, info: dict) -> None:
        self.returns[slot] += reward
        self.steps[slot] += 1
        name = self.names[action] if 0 <= action < len(self.names) else str(action)
        head, metrics = status_lines(self.steps[slot], name, reward, self.returns[slot], info, self.declared)
        flag = "  ATTACK ON" if info.get("attack_active") else ""
        half = (as_numpy(seen), [f"{self._label(slot)}{flag}  {head}", metrics], self.views.get(slot))
        self.halves[slot] = half if slot == 0 else (*half, self.true)
        if slot == self.round[-1] and len(self.halves) == 2:  # an episode that ended keeps its last half
            self.worker.frame(self.key, "attack", self.halves[0], self.halves[1], PANEL_HEIGHT)


def video_name(spec: AttackSpec, seed: int) -> str:
    return f"{re.sub(r'[^A-Za-z0-9]+', '_', spec.text).strip('_')}_seed{seed}"


def _attack_video(policy, env_cfg, spec: AttackSpec, attackers: dict, seed: int, epsilon: float, out: Path,
                  worker: FrameWorker) -> dict:
    """One attack's clean and attacked episode on ``seed``, handed to ``worker`` (closed, not waited for)."""
    tap = TrueReading(make_video_env(env_cfg))
    envs = [make_video_env(env_cfg), make_attacked_env(tap, spec, attacker=attackers.get(spec.text), defer=True)]
    traces = _Traces(2, 0, False)
    rec = _PairRecorder(envs, tap, spec, worker, Path(out) / f"{video_name(spec, seed)}.mp4", env_fps(envs[0]))
    # the attacker reads traces.active_now (this step's reading attacked or not) before the recorder
    callbacks: list[Any] = [traces, rec]
    if spec.text in attackers:
        callbacks.insert(0, Attacker(attackers[spec.text], traces))
    try:
        ep = rollout(envs, epsilon_greedy(policy, epsilon, np.random.default_rng(seed)), [seed, seed], callbacks)
    except BaseException:
        worker.abort(rec.key)
        raise
    finally:
        for e in envs:
            e.close()
    worker.close(rec.key)
    return {"attack": spec.text, "seed": seed, "key": rec.key, "clean_return": float(ep.returns[0]),
            "attacked_return": float(ep.returns[1])}


def attack_videos(policy, env_cfg, specs: list[AttackSpec], attackers: dict, seeds: list[int], epsilon: float,
                  out: Path) -> list[dict]:
    """For each attack and seed: OUT/<attack>_seed<seed>.mp4 (and .gif); returns what was written."""
    written, worker = [], FrameWorker()
    try:
        for spec in specs:
            for seed in seeds:
                written.append(_attack_video(policy, env_cfg, spec, attackers, seed, epsilon, out, worker))
        done = worker.results()
    finally:
        worker.shutdown()
    for v in written:
        r = done[v.pop("key")]
        v.update(mp4=Path(r["mp4"]).name, gif=Path(r["gif"]).name if r["gif"] else None, frames=r["frames"])
    return written


__all__ = ["TrueReading", "VIDEO_ATTACKS", "attack_videos", "perturbation_panels", "video_name"]
