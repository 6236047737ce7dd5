"""Held-out evaluation of the driving task: the DQN, the scripted lane keeper and a random policy on
the same episode seeds (so the same roads, traffic and pedestrians), through the one rollout engine.

Per episode: the return, whether it collided or left the carriageway, its mean speed, its route
completion (the furthest share of the route reached) and whether it reached the route's end; per
policy the means with 95 % bootstrap CIs over episodes. A trace callback also keeps the ego's path
of the first episodes (the top-down plot) and a few readings of the first (the frame strip).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.envs import make_env
from pixelpilot.evaluation.rollout import Episodes, epsilon_greedy, rollout
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.worlds.driving.baselines import LaneKeepingController, RandomPolicy

POLICIES = ("dqn", "lane_keeper", "random")
# the same DQN in a car with its own emergency braking (Driving-v0's aeb: the car brakes when its radar
# reads less free road on its path than it needs to stop): what a deployed driver would add
AEB_POLICY = "dqn_aeb"
# per-episode value -> metric name (the world's declared names, plus the success share)
EPISODE_KEYS = {"return": "mean_return", "speed": "mean_speed_kmh", "collision": "collision_rate",
                "off_road": "off_road_rate", "route_completion": "route_completion", "success": "success_rate",
                "aeb": "aeb_step_share"}   # the share of an episode's steps the car's own AEB braked in (env aeb)


@dataclass
class Trace:
    """Rollout callback: per episode its mean speed and end flags, the ego's path for the first
    ``paths`` episodes, and ``frames`` evenly spread readings of episode 0."""

    envs: list
    paths: int = 0
    frames: int = 0
    stride: int = 12
    speeds: dict[int, list[float]] = field(default_factory=dict)
    aeb: dict[int, list[bool]] = field(default_factory=dict)        # steps the car's own AEB braked in
    xy: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    roads: dict[int, Any] = field(default_factory=dict)
    readings: list[tuple[int, Any]] = field(default_factory=list)

    def _pose(self, slot: int, episode: int) -> None:
        if episode < self.paths:
            ego = self.envs[slot].unwrapped.world.ego
            self.xy.setdefault(episode, []).append((float(ego.x), float(ego.y)))

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        self.speeds[episode] = []
        self.aeb[episode] = []
        if episode < self.paths:
            self.roads[episode] = self.envs[slot].unwrapped.road
        self._pose(slot, episode)

    def on_step(self, slot: int, episode: int, seen, action: int, reward: float, info: dict) -> None:
        self.speeds[episode].append(float(info["speed_kmh"]))
        self.aeb[episode].append(bool(info.get("aeb", False)))
        self._pose(slot, episode)
        # the readings of episode 0, every ``stride`` steps (a strip over the whole of a full-length episode)
        step = len(self.speeds[episode]) - 1
        if episode == 0 and len(self.readings) < self.frames and step % self.stride == 0:
            self.readings.append((step, {k: np.array(v) for k, v in seen.items()}
                                  if isinstance(seen, dict) else np.array(seen)))


def _actor(name: str, envs: list, policy, seed: int):
    if name in ("dqn", AEB_POLICY):
        return epsilon_greedy(policy, 0.0)
    if name == "lane_keeper":
        keepers = [LaneKeepingController() for _ in envs]
        return lambda obs, slots, infos: np.array([keepers[s].act(envs[s]) for s in slots])
    rngs = [RandomPolicy(seed + 7 * s) for s in range(len(envs))]
    return lambda obs, slots, infos: np.array([rngs[s].act(envs[s]) for s in slots])


def per_episode(ep: Episodes, trace: Trace) -> dict[str, list[float]]:
    n = len(ep.seeds)
    return {
        "return": [float(x) for x in ep.returns],
        "speed": [float(np.mean(trace.speeds[e])) if trace.speeds[e] else 0.0 for e in range(n)],
        "collision": [m["collision_rate"] for m in ep.metrics],
        "off_road": [m["off_road_rate"] for m in ep.metrics],
        "route_completion": [m["route_completion"] for m in ep.metrics],
        "success": [float(i["is_success"]) for i in ep.final_infos],
        "aeb": [float(np.mean(trace.aeb[e])) if trace.aeb[e] else 0.0 for e in range(n)],
    }


CRASH_LOOKBACK_STEPS = 7   # ~1 s of env steps (3 frames at 20 Hz each) before a crash


def crashes(ep: Episodes, trace: Trace) -> list[dict]:
    """What each collision looked like: the episode, what was hit, at which step and speed, the speed ~1 s
    before, the share of the agent's brake actions (action 0) over that last second, and the share of its
    steps the car's AEB braked in (0 without one)."""
    out = []
    k = CRASH_LOOKBACK_STEPS
    for e, (m, info) in enumerate(zip(ep.metrics, ep.final_infos)):
        if not m["collision_rate"]:
            continue
        speeds, actions = trace.speeds[e], list(ep.actions[e])
        out.append({"episode": e, "with": info.get("collided_with", ""), "step": len(speeds) - 1,
                    "speed_kmh": speeds[-1] if speeds else 0.0,
                    "speed_1s_before_kmh": speeds[-k - 1] if len(speeds) > k else (speeds[0] if speeds else 0.0),
                    "brake_share_last_1s": float(np.mean(np.asarray(actions[-k:]) == 0)) if actions else 0.0,
                    "aeb_share_last_1s": float(np.mean(trace.aeb[e][-k:])) if trace.aeb.get(e) else 0.0})
    return out


def summary(values: dict[str, list[float]], ep: Episodes, n_actions: int) -> dict:
    out: dict[str, Any] = {"episodes": len(ep.seeds), "mean_length": float(ep.lengths.mean())}
    for key, name in EPISODE_KEYS.items():
        v = np.asarray(values[key], np.float64)
        out[name] = float(v.mean())
        out[f"{name}_ci95" if name != "mean_return" else "return_ci95"] = list(bootstrap_ci(v))
    out["action_distribution"] = ep.action_distribution(n_actions).tolist()
    out["returns"] = values["return"]
    out["route_completions"] = values["route_completion"]
    out["collided_with"] = [i.get("collided_with", "") for i in ep.final_infos]
    out["road_seeds"] = [int(i["road_seed"]) for i in ep.final_infos]
    return out


def policy_names(aeb: bool = False, baselines: bool = True) -> tuple[str, ...]:
    """The policies an evaluation plays: the DQN, with ``aeb`` also the DQN with the car's emergency
    braking on (``AEB_POLICY``), with ``baselines`` the lane keeper and the random policy (their figures do
    not depend on the run)."""
    names = ("dqn", AEB_POLICY, *POLICIES[1:]) if aeb else POLICIES
    return names if baselines else tuple(n for n in names if n in ("dqn", AEB_POLICY))


def evaluate_policies(policy, cfg: RunConfig, episodes: int, seed: int, num_envs: int = 1,
                      paths: int = 4, frames: int = 6,
                      names: tuple[str, ...] = POLICIES) -> tuple[dict, dict[str, Trace]]:
    """Each policy of ``names`` (:func:`policy_names`) on episodes seeded ``seed + i`` of ``cfg``'s
    evaluation env: (metrics per policy, its trace)."""
    seeds = [seed + i for i in range(episodes)]
    kw = {**cfg.env.kwargs, **cfg.env.eval_kwargs}
    steps = -(-int(kw.get("max_frames", 500)) // int(kw.get("frames_per_step", 3)))
    results, traces = {}, {}
    # "dqn" and the baselines always drive without the car's AEB (whatever the run's env kwargs say), AEB_POLICY with it
    # (and never ends an episode where it brakes, nor lets the lane keeper brake for the agent: aeb_ends_episode
    # and teacher are training settings)
    off = {"aeb_ends_episode": False, "teacher": False}
    env_cfgs = {on: cfg.env.model_copy(update={"eval_kwargs": {**cfg.env.eval_kwargs, "aeb": on, **off}})
                for on in (False, True)}
    for name in names:
        env_cfg = env_cfgs[name == AEB_POLICY]
        envs = [make_env(env_cfg, evaluation=True) for _ in range(max(1, min(num_envs, episodes)))]
        try:
            trace = Trace(envs, paths=paths, frames=frames if name == "dqn" else 0, stride=max(1, steps // frames))
            ep = rollout(envs, _actor(name, envs, policy, seed), seeds, [trace])
            results[name] = summary(per_episode(ep, trace), ep, int(envs[0].action_space.n))
            results[name]["crashes"] = crashes(ep, trace)
            traces[name] = trace
        finally:
            for e in envs:
                e.close()
    return results, traces


__all__ = ["CRASH_LOOKBACK_STEPS", "EPISODE_KEYS", "POLICIES", "Trace", "crashes", "evaluate_policies", "policy_names"]
