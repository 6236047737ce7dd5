"""How much does a face-view DQN care where its crop is? (issue 12's diagnosis, not part of make bench)

Plays a trained ``pixelpilot run active-shooting`` run (``env.kwargs.face_view`` > 0) greedily on
the true face view for a few test-people episodes and, at every state, asks the same network again
with the crop cut elsewhere: around the face detector's find (``OUT/face-detector``), around that
find corrected by the face refiner (where the folder has one) and around the true place moved by a
few pixels. Prints how often the greedy action stays the same, and the detector's (and refined)
offset from the face (source px).

    .venv/bin/python benchmarks/drone_view_shift.py --out runs/drone [--episodes 6] [--checkpoint best]

Measured results: BENCHMARKS.md, "The face view".
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from pixelpilot.evaluation.evaluate import load_policy
from pixelpilot.perception.detector import load_detector, predict
from pixelpilot.tasks.active_shooting.face_refiner import crop_offset, load_refiner, refine
from pixelpilot.tasks.active_shooting.face_finder import box_centres
from pixelpilot.runs.checkpoints import saved_config
from pixelpilot.worlds.active_shooting.camera import crop_around
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

SHIFTS = {"right 2 px": (2, 0), "left 2 px": (-2, 0), "down 2 px": (0, 2), "up 2 px": (0, -2), "right 4 px": (4, 0)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the task folder (OUT of pixelpilot run active-shooting)")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--checkpoint", default="best", choices=["best", "latest"])
    p.add_argument("--seed", type=int, default=3_000_000, help="episode i is seeded SEED + i (the task's eval_seed)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    policy = load_policy(out / "run", checkpoint=args.checkpoint)
    kw = saved_config(out / "run").env.kwargs
    if not kw.get("face_view"):
        p.error(f"{out}/run was trained without the face view (env.kwargs.face_view); nothing to shift")
    detector = load_detector(out / "face-detector")[0] if (out / "face-detector").is_dir() else None
    has_refiner = (out / "face-detector" / "refiner.safetensors").is_file()
    refiner = load_refiner(out / "face-detector")[0] if has_refiner else None
    env = ActiveShootingEnv(size=kw.get("size", 84), face_view=kw["face_view"],
                            face_view_source=kw.get("face_view_source", 200), split="test")
    side, scale = env.settings.face_view, env.settings.face_view_source / env.settings.size

    def act(obs: dict) -> int:
        return int(policy.act({k: v[None] for k, v in obs.items()})[0])

    same: dict[str, list[bool]] = {k: [] for k in ("detector", "detector + refiner", *SHIFTS)}
    offsets, refined = [], []
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + ep)
        while True:
            a = act(obs)
            src, (u, v) = env.source_frame, env.world.face_pixel(env._slot)
            if detector is not None:
                boxes, scores, _ = predict(detector, obs["frame"].transpose(1, 2, 0)[None])
                b = boxes[0][scores[0] >= 0.5]
                if len(b):
                    c = box_centres(b, scale)
                    found = c[int(np.argmin(((c - (u, v)) ** 2).sum(axis=1)))]
                    offsets.append(found - (u, v))
                    same["detector"].append(act({**obs, "face": crop_around(src, tuple(found), side)}) == a)
                    if refiner is not None:
                        (c0, r0), _ = crop_offset((u, v), tuple(found), side, src.shape[2], src.shape[1])
                        o = refine(refiner, crop_around(src, tuple(found), side)[None])[0]
                        better = (c0 + side / 2 + o[0], r0 + side / 2 + o[1])
                        refined.append(np.subtract(better, (u, v)))
                        same["detector + refiner"].append(act({**obs, "face": crop_around(src, better, side)}) == a)
            for name, (du, dv) in SHIFTS.items():
                same[name].append(act({**obs, "face": crop_around(src, (u + du, v + dv), side)}) == a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    env.close()
    print(f"{len(same['right 2 px'])} states of {args.episodes} test-people episodes ({out}, {args.checkpoint} checkpoint)")
    if offsets:
        o = np.array(offsets)
        print(f"detector's offset from the face (px): mean {o.mean(0).round(2)}, std {o.std(0).round(2)}, "
              f"median distance {np.median(np.hypot(*o.T)):.2f}")
    if refined:
        o = np.array(refined)
        print(f"refined offset from the face (px): mean {o.mean(0).round(2)}, std {o.std(0).round(2)}, "
              f"median distance {np.median(np.hypot(*o.T)):.2f}")
    print("| crop | greedy action as on the true crop |\n|---|---|")
    for name, v in same.items():
        if v:
            print(f"| {name} | {np.mean(v):.0%} |")


if __name__ == "__main__":
    main()
