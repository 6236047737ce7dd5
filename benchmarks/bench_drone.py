"""Drone world benchmarks (issue 12): render cost per frame and env throughput of
``pixelpilot/ActiveShooting-v0`` at the CPU default size (84) and the paper's 200x200, against the raw
MuJoCo render ceiling of the same scene, measured side by side in one run.

    .venv/bin/python benchmarks/bench_drone.py [--steps 400] [--sizes 84 200] [--markdown out.md]

Rows per size:

* ``ceiling``: ``Renderer.update_scene`` + ``render`` of the drone camera in a loop, nothing moving
  (the fastest a frame of this scene can come out of MuJoCo on this machine);
* ``frame``: what the env pays per frame: move the drone (mocap), ``mj_forward``, render, to CHW;
* ``env step``: ``ActiveShootingEnv.step`` with random actions, resets included (collision distance,
  errors, reward, frame);
* ``native batch``: ``ActiveShootingVectorEnv`` (4 envs, one renderer) steps per second.

``main()`` returns the markdown section (benchmarks/run_all.py can call it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

from pixelpilot.worlds.drone.env import ActiveShootingEnv, ActiveShootingVectorEnv


def _per_s(fns: dict, n: int, rounds: int = 5) -> dict[str, float]:
    """Calls per second of each function, measured in interleaved rounds of ``n`` calls, the best
    round of each (the CPU is shared: interleaving exposes all to the same load, and the best round
    is the least disturbed one)."""
    best = {k: 0.0 for k in fns}
    for k, fn in fns.items():
        fn(0)  # warm-up
    i = 0
    for _ in range(rounds):
        for k, fn in fns.items():
            t = time.perf_counter()
            for j in range(n):
                fn(i + j)
            best[k] = max(best[k], n / (time.perf_counter() - t))
        i += n
    return best


def bench_size(size: int, steps: int, num_envs: int = 4) -> dict:
    env = ActiveShootingEnv(size=size)
    env.reset(seed=0)
    world, slot, renderer = env.world, env._slot, env._renderer

    def ceiling(i):
        renderer.update_scene(slot.data, camera=world.cam_id, scene_option=world.option)
        renderer.render()

    def frame(i):
        pos = slot.pos + np.array([0.0, 0.0, 0.001 * math.sin(i)])
        world._set_drone(slot.data, pos, slot.yaw)
        world.frame(renderer, slot)

    rng = np.random.default_rng(0)
    acts = rng.integers(0, 9, size=steps + 1)

    def step(i):
        _, _, term, trunc, _ = env.step(int(acts[i % len(acts)]))
        if term or trunc:
            env.reset()

    vec = ActiveShootingVectorEnv(num_envs=num_envs, size=size)
    vec.reset(seed=0)
    vacts = rng.integers(0, 9, size=(steps + 1, num_envs))
    per_s = _per_s({"ceiling": ceiling, "frame": frame, "step": step,
                    "vec": lambda i: vec.step(vacts[i % len(vacts)])}, max(1, steps // 5))
    ceiling_fps, frame_fps, step_sps, vec_sps = (per_s["ceiling"], per_s["frame"], per_s["step"],
                                                 num_envs * per_s["vec"])
    env.close()
    vec.close()
    return {"size": size, "people": len(env.world.people), "geoms": env.world.model.ngeom,
            "ceiling_ms": 1e3 / ceiling_fps, "frame_ms": 1e3 / frame_fps, "env_steps_per_s": step_sps,
            "vec_steps_per_s": vec_sps, "num_envs": num_envs,
            "ceiling_ratio": step_sps / ceiling_fps}


def markdown(rows: list[dict], command: str) -> str:
    cpu = platform.processor() or platform.machine()
    lines = [
        "## Drone world (ActiveShooting-v0)",
        "",
        (f"`{command}` on {cpu}, {os.cpu_count()} cores, MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
         f"(train scene: {rows[0]['people']} people, {rows[0]['geoms']} geoms; no MSAA, no shadows)."),
        "",
        ("| size | raw render ceiling (ms/frame) | env frame (ms) | env steps/s | env / ceiling | "
         "native batch steps/s |"),
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['size']}x{r['size']} | {r['ceiling_ms']:.2f} | {r['frame_ms']:.2f} | "
                     f"{r['env_steps_per_s']:.0f} | {r['ceiling_ratio']:.2f} | "
                     f"{r['vec_steps_per_s']:.0f} ({r['num_envs']} envs) |")
    lines += ["", ("env / ceiling: env steps per second over raw frames per second of the same scene "
                   "(1.0 = the env costs no more than MuJoCo's render).")]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="calls per measurement, over 5 rounds")
    p.add_argument("--sizes", type=int, nargs="+", default=[84, 200])
    p.add_argument("--markdown", default=None, help="also write the markdown section to this file")
    args = p.parse_args(argv)
    rows = []
    for size in args.sizes:
        r = bench_size(size, args.steps)
        rows.append(r)
        print(f"{size:>4}x{size:<4} ceiling {r['ceiling_ms']:.2f} ms/frame | "
              f"env frame {r['frame_ms']:.2f} ms | "
              f"env {r['env_steps_per_s']:.0f} steps/s (x{r['ceiling_ratio']:.2f} of the ceiling) | "
              f"native batch {r['vec_steps_per_s']:.0f} steps/s", flush=True)
    command = "python benchmarks/bench_drone.py " + " ".join(argv if argv is not None else sys.argv[1:])
    md = markdown(rows, command.strip())
    if args.markdown:
        tmp = f"{args.markdown}.tmp"
        with open(tmp, "w") as f:
            f.write(md)
        os.replace(tmp, args.markdown)
    return md


if __name__ == "__main__":
    print(main())
