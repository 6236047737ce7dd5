"""Illumination benchmarks (issue 3 goals): batched env steps/s, one decision's latency on one core,
rendering time of the 3-vehicle dataset, and the default config's training wall-clock.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_illumination.py [--skip-train] [--skip-render]

``main()`` returns the markdown section for BENCHMARKS.md (benchmarks/run_all.py calls it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from pixelpilot.config import NetworkConfig  # noqa: E402
from pixelpilot.worlds.illumination.env import IlluminationVectorEnv  # noqa: E402
from pixelpilot.worlds.illumination.studio import StudioConfig, render_dataset  # noqa: E402

TRAIN_VEHICLES = ["white_sedan", "red_hatchback", "black_suv"]
DEFAULT_RES = 32  # configs/illumination.yaml task.resolution


def bench_env(manifests: list[str], num_envs: int = 256, steps: int = 2000, resolution: int = DEFAULT_RES) -> dict:
    out = {}
    for copy in (False, True):
        env = IlluminationVectorEnv(num_envs=num_envs, copy=copy, manifests=manifests, vehicles=TRAIN_VEHICLES,
                                    split="train", resolution=resolution, step_size=25, abrupt_interval=100,
                                    quality={"c": -0.34})
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        actions = rng.integers(0, 3, size=(steps, num_envs))
        for a in actions[:50]:
            env.step(a)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        dt = time.perf_counter() - t
        out["copy" if copy else "no_copy"] = num_envs * steps / dt
    return out


def bench_decision(resolution: int, repeats: int = 300) -> float:
    """Median ms for one image (uint8) -> greedy action, Table 2 network, one CPU thread."""
    import gymnasium as gym

    from pixelpilot.models import build_q_network

    space = gym.spaces.Box(0, 255, (3, resolution, resolution), np.uint8)
    net = build_q_network(space, gym.spaces.Discrete(3), NetworkConfig(name="illumination"))
    net.eval()
    obs = np.random.default_rng(0).integers(0, 256, (1, 3, resolution, resolution), dtype=np.uint8)
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        times = []
        with torch.inference_mode():
            for i in range(repeats + 20):
                t = time.perf_counter()
                int(net(torch.from_numpy(obs)).argmax(1)[0])
                if i >= 20:
                    times.append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(prev)
    return 1000.0 * float(np.median(times))


def bench_render(resolution: int = DEFAULT_RES, cache: Path | None = None) -> tuple[float, int]:
    """Seconds to render the 3 training vehicles (3 x 400 settings x 3 captures). Into ``cache`` when
    it does not hold them yet (so later steps reuse them), else into a fresh temporary folder."""
    from pixelpilot.worlds.illumination.studio import VEHICLES

    cfg = StudioConfig(width=resolution, height=resolution)
    n = len(TRAIN_VEHICLES) * len(cfg.levels) ** 2 * cfg.captures
    if cache is not None and not all((Path(cache) / f"{v}-{cfg.key(VEHICLES[v])}").is_dir() for v in TRAIN_VEHICLES):
        _, seconds = render_dataset(TRAIN_VEHICLES, cfg, cache, quiet=True)
        if seconds is not None:
            return seconds, n
    tmp = Path(tempfile.mkdtemp(prefix="bench-illum-"))
    try:
        _, seconds = render_dataset(TRAIN_VEHICLES, cfg, tmp, quiet=True)
        return float(seconds or 0.0), n
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_train() -> dict:
    """The default config end to end (``pixelpilot run illumination``) in a temporary folder."""
    from pixelpilot.tasks.registry import TaskOptions
    from pixelpilot.tasks.runner import run_task

    tmp = Path(tempfile.mkdtemp(prefix="bench-illum-run-"))
    try:
        t = time.perf_counter()
        m = run_task("illumination", TaskOptions(out=tmp, quiet=True))
        total = time.perf_counter() - t
        return {"train_s": m["training"]["wall_clock_s"], "env_steps": m["training"]["env_steps"], "total_s": total,
                "in_zone_test": m["in_zone_fraction"], "in_zone_unseen": m["unseen"]["in_zone_fraction"],
                "recovery_ratio": m["recovery_ratio"]}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_paper_episode(steps_after_start: int = 300) -> dict:
    """Per-episode wall-clock of configs/illumination-paper.yaml (224x224, one env, one update per
    step), measured over ``steps_after_start`` training steps after learning_starts and scaled to the
    paper's 500-step episode."""
    from pixelpilot.tasks.registry import TaskOptions, get_task, packaged_config
    from pixelpilot.tasks.runner import load_task
    from pixelpilot.training.loop import train

    paper = packaged_config("illumination-paper.yaml")
    tmp = Path(tempfile.mkdtemp(prefix="bench-illum-paper-"))
    try:
        run_cfg = load_task(get_task("illumination"), TaskOptions(out=tmp, config=paper, overrides=[
            "train.device=cpu", f"train.total_timesteps={500 + steps_after_start}", "train.log_interval=100",
            "train.save_replay=never", "task.unseen_vehicles=[]"])).train_cfg
        train(run_cfg, tmp / "run", quiet=True)
        rows = [json.loads(x) for x in (tmp / "run" / "progress.jsonl").read_text().splitlines()]
        sps = [r["steps_per_s"] for r in rows if r["step"] > 600]  # rows fully after learning_starts
        sps_mean = float(np.mean(sps))
        return {"steps_per_s": sps_mean, "episode_s": 500.0 / sps_mean, "episodes": 1000}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _Lines(list):
    """Table rows; each is echoed to stderr as it is measured, so a long run shows progress."""

    def append(self, row: str) -> None:
        super().append(row)
        print(row, file=sys.stderr, flush=True)


def main(skip_train: bool = False, skip_render: bool = False) -> str:
    from pixelpilot.worlds.illumination.env import default_cache_dir

    studio = StudioConfig(width=DEFAULT_RES, height=DEFAULT_RES)
    manifests, _ = render_dataset(TRAIN_VEHICLES, studio, default_cache_dir(), quiet=True)
    manifests = [str(m) for m in manifests]
    lines = _Lines(["## Illumination (paper 000)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
             f"{torch.__version__}. Command: `MUJOCO_GL=egl .venv/bin/python benchmarks/bench_illumination.py`.", "",
             "| measure | value | goal |", "|---|---|---|"])
    env = bench_env(manifests)
    r = DEFAULT_RES
    lines.append(f"| batched env steps/s (256 envs, {r}x{r}, buffer reused) | {env['no_copy']:,.0f} | >= 100,000 |")
    lines.append(f"| batched env steps/s (256 envs, {r}x{r}, observations copied) | {env['copy']:,.0f} | - |")
    for res, goal in ((DEFAULT_RES, "<= 5 ms"), (64, "-"), (224, "-")):
        lines.append(f"| one decision, {res}x{res}, 1 thread (median) | {bench_decision(res):.2f} ms | {goal} |")
    if not skip_render:
        seconds, n = bench_render()
        lines.append(f"| render 3 vehicles, {n} images at {r}x{r} | {seconds:.1f} s | minutes |")
        seconds, n = bench_render(224, cache=default_cache_dir())
        lines.append(f"| render 3 vehicles, {n} images at 224x224 | {seconds:.1f} s | minutes |")
    if not skip_train:
        pe = bench_paper_episode()
        lines.append(f"| paper config (224x224, 1 env, update every step), per 500-step episode | "
                     f"{pe['episode_s']:.0f} s ({pe['steps_per_s']:.1f} steps/s; x1000 episodes = "
                     f"{pe['episode_s'] * 1000 / 3600:.1f} h) | paper: 8 h 50 min on a GTX 1080 Ti |")
        tr = bench_train()
        lines.append(f"| default config training wall-clock ({tr['env_steps']:,} env steps) | {tr['train_s']:.0f} s "
                     "| <= 600 s |")
        lines.append(f"| default config end to end (render cached, train, evaluate, report) | {tr['total_s']:.0f} s | - |")
        lines.append(f"| in_zone_fraction test / unseen | {tr['in_zone_test']:.3f} / {tr['in_zone_unseen']:.3f} "
                     "| >= 0.95 / >= 0.90 |")
        lines.append(f"| recovery_ratio (test) | {tr['recovery_ratio']:.3f} | <= 1.2 |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-render", action="store_true")
    args = ap.parse_args()
    sys.stdout.write(main(skip_train=args.skip_train, skip_render=args.skip_render))
