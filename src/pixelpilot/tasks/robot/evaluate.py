"""Closed-loop evaluation of the robot: the DQN drives held-out scenario seeds with a detector's heat
map in its observation; per episode the collision, mean speed, the stopping measurements and the
time spent per perception + decision step."""

from __future__ import annotations

import time

import numpy as np

from pixelpilot.evaluation.policy import Policy
from pixelpilot.perception.observation import DetectorHeatmapObservation
from pixelpilot.worlds.robot.env import RobotEnv
from pixelpilot.worlds.robot.motion import min_stopping_distance
from pixelpilot.worlds.robot.world import scenario_for_seed


def hazard_first(seeds, kinds: tuple[str, ...], lanes: int, road_pool, n: int) -> list[int]:
    """Up to ``n`` seeds of a fold: cut-in and hard-braking scenarios first, then the others."""
    seeds = [int(s) for s in seeds]
    hazard = [s for s in seeds if scenario_for_seed(s, kinds, lanes, road_pool).kind != "free"]
    rest = [s for s in seeds if s not in hazard]
    return (hazard + rest)[:n]


def closed_loop(policy: Policy, env_kwargs: dict, seeds, model=None, threshold: float = 0.5) -> list[dict]:
    base = RobotEnv(**env_kwargs)
    env = DetectorHeatmapObservation(base, model, threshold) if model is not None else base
    a_max = base.cfg.a_max
    out = []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=int(seed), options={"scenario_seed": int(seed)})
            speeds, rec, steps, t0 = [], {}, 0, time.perf_counter()
            lanes = [int(info["lane"])]
            det0 = getattr(env, "detect_s", 0.0)
            done = False
            while not done:
                action = int(policy.act(obs[None])[0])
                obs, _, term, trunc, info = env.step(action)
                steps += 1
                speeds.append(info["speed_kmh"])
                lanes.append(int(info["lane"]))
                if "braking_distance_m" in info:
                    rec = {k: info[k] for k in ("braking_distance_m", "total_stopping_distance_m", "hazard_speed_kmh",
                                                "brake_speed_kmh")}
                done = term or trunc
            wall = time.perf_counter() - t0
            r = {"seed": int(seed), "scenario": info["scenario"], "collision": bool(info["collision"]),
                 "collided_with": info.get("collided_with", ""), "lane_at_end": int(info["lane"]),
                 "speed_at_end_kmh": float(info["speed_kmh"]), "lane_at_start": lanes[0],
                 "lane_changes": int(np.count_nonzero(np.diff(lanes))),
                 **{k: float(info[k]) for k in ("other_ahead_m", "other_lateral_m", "other_speed_kmh") if k in info},
                 "mean_speed_kmh": float(np.mean(speeds)), "steps": steps, "loop_s": wall,
                 "detector_s": getattr(env, "detect_s", 0.0) - det0, "stopped": bool(rec), **rec}
            if rec:
                r["braking_ratio"] = rec["braking_distance_m"] / max(
                    float(min_stopping_distance(rec["brake_speed_kmh"] / 3.6, a_max)), 1e-6)
            out.append(r)
    finally:
        env.close()
    return out



def summarise(values) -> dict:
    """Mean, min, max and count of the finite values (None where there are none)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return {"mean": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": len(v)}


def fold_row(k: int, eps: list[dict], det: dict) -> dict:
    """Fold ``k``'s row of Table 1: its detector's scores and the DQN's drive on its held-out scenarios."""
    stopped = [e for e in eps if e["stopped"]]
    hazard = [e for e in eps if e["scenario"] != "free"]
    steps, wall = sum(e["steps"] for e in eps), sum(e["loop_s"] for e in eps)
    return {"fold": k, "detection_recall50": det["recall50"], "detection_precision50": det["precision50"],
            "map50": det["map50"], "recall50_all": det["recall50_all"], "precision50_all": det["precision50_all"],
            "episodes": len(eps), "hazard_episodes": len(hazard),
            "collision_rate": float(np.mean([e["collision"] for e in eps])),
            "hazard_collision_rate": float(np.mean([e["collision"] for e in hazard])) if hazard else None,
            "mean_speed_kmh": float(np.mean([e["mean_speed_kmh"] for e in eps])),
            "braking_distance_m": summarise([e["braking_distance_m"] for e in stopped])["mean"],
            "total_stopping_distance_m": summarise([e["total_stopping_distance_m"] for e in stopped])["mean"],
            "hazard_speed_kmh": summarise([e["hazard_speed_kmh"] for e in stopped])["mean"],
            "braking_ratio": summarise([e["braking_ratio"] for e in stopped])["mean"],
            "loop_fps": steps / wall if wall > 0 else None}


__all__ = ["closed_loop", "fold_row", "hazard_first", "summarise"]
