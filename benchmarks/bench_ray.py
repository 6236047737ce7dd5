"""Render-bound sampling on Ray actors (issue 15): vector env steps per second of a MuJoCo world with
``env.vectorization`` sync, async and ray (1, 2 and 4 actors), side by side in one run.

    .venv/bin/python benchmarks/bench_ray.py [--env pixelpilot/ActiveShooting-v0] [--num-envs 8]
                                             [--steps 150] [--rounds 3] [--markdown out.md]

Every mode builds the same ``num_envs`` envs (same kwargs, same seeds) through
``pixelpilot.envs.make_vector_env`` and steps them with the same random actions, resets included; each
mode runs ``rounds`` interleaved bursts of ``steps`` vector steps after a warm-up, and its best burst
counts (the CPUs are shared: interleaving exposes every mode to the same load, the best burst is the
least disturbed one). Ray is started once, before the clock starts, with as many logical CPUs as all actor sets need
(so that they are alive together); the machine's cores are what they share.

``main()`` returns the markdown section (benchmarks/run_all.py's ``--only ray``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import pixelpilot.core.gl  # noqa: E402,F401  (before mujoco)
from pixelpilot.config import load_config  # noqa: E402
from pixelpilot.envs import make_vector_env  # noqa: E402
from pixelpilot.envs.ray_vector import SYSTEM_CONFIG  # noqa: E402

GOAL = 1.7  # ray with 2 actors over sync (issue 15)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _modes(actors: list[int]) -> list[tuple[str, list[str]]]:
    out = [("sync", ["env.vectorization=sync"]), ("async", ["env.vectorization=async"])]
    out += [(f"ray, {k} actor{'s' if k > 1 else ''}", ["env.vectorization=ray", f"env.ray_actors={k}"])
            for k in actors]
    return out


def measure(env_id: str, num_envs: int, steps: int, rounds: int, actors: list[int], size: int) -> dict:
    base = [f"env.id={env_id}", f"env.num_envs={num_envs}"]
    if "ActiveShooting" in env_id or "Driving" in env_id:
        base.append(f"env.kwargs={{size: {size}}}")
    envs = {}
    for name, over in _modes(actors):
        envs[name] = make_vector_env(load_config(None, base + over).env)
    rng = np.random.default_rng(0)
    try:
        for e in envs.values():
            e.reset(seed=0)
        n_actions = int(next(iter(envs.values())).single_action_space.n)
        acts = rng.integers(0, n_actions, size=(steps * (rounds + 1), num_envs))
        for e in envs.values():  # warm-up: first frames, lazily built renderers
            for a in acts[:10]:
                e.step(a)
        best = {k: 0.0 for k in envs}
        for r in range(rounds):
            for k, e in envs.items():
                t = time.perf_counter()
                for a in acts[(r + 1) * steps:(r + 2) * steps]:
                    e.step(a)
                best[k] = max(best[k], steps * num_envs / (time.perf_counter() - t))
    finally:
        for e in envs.values():
            e.close()
    return best


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="pixelpilot/ActiveShooting-v0")
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--size", type=int, default=84)
    ap.add_argument("--steps", type=int, default=100, help="vector steps per burst")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--actors", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--markdown", help="also write the section to this file")
    args = ap.parse_args(argv if argv is not None else [])
    import ray

    cores = _cores()
    t0 = time.perf_counter()
    # Logical CPUs (Ray's bookkeeping, not cores): enough for all actor sets to be alive at once, so the
    # modes are interleaved; idle actors sleep in ray.get and cost no CPU.
    ray.init(num_cpus=max(cores, sum(args.actors)), include_dashboard=False, log_to_driver=False,
             configure_logging=False, _system_config=SYSTEM_CONFIG)  # actors at the driver's niceness
    start_s = time.perf_counter() - t0
    try:
        load = os.getloadavg()[0]
        best = measure(args.env, args.num_envs, args.steps, args.rounds, args.actors, args.size)
        load = (load + os.getloadavg()[0]) / 2
    finally:
        ray.shutdown()
    sync = best["sync"]
    rows = [f"| {k} | {v:,.0f} | {v / sync:.2f}x |" for k, v in best.items()]
    two = best.get("ray, 2 actors")
    verdict = ("met" if two is not None and two / sync >= GOAL else "NOT met")
    lines = [
        f"Machine: {platform.machine()}, {cores} CPU cores shared with other sessions (load average about "
        f"{load:.1f} while this ran), Python {sys.version.split()[0]}, MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
        f"(Mesa llvmpipe), Ray {ray.__version__}. Command: `.venv/bin/python benchmarks/run_all.py --only ray` "
        f"(= `benchmarks/bench_ray.py`).",
        "",
        f"`{args.env}` at {args.size}x{args.size}, {args.num_envs} envs, random actions with resets; env steps per "
        f"second, the best of {args.rounds} interleaved bursts of {args.steps} vector steps per mode "
        f"(ray.init took {start_s:.1f} s, actor start-up not timed).",
        "",
        "| vectorization | env steps/s | vs sync |",
        "|---|---|---|",
        *rows,
        "",
        f"Goal: ray with 2 actors >= {GOAL}x sync on {cores} cores: **{verdict}** "
        f"({(two or 0) / sync:.2f}x).",
    ]
    text = "\n".join(lines)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text + "\n")
    return text


if __name__ == "__main__":
    print(main(sys.argv[1:]))
