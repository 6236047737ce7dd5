"""What the detected face view costs a frame: the face detector one frame at a time and batched as the
task's evaluation runs it, at two RPN proposal counts, and the face refiner (issue 12; not part of make
bench: it needs a trained detector, which a fresh clone has no way to get in seconds).

    .venv/bin/python benchmarks/face_finder_speed.py --out runs/drone [--frames 64] [--repeats 3]

``--out`` is a ``pixelpilot run active-shooting`` folder with ``face-detector/`` in it. One torch
thread, frames of the test people along the scripted controller's paths. Measured results:
BENCHMARKS.md, "The face view".
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from pixelpilot.perception.detector import load_detector, predict, set_test_proposals
from pixelpilot.tasks.active_shooting.face_refiner import load_refiner, refine, render_refiner_crops
from pixelpilot.tasks.active_shooting.face_finder import render_face_frames
from pixelpilot.runs.checkpoints import saved_config


def per_frame_ms(fn, n: int, repeats: int) -> float:
    fn()                                    # warm up
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return 1e3 * (time.perf_counter() - t) / (repeats * n)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the task folder (OUT of pixelpilot run active-shooting)")
    p.add_argument("--frames", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--batch", type=int, default=8, help="episodes in lockstep (task.eval_num_envs)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    folder = out / "face-detector"
    if not (folder / "detector.json").is_file():
        p.error(f"{folder}: no trained face detector; run `pixelpilot run active-shooting --out {out}` first")
    kw = saved_config(out / "run").env.kwargs
    kw = {"size": kw.get("size", 84), "face_view": kw.get("face_view", 64),
          "face_view_source": kw.get("face_view_source", 200), "split": "test"}
    images = render_face_frames(kw, args.frames, seed=5).images
    model = load_detector(folder)[0]
    print(f"{args.frames} frames of the test people, {kw['size']} px, one torch thread")
    print("| detector | ms a frame |\n|---|---|")
    for proposals in (50, 20):
        set_test_proposals(model, proposals)
        for batch in (1, args.batch):
            ms = per_frame_ms(lambda b=batch: predict(model, images, batch_size=b), len(images), args.repeats)
            print(f"| {proposals} proposals, {'one frame at a time' if batch == 1 else f'{batch} frames a pass'} | {ms:.2f} |")
    if (folder / "refiner.safetensors").is_file():
        refiner, rcfg, _ = load_refiner(folder)
        crops, _ = render_refiner_crops(kw, replace(rcfg, frames=max(16, args.frames // 4)))
        crops = crops[:args.batch]
        ms = per_frame_ms(lambda: refine(refiner, crops), len(crops), 20 * args.repeats)
        print(f"| the refiner, {len(crops)} crops a pass | {ms:.2f} |")


if __name__ == "__main__":
    main()
