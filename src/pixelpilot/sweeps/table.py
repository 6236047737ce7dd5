"""The sweep's results: the final metric per setting over seeds, as markdown, CSV, JSON and a plot.

Read from the trials' run folders (not from Ray's files), so the table is rebuilt the same way after a
resume: a trial with ``metrics.json`` (its final greedy evaluation, ``pixelpilot evaluate``'s file)
counts; one stopped early by the scheduler, or not finished, is listed with its last step. The
metric is a number in that file (``mean_return`` by default; e.g. ``in_zone_fraction``, which the
illumination world declares); the interval is the 95% Student-t interval of the mean over the
finished seeds.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from pixelpilot.core.io import atomic_write_json, atomic_write_text
from pixelpilot.evaluation.stats import t_ci95
from pixelpilot.reporting.logger import read_progress
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import save_figure
from pixelpilot.runs.folder import RUN_SUBDIR


def _final(run_dir: Path, metric: str) -> float | None:
    f = run_dir / "metrics.json"
    try:
        m = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    v = m.get(metric) if isinstance(m, dict) else None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else None


def _last_step(folder: Path) -> int:
    run_dir = folder / RUN_SUBDIR if (folder / RUN_SUBDIR).is_dir() else folder  # a task's trial: its run inside
    try:
        rows = read_progress(run_dir / "progress.jsonl")
    except Exception:  # a damaged log only loses the step column of an unfinished trial
        return 0
    return int(rows[-1]["step"]) if rows and isinstance(rows[-1].get("step"), int) else 0


def collect(out: Path, plan: dict, metric: str = "mean_return") -> list[dict]:
    rows = []
    for i, name in enumerate(plan["names"]):
        finals, unfinished = {}, {}
        for t in (t for t in plan["trials"] if t["setting"] == i):
            run_dir = out / t["folder"]
            v = _final(run_dir, metric)
            if v is None:
                unfinished[t["seed"]] = _last_step(run_dir)
            else:
                finals[t["seed"]] = v
        vals = list(finals.values())
        lo, hi = t_ci95(vals)
        rows.append({"setting": name, **{k: v for k, v in plan["settings"][i].items()}, "seeds_finished": len(vals),
                     "seeds": len(plan["seeds"]), "metric": metric, "mean": float(np.mean(vals)) if vals else None,
                     "ci95_low": lo if vals else None, "ci95_high": hi if vals else None,
                     "per_seed": finals, "unfinished_at_step": unfinished})
    return rows


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def render_markdown(rows: list[dict], plan: dict, scheduler: str, wall_s: float | None,
                    metric: str = "mean_return") -> str:
    keys = list(plan["grid"])
    lines = [f"# Sweep: {plan['source']}", "",
             f"{len(plan['names'])} settings x {len(plan['seeds'])} seeds (seeds {plan['seeds']}), scheduler "
             f"{scheduler}" + (f", {wall_s:.0f} s wall clock" if wall_s is not None else "") + f". Final metric: `{metric}` of "
             "the greedy evaluation of each trial's final weights (`metrics.json` in its run folder, as "
             "`pixelpilot evaluate` writes it, or the task's own evaluation with `--task`); mean and 95% "
             "Student-t interval over the finished seeds.", "",
             "| setting | " + " | ".join(keys) + f" | finished seeds | {metric} (mean) | 95% CI | per seed | "
             "stopped/unfinished (last step) |",
             "|---|" + "---|" * len(keys) + "---|---|---|---|---|"]
    for r in rows:
        per = ", ".join(f"{s}: {v:.4g}" for s, v in r["per_seed"].items()) or "-"
        unf = ", ".join(f"{s}: {n:,}" for s, n in r["unfinished_at_step"].items()) or "-"
        ci = "-" if r["mean"] is None else f"{r['ci95_low']:.4g} to {r['ci95_high']:.4g}"
        lines.append(f"| `{r['setting']}` | " + " | ".join(str(r[k]) for k in keys)
                     + f" | {r['seeds_finished']}/{r['seeds']} | {_fmt(r['mean'])} | {ci} | {per} | {unf} |")
    lines += ["", "![final metric per setting](final_metric.png)", "",
              "Each trial is a normal run folder (`trials/<setting>/seed_<n>/`: `pixelpilot evaluate --run`, "
              "`train --resume` work on it); Ray Tune's own results are in `ray/tune/`.", ""]
    return "\n".join(lines)


def render_csv(rows: list[dict], plan: dict) -> str:
    buf = io.StringIO()
    keys = list(plan["grid"])
    w = csv.writer(buf)
    w.writerow(["setting", *keys, "seeds_finished", "seeds", "metric", "mean", "ci95_low", "ci95_high"])
    for r in rows:
        w.writerow([r["setting"], *(json.dumps(r[k]) for k in keys), r["seeds_finished"], r["seeds"],
                    r["metric"], r["mean"], r["ci95_low"], r["ci95_high"]])
    return buf.getvalue()


def plot(rows: list[dict], path: Path, metric: str = "mean_return") -> Path:
    fig, ax = plt.subplots(figsize=(max(4.5, 1.3 * len(rows) + 2), 3.6))
    for x, r in enumerate(rows):
        vals = list(r["per_seed"].values())
        if not vals:
            continue
        ax.scatter([x] * len(vals), vals, color="gray", s=14, alpha=0.7, zorder=2)
        lo, hi = r["ci95_low"], r["ci95_high"]
        ax.errorbar([x], [r["mean"]], yerr=[[r["mean"] - lo], [hi - r["mean"]]], fmt="o",
                    color="black", capsize=5, zorder=3)
    ax.set_xticks(range(len(rows)), [r["setting"].split("_", 1)[1][:40] for r in rows], rotation=20, ha="right",
                  fontsize=8)
    ax.set_ylabel(f"final {metric}")
    ax.set_title("final metric per setting (mean, 95% t-CI over seeds; dots: seeds)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def write_results(out: Path, plan: dict, scheduler: str, wall_s: float | None,
                  metric: str = "mean_return") -> list[dict]:
    rows = collect(out, plan, metric)
    atomic_write_json(out / "results.json", {"settings": rows, "metric": metric, "grid": plan["grid"],
                                             "seeds": plan["seeds"], "scheduler": scheduler, "wall_clock_s": wall_s})
    atomic_write_text(out / "results.csv", render_csv(rows, plan))
    plot(rows, out / "final_metric.png", metric)
    atomic_write_text(out / "results.md", render_markdown(rows, plan, scheduler, wall_s, metric))
    return rows


__all__ = ["collect", "render_csv", "render_markdown", "write_results"]
