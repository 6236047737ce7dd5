"""The evaluation of ``pixelpilot run active-shooting``: DRL, stay and the scripted controller on the
same seeded episodes of each split, played by the rollout engine.

Episode i of a split is reset with ``eval_seed + i`` for every policy, so the three fly from the same
start poses towards the same person (the env draws person, headings and start offset from the seed).
The stay and scripted policies read the env's ground truth (they ignore the pixels, so their episodes
run with the camera off: ~0.1 ms a step instead of a render, same episodes; the report's frames are
drawn on demand). A :class:`Recorder` callback keeps what the report draws: the first and last
frame of the first episode of each person, and the drone's path (in the person's frame) of the first
few episodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.envs import make_env
from pixelpilot.evaluation.rollout import Episodes, rollout
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.tasks.active_shooting.config import ActiveShootingTaskConfig, split_env
from pixelpilot.worlds.drone.baselines import ScriptedController, stay_policy

POLICIES = ("drl", "stay", "scripted")


def person_frame(truth, pos: np.ndarray) -> tuple[float, float, float]:
    """``pos`` relative to the target viewpoint fp: (along the face normal, away from the face; across,
    to the person's left; up), metres."""
    n = truth.normal
    across = np.array([-n[1], n[0], 0.0])
    v = np.asarray(pos) - truth.target
    return float(v @ n), float(v @ across), float(v[2])


@dataclass
class Recorder:
    """Rollout callback: first/last frames per person and top-down paths of the first episodes."""

    envs: list
    paths_for: int = 8
    frames: dict[str, dict] = field(default_factory=dict)   # person -> {episode, first, last, d}
    paths: dict[int, list] = field(default_factory=dict)    # episode -> [(along, across, up, yaw rel)]
    _truth: dict[int, object] = field(default_factory=dict)

    def _pose(self, slot: int, episode: int) -> None:
        t = self.envs[slot].unwrapped.ground_truth()
        if episode not in self._truth:
            self._truth[episode] = t
        ref = self._truth[episode]
        face_yaw = float(np.arctan2(-ref.normal[1], -ref.normal[0]))   # the yaw that looks at the face
        rel = float(np.angle(np.exp(1j * (t.yaw - face_yaw))))
        self.paths[episode].append((*person_frame(ref, t.position), rel))

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        person = info["person"]
        if person not in self.frames:
            self.frames[person] = {"episode": episode, "first": self.envs[slot].unwrapped.render(),
                                   "d0": float(info["distance_error"])}
        if episode < self.paths_for:
            self.paths[episode] = []
            self._pose(slot, episode)

    def on_step(self, slot: int, episode: int, seen, action: int, reward: float, info: dict) -> None:
        if episode in self.paths:
            self._pose(slot, episode)

    def on_end(self, slot: int, episode: int, info: dict) -> None:
        entry = self.frames.get(info["person"])
        if entry is not None and entry["episode"] == episode:
            entry["last"] = self.envs[slot].unwrapped.render()
            entry["d"] = float(info["distance_error"])
            entry["theta"] = float(info["angle_error"])


def split_metrics(ep: Episodes, max_steps: int) -> dict:
    """Paper Table 2's figures (and more) of one policy on one split."""
    r = ep.returns
    lo, hi = bootstrap_ci(r)
    d = np.array([m.get("mean_distance_error", np.nan) for m in ep.metrics])
    dlo, dhi = bootstrap_ci(d)
    person = np.array([i["person"] for i in ep.final_infos])
    ended_early = ep.lengths < max_steps   # terminated: d > d2, theta > theta2, face lost or a collision
    return {
        "episodes": int(r.size),
        "mean_distance_error": float(ep.summary.get("mean_distance_error", np.nan)),
        "distance_error_ci95": [dlo, dhi],
        "mean_angle_error": float(ep.summary.get("mean_angle_error", np.nan)),
        "mean_reward": float(r.mean()), "reward_ci95": [lo, hi],
        "success_rate": float(ep.summary.get("success_rate", 0.0)),
        "collision_rate": float(ep.summary.get("collision_rate", 0.0)),
        "failure_rate": float(ended_early.mean()),
        "mean_steps": float(ep.lengths.mean()),
        "action_distribution": ep.action_distribution(9).tolist(),
        "per_person_distance_error": {str(p): float(d[person == p].mean()) for p in sorted(set(person))},
    }


def evaluate_policies(cfg: RunConfig, task: ActiveShootingTaskConfig, policy, say=print) -> tuple[dict, dict]:
    """Metrics ``{policy: {split: {...}}}`` and recorders ``{policy: {split: Recorder}}``."""
    seeds = [task.eval_seed + i for i in range(task.eval_episodes)]
    metrics: dict = {p: {} for p in POLICIES}
    recorders: dict = {p: {} for p in POLICIES}
    for split in task.eval_splits:
        env_cfg = split_env(cfg.env, split)
        envs = [make_env(env_cfg, evaluation=True) for _ in range(min(task.eval_num_envs, len(seeds)))]
        try:
            settings = envs[0].unwrapped.settings
            scripted = ScriptedController(settings, task.scripted_angle_weight, task.scripted_margin)
            actors = {
                "drl": lambda batch, slots, infos: policy.act(batch),
                "stay": lambda batch, slots, infos: np.array(
                    [stay_policy(envs[s].unwrapped.ground_truth()) for s in slots]),
                "scripted": lambda batch, slots, infos: np.array(
                    [scripted(envs[s].unwrapped.ground_truth()) for s in slots]),
            }
            for name in POLICIES:
                rec = Recorder(envs, paths_for=task.trajectory_episodes)
                for e in envs:   # stay and scripted read the ground truth: no camera frames to render
                    e.unwrapped.camera_on = name == "drl"
                ep = rollout(envs, actors[name], seeds, [rec])
                metrics[name][split] = split_metrics(ep, settings.max_steps)
                metrics[name][split]["seconds"] = round(ep.seconds, 1)
                recorders[name][split] = rec
                m = metrics[name][split]
                say(f"{split} people, {name}: distance error {m['mean_distance_error']:.3f} m, angle error "
                    f"{m['mean_angle_error']:.3f} rad, success {m['success_rate']:.3f}, reward "
                    f"{m['mean_reward']:.0f} ({ep.seconds:.0f} s)")
        finally:
            for e in envs:
                e.close()
    return metrics, recorders


__all__ = ["POLICIES", "Recorder", "evaluate_policies", "person_frame", "split_metrics"]
