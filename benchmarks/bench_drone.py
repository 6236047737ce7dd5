"""Drone world benchmarks (issue 12): render cost per frame and env throughput of
``pixelpilot/ActiveShooting-v0`` at the CPU default size (84) and the paper's 200x200, against the raw
MuJoCo render ceiling of the same scene, measured side by side in one run.

    .venv/bin/python benchmarks/bench_drone.py [--steps 400] [--sizes 84 200] [--face-view 64] [--face-range]
                                               [--markdown out.md]

Rows per size:

* ``ceiling``: ``Renderer.update_scene`` + ``render`` of the drone camera and nothing else, over the
  views an env run visits (the MjData of every step of a second env with the same seed and actions,
  copied beforehand): the fastest those frames can come out of MuJoCo on this machine. A frame's
  cost depends on what it shows (the start pose faces a person at ~1.5 m, a random walk turns to the
  street and the buildings), so one fixed view is not the ceiling of the env's frames (BENCHMARKS.md:
  the best-round ratio against one view read 0.82-1.16 by run on this host);
* ``one view``: the same render of one view, repeated: wherever the timed env stands when a round
  starts (the ceiling of the tables up to 2026-12-22);
* ``frame``: what the env pays per frame: move the drone (mocap), ``mj_forward``, render, to CHW;
* ``env step``: ``ActiveShootingEnv.step`` with random actions, resets included (collision distance,
  errors, reward, frame);
* ``native batch``: ``ActiveShootingVectorEnv`` (4 envs, one renderer) steps per second.

``--face-view 64`` (the default) adds the CPU default size with the face view on (``face_view`` 64:
the camera renders 200x200, the env resizes it to the frame and crops 64 px around the face); its
ceiling is the raw 200x200 render of the same views. ``--face-range`` measures that row with the
rangefinder on too (``face_range``: one ``mj_ray`` a step beside the render).

``main()`` returns the markdown section (benchmarks/run_all.py can call it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import pixelpilot.core.gl  # noqa: F401  (sets MUJOCO_GL before mujoco's first import, so the script runs alone)
import mujoco
import numpy as np

from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv, ActiveShootingVectorEnv


def _per_s(fns: dict, n: int, rounds: int = 5) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """Calls per second of each function, measured in interleaved rounds of ``n`` calls: the best
    round of each (the CPU is shared: interleaving exposes all to the same load, and the best round
    is the least disturbed one), and every round's rate (for ratios of neighbouring rounds, which see
    the same state of a host whose speed drifts)."""
    rates: dict[str, list[float]] = {k: [] for k in fns}
    for k, fn in fns.items():
        fn(0)  # warm-up
    i = 0
    for _ in range(rounds):
        for k, fn in fns.items():
            t = time.perf_counter()
            for j in range(n):
                fn(i + j)
            rates[k].append(n / (time.perf_counter() - t))
        i += n
    return {k: max(v) for k, v in rates.items()}, {k: np.array(v) for k, v in rates.items()}


def recorded_views(size: int, acts: np.ndarray, face_view: int = 0, face_range: bool = False) -> list[mujoco.MjData]:
    """The MjData of each step of an env run (seed 0, ``acts`` in turn, resets included), copied: what
    the env's camera sees, to render alone."""
    env = ActiveShootingEnv(size=size, face_view=face_view, face_range=face_range)
    env.reset(seed=0)
    model, views = env.world.model, []
    for a in acts:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
        views.append(copy := mujoco.MjData(model))
        mujoco.mj_copyData(copy, model, env._slot.data)
    env.close()
    return views


def bench_size(size: int, steps: int, num_envs: int = 4, rounds: int = 15, face_view: int = 0,
               face_range: bool = False) -> dict:
    kw = {"size": size, "face_view": face_view, "face_range": face_range}
    env = ActiveShootingEnv(**kw)
    env.reset(seed=0)
    world, slot, renderer = env.world, env._slot, env._renderer

    def fixed(i):
        renderer.update_scene(slot.data, camera=world.cam_id, scene_option=world.option)
        renderer.render()

    def frame(i):
        pos = slot.pos + np.array([0.0, 0.0, 0.001 * math.sin(i)])
        world._set_drone(slot.data, pos, slot.yaw)
        world.observe(renderer, slot)

    rng = np.random.default_rng(0)
    acts = rng.integers(0, 9, size=steps + 1)
    # the timed env steps acts[0] once to warm up, then acts[0], acts[1], ...: views[1 + i] is its i-th view
    views = recorded_views(size, np.concatenate([acts[:1], acts]), face_view, face_range)

    def ceiling(i):
        renderer.update_scene(views[1 + i % (len(views) - 1)], camera=world.cam_id, scene_option=world.option)
        renderer.render()

    def step(i):
        _, _, term, trunc, _ = env.step(int(acts[i % len(acts)]))
        if term or trunc:
            env.reset()

    vec = ActiveShootingVectorEnv(num_envs=num_envs, **kw)
    vec.reset(seed=0)
    vacts = rng.integers(0, 9, size=(steps + 1, num_envs))
    per_s, by_round = _per_s({"ceiling": ceiling, "fixed": fixed, "frame": frame, "step": step,
                              "vec": lambda i: vec.step(vacts[i % len(vacts)])},
                             max(1, steps // rounds), rounds)
    ceiling_fps, frame_fps, step_sps, vec_sps = (per_s["ceiling"], per_s["frame"], per_s["step"],
                                                 num_envs * per_s["vec"])
    env.close()
    vec.close()
    return {"size": size, "face_view": face_view, "face_range": face_range, "render_size": env.settings.render_size, "people": len(env.world.people), "geoms": env.world.model.ngeom,
            "ceiling_ms": 1e3 / ceiling_fps, "fixed_ms": 1e3 / per_s["fixed"], "frame_ms": 1e3 / frame_fps,
            "env_steps_per_s": step_sps,
            "vec_steps_per_s": vec_sps, "num_envs": num_envs,
            # the median over rounds of env steps/s over the ceiling's frames/s in the same round
            "ceiling_ratio": float(np.median(by_round["step"] / by_round["ceiling"])),
            "ceiling_ratio_range": tuple(float(q) for q in np.quantile(by_round["step"] / by_round["ceiling"],
                                                                       [0.25, 0.75])),
            "fixed_ratio": float(np.median(by_round["step"] / by_round["fixed"])),
            "rounds": rounds}


def markdown(rows: list[dict], command: str) -> str:
    cpu = platform.processor() or platform.machine()
    lines = [
        "## Drone world (ActiveShooting-v0)",
        "",
        (f"`{command}` on {cpu}, {os.cpu_count()} cores, MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
         f"(train scene: {rows[0]['people']} people, {rows[0]['geoms']} geoms; no MSAA, no shadows)."),
        "",
        ("| size | raw render ceiling, the env's views (ms/frame) | one view (ms/frame) | env frame (ms) | "
         "env steps/s | env / ceiling | env / one view | native batch steps/s |"),
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        label = f"{r['size']}x{r['size']}" + (f" + {r['face_view']} px face view (render {r['render_size']})"
                                             if r.get("face_view") else "") + (" + rangefinder" if r.get("face_range") else "")
        lines.append(f"| {label} | {r['ceiling_ms']:.2f} | {r['fixed_ms']:.2f} | "
                     f"{r['frame_ms']:.2f} | "
                     f"{r['env_steps_per_s']:.0f} | {r['ceiling_ratio']:.2f} "
                     f"[{r['ceiling_ratio_range'][0]:.2f}, "
                     f"{r['ceiling_ratio_range'][1]:.2f}] | {r['fixed_ratio']:.2f} | "
                     f"{r['vec_steps_per_s']:.0f} ({r['num_envs']} envs) |")
    lines += ["", ("env / ceiling: env steps per second over raw frames per second of the same scene, "
                   "rendered from the views an env run with the same seed and actions visits (1.0 = the env "
                   "costs no more than MuJoCo's render of its frames). One view: one frame's render "
                   "repeated, wherever the env stands when a round starts (the ceiling of earlier tables). "
                   "Env frame: the drone moved a millimetre there, mj_forward and the render (with the face view: "
                   "the render at its source size, resized to the frame, and the crop around the face; the "
                   "ceiling then renders the source size). Times: the "
                   f"best of {rows[0]['rounds']} interleaved rounds each; env / ceiling: the median over the "
                   "rounds of the ratio within a round (interquartile range in brackets).")]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="calls per measurement, over 15 rounds")
    p.add_argument("--sizes", type=int, nargs="+", default=[84, 200])
    p.add_argument("--face-view", type=int, nargs="*", default=[64],
                   help="also measure the CPU default size with this face view (env kwarg face_view; none: skip)")
    p.add_argument("--face-range", action="store_true",
                   help="with the face view, the rangefinder on too (env kwarg face_range)")
    p.add_argument("--markdown", default=None, help="also write the markdown section to this file")
    args = p.parse_args(argv)
    rows = []
    runs = [(size, 0) for size in args.sizes] + [(args.sizes[0], fv) for fv in args.face_view]
    for size, fv in runs:
        r = bench_size(size, args.steps, face_view=fv, face_range=bool(fv) and args.face_range)
        rows.append(r)
        print(f"{size:>4}x{size:<4}{f' face view {fv}' if fv else ''} ceiling {r['ceiling_ms']:.2f} ms/frame | "
              f"env frame {r['frame_ms']:.2f} ms | "
              f"env {r['env_steps_per_s']:.0f} steps/s (x{r['ceiling_ratio']:.2f} of the ceiling, "
              "median of rounds) | "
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
