"""Plots a person would rather look at than read: training curves from progress.jsonl."""

from __future__ import annotations

from pathlib import Path

from pixelpilot.reporting.mpl import plt

from pixelpilot.core.io import atomic_write
from pixelpilot.reporting.logger import read_progress


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    path = Path(path)
    atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, bbox_inches="tight", format=path.suffix[1:] or "png"))
    plt.close(fig)
    return path


def plot_training_curve(progress_jsonl: str | Path, out_png: str | Path, title: str = "training") -> Path:
    rows = read_progress(Path(progress_jsonl))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    def series(key):
        pts = [(r["step"], r[key]) for r in rows if r.get(key) is not None]
        return ([p[0] for p in pts], [p[1] for p in pts])
    ax = axes[0]
    ax.plot(*series("episode_return"), ".", alpha=0.35, label="episodes in window")
    ax.plot(*series("return_recent_100"), "-", label="mean of last 100")
    evals = read_progress(Path(progress_jsonl).with_name("evaluations.jsonl"))
    if evals:
        ax.plot([r["step"] for r in evals], [r["mean_return"] for r in evals], "o-", color="black",
                label="evaluation (greedy)")
    ax.set_xlabel("env steps"); ax.set_ylabel("episode return"); ax.legend(fontsize=8); ax.grid(alpha=0.3)
    ax = axes[1]
    ax.plot(*series("loss"), "-", color="tab:red")
    ax.set_xlabel("env steps"); ax.set_ylabel("TD loss"); ax.set_yscale("log"); ax.grid(alpha=0.3)
    ax = axes[2]
    ax.plot(*series("mean_q"), "-", color="tab:green", label="mean Q")
    ax.set_xlabel("env steps"); ax.set_ylabel("mean Q"); ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(*series("epsilon"), "--", color="gray", label="epsilon")
    ax2.set_ylabel("epsilon")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out_png)
