"""Robot benchmarks (issue 14): Robot-v0 env steps/s (CPU default and the paper's 8 x 320x160
cameras), the Faster R-CNN's FPS on CPU on one and two threads (untrained weights: the cost of a
forward pass does not depend on them, except through the number of boxes kept), and the FPS of the
whole perception + decision loop (render the front cameras, detect, heat map, Q-network, step).

    .venv/bin/python benchmarks/bench_robot.py [--steps 100] [--detector DIR]

``--detector`` times a trained detector (``pixelpilot detect train`` writes one) in the loop instead
of an untrained one. ``main()`` returns the markdown section for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

import pixelpilot.worlds  # noqa: F401  (registers the envs)
from pixelpilot.config.schema import AgentConfig, NetworkConfig
from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.perception.detector import DetectorConfig, build_detector, load_detector, measure_fps
from pixelpilot.perception.observation import DetectorHeatmapObservation
from pixelpilot.worlds.robot.env import RobotEnv
from pixelpilot.worlds.robot.rig import rgb_to_yuv

ENVS = {"CPU default (8 cameras 160x80, 2 front rendered per step)": {},
        "paper cameras (8 cameras 320x160, 2 front rendered per step)": dict(camera_width=320, camera_height=160)}


def env_sps(kw: dict, steps: int) -> float:
    env = RobotEnv(**kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(5)))
        if term or trunc:
            env.reset()
    sps = steps / (time.perf_counter() - t)
    env.close()
    return sps


def loop_fps(model, steps: int, threads: int) -> tuple[float, float]:
    """(loop FPS, share of the loop in the detector) of detect + act + step on ``threads`` threads."""
    torch.set_num_threads(threads)
    env = DetectorHeatmapObservation(RobotEnv(), model, 0.5)
    net = NetworkConfig(name="conv", layers=[[32, 5, 2], [64, 3, 2], [64, 3, 2]], fc_size=256)
    learner = DQNLearner(env.observation_space, env.action_space, AgentConfig(), net, torch.device("cpu"))
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(int(learner.greedy(obs[None])[0]))
        if term or trunc:
            obs, _ = env.reset()
    wall = time.perf_counter() - t
    env.close()
    return steps / wall, env.detect_s / wall


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--detector", default=None)
    args = ap.parse_args(argv or [])
    load = os.getloadavg()[0]
    lines = ["## Robot (issue 14)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores shared with other "
             f"jobs (1-min load average {load:.1f} at the start), MuJoCo on Mesa llvmpipe (EGL). Command: "
             "`.venv/bin/python benchmarks/bench_robot.py`.", "",
             "| what | per second |", "|---|---|"]
    for name, kw in ENVS.items():
        sps = env_sps(kw, args.steps)
        lines.append(f"| Robot-v0 env steps, {name}, segmentation heat map | {sps:.1f} |")
        print(name, sps, flush=True)
    frames = {"160x80": np.zeros((80, 160, 3), np.uint8), "320x160": np.zeros((160, 320, 3), np.uint8)}
    env = RobotEnv(camera_width=320, camera_height=160)
    env.reset(seed=4)
    frames["320x160"] = rgb_to_yuv(env.world.rig[3].rgb(env.world.data))
    env.close()
    if args.detector:
        model = load_detector(args.detector)[0]
        label = f"trained detector {args.detector}"
    else:
        model = build_detector(DetectorConfig(min_size=80, max_size=160)).eval()
        label = f"`{DetectorConfig().arch}` (untrained)"
    others = {f"`{a}` (untrained)": build_detector(DetectorConfig(arch=a, min_size=80, max_size=160)).eval()
              for a in ("mobilenet_v3_large_320_fpn",)}
    paper = {a: build_detector(DetectorConfig(arch=a, min_size=160, max_size=320)).eval()
             for a in ("small", "mobilenet_v3_large_320_fpn")}
    for threads in (1, 2):
        for name, m in {label: model, **others}.items():
            lines.append(f"| Faster R-CNN frames, {name}, 160x80, min_size 80, {threads} thread(s) | "
                         f"{measure_fps(m, frames['160x80'], threads):.2f} |")
        for a, m in paper.items():
            lines.append(f"| Faster R-CNN frames, `{a}`, 320x160 (paper), min_size 160, {threads} thread(s) | "
                         f"{measure_fps(m, frames['320x160'], threads):.2f} |")
    for threads in (1, 2):
        fps, share = loop_fps(model, args.steps // 2, threads)
        lines.append(f"| perception + decision loop (2 front cameras detected, Q-network, env step), {threads} "
                     f"thread(s) | {fps:.2f} ({100 * share:.0f} % in the detector) |")
    lines += ["", "Goal (issue 14): loop >= 10 FPS on 2 CPU cores for the DQN's own detector.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
