"""Driving benchmarks (issue 13): Driving-v0 env steps/s with both sensors at the paper's resolution
(12x150x150, 16x360 LiDAR rays) and at the CPU default (12x64x64), where the time goes per frame,
highway-env's ``highway-fast-v0`` in the same run (when it is installed) as a ratio, and the scripted
lane keeper's route completion and collision rate over seeds.

    .venv/bin/python benchmarks/bench_driving.py [--steps 300] [--episodes 12]

Random actions; episodes end and reset (often: random driving crashes within ~30 steps), resets are
included: on a pool of 4 roads whose scenes are compiled before timing (as with ``num_roads`` in the
configs), and with a new road every reset (the env's default). ``main()`` returns the markdown section for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

import pixelpilot.worlds  # noqa: F401  (registers the envs)
from pixelpilot.worlds.driving.baselines import LaneKeepingController, RandomPolicy, run_episode
from pixelpilot.worlds.driving.env import DrivingEnv

# name -> (kwargs, road pool warmed up before timing)
CONFIGS = {
    "paper (12x150x150, 16x360 rays), 4 cached roads": (dict(size=150, lidar_azimuth=360, num_roads=4), True),
    "paper, 4 cached roads, all on one thread (lidar_thread=False)":
        (dict(size=150, lidar_azimuth=360, num_roads=4, lidar_thread=False), True),
    "CPU default (12x64x64, 16x180 rays), 4 cached roads": (dict(size=64, num_roads=4), True),
    "CPU default (12x64x64, 16x180 rays), a new road every reset": (dict(size=64), False),
}


def _sps(env, steps: int, rng: np.random.Generator) -> float:
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def interleaved_sps(envs: dict, steps: int, rounds: int = 5, warm_resets: dict | None = None) -> dict[str, float]:
    """Median steps/s of each env over ``rounds`` interleaved bursts of steps / rounds steps each, so that
    the load of a shared machine drifts over all of them alike."""
    rngs = {name: np.random.default_rng(0) for name in envs}
    for name, env in envs.items():
        for k in range((warm_resets or {}).get(name, 0)):   # compile the pool's scenes before timing
            env.reset(seed=k)
        env.reset(seed=0)
        env.step(1)
    out: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(rounds):
        for name, env in envs.items():
            out[name].append(_sps(env, max(1, steps // rounds), rngs[name]))
    return {name: float(np.median(v)) for name, v in out.items()}


def reset_costs(size: int = 64, n: int = 8) -> dict[str, float]:
    """Milliseconds per reset: building a new road's scene, and reusing a cached one."""
    env = DrivingEnv(size=size)
    env.reset(seed=0)
    t = time.perf_counter()
    for k in range(n):
        env.reset(seed=1000 + k)
    new = (time.perf_counter() - t) / n * 1e3
    env.close()
    env = DrivingEnv(size=size, road_seed=3)
    env.reset(seed=0)
    t = time.perf_counter()
    for k in range(n):
        env.reset(seed=k)
    cached = (time.perf_counter() - t) / n * 1e3
    env.close()
    return {"new road": new, "cached road": cached}


def frame_costs(size: int, azimuth: int, frames: int = 60) -> dict[str, float]:
    """Milliseconds per simulation frame: world update (ego, traffic, contacts, radar), semantic render,
    LiDAR scan + BEV, each alone, and both sensors as the env runs them (the scan on the worker thread)."""
    env = DrivingEnv(size=size, lidar_azimuth=azimuth)
    env.reset(seed=0)
    w, rng = env.world, np.random.default_rng(0)
    out = {}
    for name, fn in (("world update", lambda: w.frame(0.6, 0.0, 0.0, rng)),
                     ("semantic render", lambda: w.camera.classes(w.data)),
                     ("LiDAR scan + BEV", lambda: w.lidar_bev(rng)),
                     ("both sensors", lambda: w.sense(rng))):
        fn()
        t = time.perf_counter()
        for _ in range(frames):
            fn()
        out[name] = (time.perf_counter() - t) / frames * 1e3
    env.close()
    return out


def make_highway():
    """highway-env's highway-fast-v0, or None where it is not installed."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        import gymnasium as gym
        import highway_env  # noqa: F401
    except ImportError:
        return None
    return gym.make("highway-fast-v0")


def scripted(episodes: int) -> dict[str, dict[str, float]]:
    out = {}
    for name, make in (("lane keeper", lambda s: LaneKeepingController()), ("random", lambda s: RandomPolicy(s))):
        env = DrivingEnv(size=16, lidar_channels=1, lidar_azimuth=8)   # the policies read ground truth only
        runs = [run_episode(env, make(seed), seed) for seed in range(episodes)]
        env.close()
        out[name] = {k: float(np.mean([r[k] for r in runs]))
                     for k in ("route_completion", "is_success", "collision", "off_road", "mean_speed_kmh", "return")}
    return out


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=12)
    args = ap.parse_args(argv or [])
    lines = ["## Driving (issue 13)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, MuJoCo on "
             "Mesa llvmpipe (EGL). Command: `.venv/bin/python benchmarks/bench_driving.py`. Random actions, "
             "resets (and new roads' scenes) included; both sensors, 3 frames per step.", "",
             "| env | observation | env steps/s | sim frames/s |", "|---|---|---|---|"]
    load_before = os.getloadavg()[0]
    envs = {name: DrivingEnv(**kw) for name, (kw, _) in CONFIGS.items()}
    highway = make_highway()
    if highway is not None:
        envs["highway-fast-v0"] = highway
    rates = interleaved_sps(envs, args.steps, warm_resets={name: 12 for name, (_, warm) in CONFIGS.items() if warm})
    for env in envs.values():
        env.close()
    hw = rates.pop("highway-fast-v0", None)
    for name in CONFIGS:
        lines.append(f"| Driving-v0, {name} | Dict(lidar 3xSxS, camera 9xSxS) | {rates[name]:.1f} | "
                     f"{3 * rates[name]:.0f} |")
        print(name, rates[name], flush=True)
    if hw is not None:
        lines.append(f"| highway-env highway-fast-v0 | kinematics 5x5 | {hw:.1f} | {5 * hw:.0f} |")
        print("highway-fast-v0", hw, flush=True)
    lines.append("")
    if hw is not None:
        ratios = ", ".join(f"{name}: {rates[name] / hw:.2f}" for name in rates)
        lines += [f"Driving-v0 / highway-fast-v0 steps/s (medians of 5 interleaved bursts): {ratios}. 1-min load "
                  f"average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after the bursts.", ""]
    else:
        lines += ["highway-env is not installed (`pip install highway-env`): no ratio.", ""]
    lines += ["How: the LiDAR scans on a worker thread while the camera renders (mj_multiRay and the render let go "
              "of the GIL), on a copy of the MjData, so the world simulates its next frame while the scan finishes "
              "(`lidar_thread`, default on: the same observations, tested; Driving-v0 then keeps more than one of "
              "the cores busy, highway-env one); the semantic camera draws the static props as one mesh per class "
              "(`merged_props`: llvmpipe's cost is mostly per geom), and the road's strips as 5 meshes with a row "
              "per 2 degrees of turn instead of per metre; MOBIL decides every 0.5 s (highway-env: every 1 s), IDM "
              "runs every frame. The one-thread row above is the same env with the scan in turn.", "",
              "Per simulation frame (ms), each part alone; 'both sensors' is the camera with the scan beside it:", "",
              "| size, rays | world update | semantic render | LiDAR scan + BEV | both sensors |",
              "|---|---|---|---|---|"]
    for size, azimuth in ((150, 360), (64, 180)):
        c = frame_costs(size, azimuth)
        lines.append(f"| {size}, 16x{azimuth} | {c['world update']:.2f} | {c['semantic render']:.2f} | "
                     f"{c['LiDAR scan + BEV']:.2f} | {c['both sensors']:.2f} |")
    r = reset_costs()
    lines += ["", f"Reset at 64 px: {r['new road']:.0f} ms with a new road (generate, compile, upload to the shared GL "
              f"context), {r['cached road']:.0f} ms on a cached one (both include the first state's 3 frames)."]
    lines += ["", f"Reference policies over {args.episodes} seeds (route 150 m, 500 frames):", "",
              "| policy | route completion | routes finished | collision rate | off-road rate | mean km/h | return |",
              "|---|---|---|---|---|---|---|"]
    for name, r in scripted(args.episodes).items():
        lines.append(f"| {name} | {r['route_completion']:.2f} | {r['is_success']:.2f} | {r['collision']:.2f} | "
                     f"{r['off_road']:.2f} | {r['mean_speed_kmh']:.1f} | {r['return']:.0f} |")
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(main(sys.argv[1:]))
