"""Report of an illumination run: the paper's figures (1b, 2, 6, 7, 9) and the metrics table.

Everything is written with atomic writes into ``out``: ``report.md`` and one PNG per figure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from pixelpilot.reporting.mpl import plt
import numpy as np  # noqa: E402

from pixelpilot.worlds.illumination.env import ACTION_NAMES, EnvData  # noqa: E402
from pixelpilot.tasks.illumination.protocol import METRIC_KEYS, Trace  # noqa: E402
from pixelpilot.core.io import atomic_write, atomic_write_text  # noqa: E402
from pixelpilot.reporting.plots import plot_training_curve


def _save(fig, path: Path) -> Path:
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, bbox_inches="tight", format="png"))
    plt.close(fig)
    return path


def fig1b_extremes(data: EnvData, out: Path) -> Path:
    """Paper Fig. 1b: each vehicle under the lowest and the highest setting, side by side."""
    V = len(data.vehicles)
    fig, axes = plt.subplots(V, 2, figsize=(5, 2.4 * V), squeeze=False)
    for v in range(V):
        for j, s in enumerate((0, data.shape[1] - 1)):
            ax = axes[v, j]
            ax.imshow(data.images[v, s, 0].transpose(1, 2, 0), interpolation="nearest")
            l1, l2 = data.lamps[v, s]
            ax.set_title(f"{data.vehicles[v]}: lamps {l1}/{l2}", fontsize=8)
            ax.axis("off")
    fig.suptitle("lowest and highest illumination setting (paper Fig. 1b)", fontsize=9)
    return _save(fig, out)


def fig2_metric(data: EnvData, v: int, out: Path) -> Path:
    """Paper Fig. 2: quality q (a), luminance (b), user weight (c), entropy (d) vs sorted setting."""
    t = {k: a[v].mean(-1) for k, a in data.terms.items()}
    x = np.arange(data.shape[1])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6))
    zone = t["q"] >= 0
    panels = (("q", "(a) quality q = w1 E + w2 L_w + c"), ("luminance", "(b) luminance L (L* >= 230)"),
              ("weight", "(c) user-feedback weight"), ("entropy", "(d) entropy E (bits)"))
    for ax, (key, title) in zip(axes.ravel(), panels):
        ax.plot(x, t[key], lw=1)
        ax.fill_between(x, 0, 1, where=zone, transform=ax.get_xaxis_transform(), color="tab:green", alpha=0.15,
                        label="q >= 0 (zone)")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("setting, sorted by combined level", fontsize=8)
    axes[0, 0].axhline(0.0, color="red", ls="--", lw=1, label="threshold q = 0")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"quality metric for {data.vehicles[v]} (mean over captures, c = {data.c:.3f})", fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def _zone_band(tr: Trace) -> tuple[float, float]:
    lv = tr.zone_levels[tr.zone_any]
    return (float(lv.min()), float(lv.max())) if len(lv) else (np.nan, np.nan)


def fig7_time(traces: Sequence[Trace], out: Path, title: str) -> Path:
    """Paper Fig. 7/8: combined level vs iteration, zone band, abrupt-change markers."""
    fig, axes = plt.subplots(len(traces), 1, figsize=(11, 2.3 * len(traces)), squeeze=False)
    for ax, tr in zip(axes[:, 0], traces):
        t = np.arange(len(tr.level))
        lo, hi = _zone_band(tr)
        ax.axhspan(lo, hi, color="tab:green", alpha=0.15, label="target zone (levels with q >= 0)")
        ax.plot(t, tr.level, lw=0.8, color="tab:blue", label="combined level")
        for tc in np.flatnonzero(tr.abrupt):
            ax.axvline(tc, color="red", lw=0.8)
        ax.set_ylabel("level", fontsize=8)
        ax.set_title(f"{tr.vehicle}: in zone {tr.in_zone[1:].mean():.3f}", fontsize=9)
    axes[-1, 0].set_xlabel("iteration")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def fig9_zoom(traces: Sequence[Trace], out: Path, before: int = 2, after: int = 13) -> Path:
    """Paper Fig. 9: steps around the first abrupt change, with the action taken at each step."""
    fig, axes = plt.subplots(1, len(traces), figsize=(4.2 * len(traces), 3.2), squeeze=False)
    sign = {0: "-1", 1: "0", 2: "+1"}
    for ax, tr in zip(axes[0], traces):
        changes = np.flatnonzero(tr.abrupt)
        tc = int(changes[0]) if len(changes) else 0
        a, b = max(tc - before, 0), min(tc + after, len(tr.actions))
        t = np.arange(a, b + 1)
        lo, hi = _zone_band(tr)
        ax.axhspan(lo, hi, color="tab:green", alpha=0.15)
        ax.plot(t, tr.level[a: b + 1], "o-", ms=3, lw=1)
        ax.axvline(tc, color="red", lw=0.8)
        for ti in range(a, b):
            ax.annotate(sign[int(tr.actions[ti])], (ti, tr.level[ti]), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=7)
        ax.set_title(f"{tr.vehicle}: change at t={tc}", fontsize=9)
        ax.set_xlabel("iteration (label: action, +1 increase, -1 decrease, 0 none)", fontsize=7)
    axes[0, 0].set_ylabel("combined level")
    fig.tight_layout()
    return _save(fig, out)


def fig6_training(progress_jsonl: Path, out: Path) -> Path | None:
    """Paper Fig. 6: the per-episode (normalised) return during training."""
    if not Path(progress_jsonl).is_file():
        return None

    return plot_training_curve(progress_jsonl, out, title="illumination: training (paper Fig. 6)")


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3f}"
    return str(x)


def metrics_table(metrics: dict) -> str:
    """Markdown table: DQN and every baseline, on test images and on unseen vehicles."""
    head = ("policy", "set", *METRIC_KEYS)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = [("dqn", metrics)] + [(k, v) for k, v in metrics.get("baselines", {}).items()]
    for name, m in rows:
        for group in ("test", "unseen"):
            g = m.get(group)
            if g:
                lines.append("| " + " | ".join([name, group, *(_fmt(g.get(k)) for k in METRIC_KEYS)]) + " |")
    return "\n".join(lines)


def per_vehicle_table(metrics: dict) -> str:
    head = ("vehicle", *METRIC_KEYS)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v, m in metrics.get("per_vehicle", {}).items():
        lines.append("| " + " | ".join([v, *(_fmt(m.get(k)) for k in METRIC_KEYS)]) + " |")
    return "\n".join(lines)


def write_report(out: Path, metrics: dict, train_data: EnvData, test_traces: Sequence[Trace],
                 unseen_traces: Sequence[Trace], progress_jsonl: Path | None, notes: Sequence[str] = ()) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = {
        "fig1b_extremes.png": fig1b_extremes(train_data, out / "fig1b_extremes.png"),
        "fig2_quality_metric.png": fig2_metric(train_data, 0, out / "fig2_quality_metric.png"),
        "fig7_time_test.png": fig7_time(test_traces, out / "fig7_time_test.png",
                                        "DQN on test images of the training vehicles (paper Fig. 7/8)"),
        "fig7_time_unseen.png": fig7_time(unseen_traces, out / "fig7_time_unseen.png",
                                          "DQN on unseen vehicles") if unseen_traces else None,
        "fig9_zoom.png": fig9_zoom(test_traces, out / "fig9_zoom.png"),
        "fig6_training.png": fig6_training(progress_jsonl, out / "fig6_training.png") if progress_jsonl else None,
    }
    g = metrics.get("goals", {})
    md = [
        "# Illumination: autonomous lighting for vehicle documentation (paper 000)", "",
        f"Training vehicles: {', '.join(train_data.vehicles)}; unseen: "
        f"{', '.join(metrics.get('unseen_vehicles', [])) or '-'}. Quality shift c = {train_data.c:.4f} "
        f"(calibrated on the training images). Step: {metrics.get('step_size')} settings per action.", "",
        "## Goals", "",
        *(f"- {k}: {'met' if v['met'] else 'NOT met'} ({_fmt(v['value'])} vs {v['target']})" for k, v in g.items()),
        "", "## Metrics against the baselines", "",
        "Same sequence (seeds, captures, abrupt jumps) for every policy; "
        f"{metrics.get('iterations')} iterations per vehicle, an abrupt change every "
        f"{metrics.get('abrupt_interval')} steps.", "",
        metrics_table(metrics), "", "## DQN per vehicle", "", per_vehicle_table(metrics), "",
        f"Training: {_fmt(metrics.get('training', {}).get('wall_clock_s'))} s wall-clock, "
        f"{metrics.get('training', {}).get('env_steps')} env steps.", "",
    ]
    md += [f"- {n}" for n in notes]
    md += ["", "## Figures", ""]
    captions = {
        "fig1b_extremes.png": "Lowest and highest setting (paper Fig. 1b)",
        "fig2_quality_metric.png": "Quality metric against the sorted settings, threshold dashed (paper Fig. 2)",
        "fig6_training.png": "Training curve (paper Fig. 6)",
        "fig7_time_test.png": "Level against iteration, zone band, abrupt changes in red (paper Fig. 7/8)",
        "fig7_time_unseen.png": "The same on unseen vehicles",
        "fig9_zoom.png": "Around the first abrupt change, with the action at each step (paper Fig. 9); actions: "
                         + ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES)),
    }
    for name, path in figs.items():
        if path is not None:
            md += [f"### {captions[name]}", "", f"![{name}]({name})", ""]
    return atomic_write_text(out / "report.md", "\n".join(md) + "\n")
