"""Is the checkpoint the periodic evaluation picks better than the last one, on held-out episodes?

For finished ``pixelpilot run TASK --out DIR`` folders: the task's own final evaluation (its held-out
episodes, its metric) of ``checkpoints/best`` and of the last checkpoint, side by side, plus the periodic
evaluation's figure at each (evaluations.jsonl). Writes nothing into the folders; prints a markdown table
and, with ``--json FILE``, every figure.

    .venv/bin/python benchmarks/checkpoint_pick.py navigation /work/runs/nav-s0 /work/runs/nav-s1 ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pixelpilot.core import gl  # noqa: E402,F401  (triton before the first GL context)
from pixelpilot.evaluation.policy import load_policy  # noqa: E402
from pixelpilot.runs import load_counters  # noqa: E402
from pixelpilot.runs.checkpoints import saved_config  # noqa: E402
from pixelpilot.reporting.logger import read_progress  # noqa: E402
from pixelpilot.tasks.registry import TaskOptions, get_task  # noqa: E402
from pixelpilot.tasks.runner import finite, load_task  # noqa: E402


def periodic_at(run_dir: Path, step: int, metric: str):
    """The periodic evaluation's ``metric`` at ``step`` (None if it did not evaluate there)."""
    rows = [r for r in read_progress(run_dir / "evaluations.jsonl") if r.get("step") == step]
    return rows[-1].get(metric) if rows else None


def measure(task_name: str, out: Path) -> dict:
    task = get_task(task_name)
    seed = saved_config(out / "run").train.seed
    run = load_task(task, TaskOptions(out=out, seed=seed, quiet=True))
    if task.prepare is not None:
        task.prepare(run)
    run.counters = load_counters(run.run_dir)
    row = {"out": str(out), "seed": seed, "metric": task.metric, "mode": task.mode}
    for checkpoint in ("best", "latest"):
        run.checkpoint = checkpoint
        policy = load_policy(run.run_dir, checkpoint=checkpoint)
        metrics = finite(task.evaluate(policy, run.train_cfg, run.settings, run))
        best_metric = run.train_cfg.eval.best_metric
        row[checkpoint] = {"step": policy.step, "held_out": metrics[task.metric],
                           "periodic": periodic_at(run.run_dir, policy.step, best_metric),
                           "periodic_metric": best_metric}
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("task")
    p.add_argument("outs", nargs="+", type=Path)
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
    rows = [measure(a.task, out) for out in a.outs]
    sign = 1 if rows[0]["mode"] == "max" else -1
    print(f"| run | seed | best: step | periodic {rows[0]['best']['periodic_metric']} | held-out "
          f"{rows[0]['metric']} | latest: step | periodic | held-out | best better |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        b, last = r["best"], r["latest"]
        diff = sign * (b["held_out"] - last["held_out"])
        better = "same checkpoint" if b["step"] == last["step"] else ("yes" if diff > 0 else "equal" if diff == 0 else "no")
        print(f"| {r['out']} | {r['seed']} | {b['step']:,} | {b['periodic']} | {b['held_out']:.4f} | "
              f"{last['step']:,} | {last['periodic']} | {last['held_out']:.4f} | {better} |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
