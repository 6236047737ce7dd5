"""Navigation benchmarks (issue 4 goals): batched env steps/s (numpy on CPU, torch on CPU and on CUDA
when there is one), the default task's training wall-clock and test success, and the real-only vs
dream-augmented comparison over seeds.

    .venv/bin/python benchmarks/bench_navigation.py [--skip-compare] [--seeds 0 1 2] [--out runs/bench-navigation]

``main()`` returns the markdown section for BENCHMARKS.md (benchmarks/run_all.py calls it).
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

from pixelpilot.worlds.navigation.env import NavigationEnv, NavigationVectorEnv
from pixelpilot.worlds.navigation.torch_env import TorchNavigationBatch

ROOT = Path(__file__).resolve().parents[1]


def _steps_per_s(step, n_envs: int, steps: int) -> float:
    step(0)  # warm-up
    t = time.perf_counter()
    for i in range(steps):
        step(i)
    return n_envs * steps / (time.perf_counter() - t)


def bench_env(num_envs: int = 256, steps: int = 400) -> list[dict]:
    """Random actions (episodes end and reset often: resets, with layout generation, are included)."""
    rows = []
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 4, size=(steps + 1, num_envs))
    for size in (84, 24):
        for copy in (True, False):
            env = NavigationVectorEnv(num_envs=num_envs, size=size, copy=copy)
            env.reset(seed=0)
            sps = _steps_per_s(lambda i: env.step(acts[i]), num_envs, steps)
            rows.append({"env": f"numpy batch{'' if copy else ' (no copy)'}", "size": size, "num_envs": num_envs,
                         "device": "cpu", "steps_per_s": sps})
        single = NavigationEnv(size=size)
        single.reset(seed=0)

        def one(i, e=single):
            _, _, term, trunc, _ = e.step(int(acts[i % len(acts), 0]))
            if term or trunc:
                e.reset()
        rows.append({"env": "OpenCV single env", "size": size, "num_envs": 1, "device": "cpu",
                     "steps_per_s": _steps_per_s(one, 1, steps * 10)})
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        for dev in devices:
            for n in ([num_envs] if dev == "cpu" else [num_envs, 4096]):
                tb = TorchNavigationBatch(n, device=dev, size=size)
                tb.reset(seed=0)
                ta = torch.as_tensor(np.random.default_rng(1).integers(0, 4, size=(steps + 1, n)), device=dev)

                def tstep(i, tb=tb, ta=ta):
                    tb.step(ta[i])
                if dev == "cuda":
                    torch.cuda.synchronize()
                sps = _steps_per_s(tstep, n, steps)
                name = torch.cuda.get_device_name() if dev == "cuda" else "cpu"
                rows.append({"env": "torch batch", "size": size, "num_envs": n, "device": name, "steps_per_s": sps})
    return rows


def run_compare(out: Path, seeds: list[int]) -> dict:
    from pixelpilot.tasks.registry import TaskOptions
    from pixelpilot.tasks.runner import run_task
    return run_task("navigation-compare", TaskOptions(out=out, overrides=[f"task.compare_seeds={json.dumps(seeds)}"],
                                                      quiet=True))


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-compare", action="store_true")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-navigation")
    args = ap.parse_args(argv or [])
    torch.set_num_threads(1)
    lines = ["## Navigation (issue 4)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, torch "
             f"{torch.__version__}, one torch thread. Command: `.venv/bin/python benchmarks/bench_navigation.py` "
             "(or `make bench`).", "",
             "### Batched env (random actions, resets included; goal >= 200k steps/s with numpy)", "",
             "| env | world | envs | device | steps/s |", "|---|---|---|---|---|"]
    for r in bench_env():
        lines.append(f"| {r['env']} | {r['size']}x{r['size']} | {r['num_envs']} | {r['device']} | "
                     f"{r['steps_per_s']:,.0f} |")
        print(r, flush=True)
    lines.append("")
    if not args.skip_compare:
        s = run_compare(args.out, args.seeds)
        shown = args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out
        lines += ["### Real-only vs dream-augmented (configs/navigation.yaml, test layouts)", "",
                  f"`pixelpilot run navigation-compare --out {shown}` with seeds {s['seeds']}; report and "
                  f"plot in `{shown}/report.md`. Each run's test success is over 300 episodes on test "
                  "layouts (never trained on, never used to pick the checkpoint); the CI is over seeds.", "",
                  "| variant | test success mean (95% CI) | real steps to "
                  f"{s['target']:.2f} (validation), per seed | real env steps | dream env steps | training wall clock per run |",
                  "|---|---|---|---|---|---|"]
        for name in ("real", "dream"):
            v = s[name]
            lo, hi = v["success_rate_ci95"]
            lines.append(f"| {name} | {v['success_rate_mean']:.3f} ({lo:.3f} to {hi:.3f}) | {v['steps_to_target']} | "
                         f"{v['real_env_steps']:,} | {v['dream_env_steps']:,} | {v['wall_clock_s_mean']:.0f} s |")
        lines += ["", "Real env steps to reach each validation success level (mean over seeds; - : not every seed "
                  "reached it):", "", "| level | real only | dream | dream / real |", "|---|---|---|---|"]
        for t in s["thresholds"]:
            def mean(v):
                return f"{np.mean(v):,.0f}" if v and all(x is not None for x in v) else "-"
            rr = s["real_steps_ratio_by_threshold"].get(str(t))
            lines.append(f"| {t:.1f} | {mean(s['real']['steps_to_threshold'][str(t)])} | "
                         f"{mean(s['dream']['steps_to_threshold'][str(t)])} | {'-' if rr is None else f'{rr:.2f}'} |")
        ratio = s["real_steps_ratio"]
        lines += ["", (f"Real-step ratio dream / real-only to reach {s['target']:.2f}: **{ratio:.2f}** "
                       f"(goal <= 0.5: {'met' if s['goal']['met'] else 'NOT met'})." if ratio is not None else
                       "Not every run reached the target, so there is no step ratio (goal NOT met)."), "",
                  f"Success goal (>= 0.95 on held-out layouts): real-only {s['real']['success_rate_mean']:.3f}, "
                  f"dream {s['dream']['success_rate_mean']:.3f}: "
                  f"{'met' if min(s['real']['success_rate_mean'], s['dream']['success_rate_mean']) >= 0.95 else 'NOT met'}. "
                  "Wall clocks are for 3 runs training side by side on the 2 cores.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main(sys.argv[1:]))
