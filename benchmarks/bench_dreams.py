"""Dream benchmarks (issue 4, item 3 goals): diffusion training time, DDIM samples/s, and the share of
dream samples that parse into playable layouts after a realistic fit, on one CPU thread.

    .venv/bin/python benchmarks/bench_dreams.py [--frames 2000] [--steps 300] [--samples 256]
        [--worlds 24:12 84:12 16:8] [--out runs/bench-dreams] [--json runs/bench-dreams/result.json]

Real frames are what the agent would have seen: generated layouts (``generate_layout``) with the agent
on cells connected to the goal (``frame_chw``), 4 frames per layout. Worlds: 24x24 (12x12 cells of
2 px), the paper's 84x84 (trained and sampled at 24x24, resized back) and configs/navigation.yaml's
16x16 (8x8 cells). ``run()`` returns the figures as a dict; ``main()`` returns a markdown section for
BENCHMARKS.md. A figure of real frames, dream samples (each titled with its parse) and the parsed
layouts is written per world into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from pixelpilot.dreams.diffusion import DiffusionConfig, DreamModel
from pixelpilot.dreams.parse import count_reasons, parse_frames
from pixelpilot.dreams.report import dream_grid_figure
from pixelpilot.worlds.navigation.layout import WorldSpec, frame_chw, generate_layout, shortest_path

ROOT = Path(__file__).resolve().parents[1]


def real_frames(spec: WorldSpec, n: int, seed: int = 0, per_layout: int = 4) -> tuple[np.ndarray, set[bytes]]:
    """``n`` uint8 [3, H, W] frames: layouts from seeds ``seed*100000, +1, ...``, the agent on
    ``per_layout`` random free cells of each that connect to the goal (never the goal's). Also the set of their blocked grids
    (bytes), to tell dream layouts that copy a seen one from new ones."""
    rng = np.random.default_rng(seed)
    out, seen = [], set()
    s = seed * 100_000
    while len(out) < n:
        lay = generate_layout(s, spec)
        s += 1
        seen.add(np.packbits(lay.blocked).tobytes())
        # cells an agent can stand on in a real episode: free and connected to the goal
        free = [(int(r), int(c)) for r, c in np.argwhere(~lay.blocked)
                if (r, c) != lay.goal and shortest_path(lay.blocked, (int(r), int(c)), lay.goal) is not None]
        for k in rng.choice(len(free), size=min(per_layout, len(free)), replace=False):
            out.append(frame_chw(lay, spec, free[int(k)]))
    return np.stack(out[:n]), seen


def bench_world(size: int, grid: int = 12, frames: int = 2000, steps: int = 300, samples: int = 256,
                out: Path | None = None, config: DiffusionConfig | None = None, seed: int = 0) -> dict:
    """Fit a fresh model (default: ``DiffusionConfig`` at ``min(size, 24)``) on ``frames`` real frames
    of a ``size`` x ``size`` world with a ``grid`` x ``grid`` grid for ``steps`` steps, then sample and
    parse ``samples`` dreams."""
    spec = WorldSpec(size=size, grid=grid)
    cfg = config or DiffusionConfig(image_size=min(size, 24), seed=seed)
    x, seen = real_frames(spec, frames, seed=seed)
    real_results = parse_frames(x, spec)
    real_counts = count_reasons(real_results)
    model = DreamModel(cfg, world_size=size)
    t = time.perf_counter()
    losses = model.fit(x, steps=steps)
    fit_s = time.perf_counter() - t
    model.sample(8, seed=10_000 + seed)  # warm-up (first-call allocations)
    t = time.perf_counter()
    dreams = model.sample(samples, seed=1 + seed)
    sample_s = time.perf_counter() - t
    results = parse_frames(dreams, spec)
    counts = count_reasons(results)
    ok = [r.layout for r in results if r.layout is not None]
    novel = sum(np.packbits(lay.blocked).tobytes() not in seen for lay in ok)
    extra = sum(lay.meta["blobs"]["agent"] > 1 or lay.meta["blobs"]["goal"] > 1 for lay in ok)
    row = {
        "world": f"{size}x{size}", "grid": grid, "image_size": cfg.image_size, "frames": frames, "train_steps": steps,
        "batch_size": cfg.batch_size, "parameters": model.num_parameters, "fit_s": fit_s,
        "fit_ms_per_step": 1000 * fit_s / steps, "loss_first_10": float(np.mean(losses[:10])),
        "loss_last_10": float(np.mean(losses[-10:])), "samples": samples, "sample_steps": cfg.sample_steps,
        "samples_per_s": samples / sample_s, "valid_fraction": counts["ok"] / samples, "counts": counts,
        "real_valid_fraction": real_counts["ok"] / frames,
        "novel_fraction_of_valid": novel / max(1, len(ok)),
        "extra_blobs_fraction_of_valid": extra / max(1, len(ok)),
        # Does a dream look like the real world? Blocked cells and marker blobs per valid layout, and the
        # same for the real frames (a valid fraction near 1 alone would not tell a copy from a mess).
        **{f"{key}_{name}": float(np.mean(values)) if values else None
           for name, lays in (("dream", ok), ("real", [r.layout for r in real_results if r.layout is not None]))
           for key, values in (("blocked_cells_mean", [int(lay.blocked.sum()) for lay in lays]),
                               ("agent_blobs_mean", [lay.meta["blobs"]["agent"] for lay in lays]),
                               ("goal_blobs_mean", [lay.meta["blobs"]["goal"] for lay in lays]),
                               ("shortest_path_mean", [lay.meta["shortest_path"] for lay in lays]))},
    }
    if out is not None:
        fig = dream_grid_figure(x[:24], dreams[:24], results[:24], Path(out) / f"dreams_{size}_grid{grid}.png", spec=spec,
                                columns=6,
                                title=f"{size}x{size} world ({grid}x{grid} cells), trained at {cfg.image_size}x{cfg.image_size}: "
                                      f"{frames} frames, {steps} steps ({fit_s:.0f} s)")
        row["figure"] = str(fig)
    return row


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


WORLDS = ((24, 12), (84, 12), (16, 8))  # (size, grid): 2 px cells; the paper's 84x84; configs/navigation.yaml


def run(worlds: tuple[tuple[int, int], ...] = WORLDS, frames: int = 2000, steps: int = 300, samples: int = 256,
        out: Path | None = ROOT / "runs" / "bench-dreams", seed: int = 0) -> dict:
    """Every figure, one world after another, on one torch thread (restored afterwards)."""
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = [bench_world(s, g, frames=frames, steps=steps, samples=samples, out=out, seed=seed) for s, g in worlds]
    finally:
        torch.set_num_threads(prev)
    return {"torch_threads": 1, "torch": torch.__version__, "cpus": os.cpu_count(),
            "machine": cpu_name(), "worlds": rows}


def main(**kwargs) -> str:
    """The markdown section for BENCHMARKS.md (``kwargs`` go to :func:`run`)."""
    return markdown(run(**kwargs))


def markdown(res: dict) -> str:
    lines = ["## Dreams (paper 001)", "",
             (f"Machine: {res['machine']}, {res['cpus']} CPUs, torch {res['torch']}, 1 torch thread. Command: "
              "`.venv/bin/python benchmarks/bench_dreams.py`. Default `DiffusionConfig`; real frames = generated "
              "layouts with the agent on random free cells connected to the goal, 4 per layout."), "",
             ("| world, grid (trained at) | fit: frames, steps | fit time | samples/s (DDIM steps) | valid fraction "
              "| rejected | agent / goal blobs per valid dream (real: 1 / 1) | blocked cells, path: dream vs real "
              "| valid dreams with a new obstacle grid |"),
             "|---|---|---|---|---|---|---|---|---|"]
    for r in res["worlds"]:
        rejected = ", ".join(f"{k} {v}" for k, v in r["counts"].items() if k != "ok" and v) or "none"
        lines.append(f"| {r['world']}, {r['grid']}x{r['grid']} ({r['image_size']}x{r['image_size']}) | {r['frames']}, {r['train_steps']} "
                     f"(batch {r['batch_size']}) | {r['fit_s']:.0f} s ({r['fit_ms_per_step']:.0f} ms/step) | "
                     f"{r['samples_per_s']:.1f} ({r['sample_steps']}) | {r['valid_fraction']:.3f} "
                     f"({r['counts']['ok']}/{r['samples']}) | {rejected} | {r['agent_blobs_mean_dream'] or 0:.2f} / "
                     f"{r['goal_blobs_mean_dream'] or 0:.2f} | {r['blocked_cells_mean_dream'] or 0:.1f} vs "
                     f"{r['blocked_cells_mean_real']:.1f}, {r['shortest_path_mean_dream'] or 0:.1f} vs "
                     f"{r['shortest_path_mean_real']:.1f} | {r['novel_fraction_of_valid']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--worlds", nargs="+", default=[f"{s}:{g}" for s, g in WORLDS], help="SIZE:GRID ...")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-dreams")
    ap.add_argument("--json", type=Path, help="also write run()'s dict to this file")
    a = ap.parse_args()
    kw = {"worlds": tuple(tuple(int(v) for v in w.split(":")) for w in a.worlds), "frames": a.frames, "steps": a.steps, "samples": a.samples, "out": a.out,
          "seed": a.seed}
    result = run(**kw)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(result, indent=2) + "\n")
    sys.stdout.write(markdown(result))
