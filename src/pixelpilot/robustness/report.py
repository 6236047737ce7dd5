"""The attack report: metrics.json, report.md and figures a person can read at a glance.

- ``rewards.png``: moving-average reward per step under each attack against the clean baseline,
  one panel per attack family (paper 004 Figs. 3-5 plot moving-average reward against the baseline;
  with tens of evaluation episodes, not thousands, we average over episodes at each step and smooth
  over steps instead of over episodes).
- ``actions.png``: the action distribution under each attack over the clean one (the paper finds
  its agent falls back to "stop" when data is missing).
- ``saliency.png``: for image agents, the mean |gradient| of the greedy Q-value over a few clean
  frames, overlaid on the first.
- ``report.md``: attacks ranked by damage (drop in return, then in the task metric), the per-sensor
  table for dict-observation agents, the detector's rates when it ran.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from pixelpilot.reporting.mpl import plt
from pixelpilot.core.io import atomic_write_json
from pixelpilot.reporting.plots import save_figure
from pixelpilot.robustness.saliency import saliency_maps
from pixelpilot.robustness.saliency import gradient_share

FAMILIES = [
    ("denial of service", ("dos",)),
    ("replay", ("replay",)),
    ("false data", ("noise", "occlude", "freeze", "pixel")),
    ("adversarial", ("fgsm", "pgd", "transfer")),
    ("action channel", ("action_drop", "action_delay")),
]


def mean_reward_per_step(rewards: list[np.ndarray]) -> np.ndarray:
    """Mean over the episodes still running at each step."""
    t_max = max((len(r) for r in rewards), default=0)
    total, count = np.zeros(t_max), np.zeros(t_max)
    for r in rewards:
        total[: len(r)] += r
        count[: len(r)] += 1
    return total / np.maximum(count, 1)


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (shorter windows at the start)."""
    if x.size == 0:
        return x
    c = np.cumsum(np.insert(x.astype(np.float64), 0, 0.0))
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def _plt():
    return plt


def plot_rewards(path: Path, clean_log, logs: dict, metrics: dict) -> Path | None:
    plt = _plt()
    panels = [(name, [t for t in logs if metrics["attacks"][t]["kind"] in kinds]) for name, kinds in FAMILIES]
    panels = [(n, ts) for n, ts in panels if ts]
    if not panels:
        return None
    base = mean_reward_per_step(clean_log.rewards)
    window = max(1, base.size // 25)
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False, sharey=True)
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    for ax, (name, texts) in zip(axes.ravel(), panels):
        ax.plot(moving_average(base, window), color="black", lw=2, label="clean")
        for t in texts:
            ax.plot(moving_average(mean_reward_per_step(logs[t].rewards), window), lw=1.2, label=t)
        ax.set_title(name)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for r in range(rows):
        axes[r][0].set_ylabel(f"reward, moving average ({window} steps)")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_actions(path: Path, metrics: dict) -> Path:
    plt = _plt()
    texts = list(metrics["attacks"])
    n = len(texts)
    cols = min(4, max(n, 1))
    rows = max(1, -(-n // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False, sharey=True)
    p0 = np.asarray(metrics["clean"]["action_distribution"])
    x = np.arange(p0.size)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, t in zip(axes.ravel(), texts):
        ax.axis("on")
        p = np.asarray(metrics["attacks"][t]["action_distribution"])
        ax.bar(x, p, color="tab:red", alpha=0.75, label="attacked")
        ax.step(
            np.append(x, x[-1] + 1) - 0.5, np.append(p0, p0[-1]), where="post", color="black", label="clean"
        )
        ax.set_title(f"{t}\nshift (TV) {metrics['attacks'][t]['action_shift_tv']:.2f}", fontsize=7)
        ax.set_xticks(x)
        ax.set_ylim(0, 1)
    axes[0][0].legend(fontsize=6)
    axes[0][0].set_ylabel("share of actions")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_saliency(path: Path, policy, frames: list[Any], space) -> Path | None:
    import gymnasium as gym


    if not frames:
        return None
    batch = (
        {k: np.stack([f[k] for f in frames]) for k in frames[0]}
        if isinstance(frames[0], dict)
        else np.stack(frames)
    )
    maps = saliency_maps(policy.network, batch, space)
    if not maps:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2 * len(maps), figsize=(3.2 * 2 * len(maps), 3.2), squeeze=False)
    for j, (key, m) in enumerate(maps.items()):
        first = frames[0][key] if isinstance(space, gym.spaces.Dict) else frames[0]
        img = first.reshape(-1, *first.shape[-2:])[-3:] if first.ndim > 2 else first
        img = np.transpose(img, (1, 2, 0)) if img.shape[0] == 3 else img[0]
        name = key or "observation"
        axes[0][2 * j].imshow(img, cmap=None if img.ndim == 3 else "gray")
        axes[0][2 * j].set_title(f"{name}: frame", fontsize=8)
        axes[0][2 * j + 1].imshow(img, cmap=None if img.ndim == 3 else "gray")
        axes[0][2 * j + 1].imshow(m, cmap="inferno", alpha=0.6, vmin=0.0, vmax=1.0)
        axes[0][2 * j + 1].set_title(f"{name}: |dQ/dpixel| over {len(frames)} frames", fontsize=8)
        for ax in axes[0][2 * j : 2 * j + 2]:
            ax.axis("off")
    fig.tight_layout()
    return save_figure(fig, path)


# --------------------------------------------------------------------------- markdown
def _f(x, fmt="{:.3g}") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not np.isfinite(x):
        return "-"
    return fmt.format(x)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _summary_lines(metrics: dict) -> list[str]:
    c, task = metrics["clean"], metrics["task_metric"]
    lines = [
        f"# Attack analysis: {metrics['run']}",
        "",
        f"Env `{metrics['env_id']}`, checkpoint `{metrics['checkpoint']}` "
        f"(step {metrics['checkpoint_step']}), {metrics['episodes']} episodes, "
        f"seeds {metrics['seeds'][0]}..{metrics['seeds'][-1]} for every attack, "
        f"epsilon {metrics['epsilon']}.",
        "",
        f"**Clean**: return {_f(c['mean_return'])} (95 % CI {_f(c['return_ci95'][0])} .. "
        f"{_f(c['return_ci95'][1])})"
        + (f", {task} {_f(c.get(task))}" if task else "")
        + f", failures {_pct(c['failure_rate'])}.",
        "",
        f"Failure: {metrics['failure_rule']}.",
        "",
    ]
    ranking = metrics["ranking"]
    if ranking:
        worst = metrics["attacks"][ranking[0]]
        lines += [
            f"**Most damaging**: `{ranking[0]}`: return {_f(worst['mean_return'])} "
            f"({_pct(worst['return_retained'])} of clean).",
            "",
        ]
    for t, m in metrics["attacks"].items():
        if m["kind"] == "pgd":
            lines += [
                f"**PGD** `{t}`: return {_f(c['mean_return'])} -> {_f(m['mean_return'])} "
                f"(drop {_f(m['return_drop'])}, {_pct(m['return_retained'])} of clean kept)."
            ]
    return lines


def _ranking_lines(metrics: dict) -> list[str]:
    task = metrics["task_metric"]
    lines = ["", "## Attacks ranked by damage", ""]
    head = ["#", "attack", "return [95 % CI]", "drop", "kept"]
    if task:
        head += [task, "change"]
    head += ["failures", "attacked", "action shift (TV)", "time vs clean"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, t in enumerate(metrics["ranking"], 1):
        m = metrics["attacks"][t]
        row = [
            str(i),
            f"`{t}`",
            f"{_f(m['mean_return'])} [{_f(m['return_ci95'][0])}, {_f(m['return_ci95'][1])}]",
            _f(m["return_drop"]),
            _pct(m["return_retained"]),
        ]
        if task:
            row += [_f(m.get(task)), _f(m.get(f"{task}_change"), "{:+.3g}")]
        row += [
            _pct(m["failure_rate"]),
            _pct(m["attacked_fraction"]),
            _f(m["action_shift_tv"], "{:.2f}"),
            _f(m.get("time_ratio_vs_clean"), "{:.2f}x"),
        ]
        lines.append("| " + " | ".join(row) + " |")
    for t, why in metrics.get("skipped", {}).items():
        lines += ["", f"Skipped `{t}`: {why}"]
    never = [t for t, m in metrics["attacks"].items() if m["attacked_fraction"] == 0]
    if never:
        lines += [
            "",
            "Never active (episodes ended before the attack began): " + ", ".join(f"`{t}`" for t in never),
        ]
    return lines


def _sensor_lines(s: dict | None) -> list[str]:
    if not s:
        return []
    lines = [
        "",
        "## Per-sensor attacks (paper 004 Figs. 4-5)",
        "",
        "| target | DoS return | DoS kept | replay return | replay kept |",
        "|---|---|---|---|---|",
    ]
    for name, row in s["rows"].items():
        d, r = row["dos"], row["replay"]
        lines.append(
            f"| {name} | {_f(d and d['mean_return'])} | {_pct(d and d['return_retained'])} | "
            f"{_f(r and r['mean_return'])} | {_pct(r and r['return_retained'])} |"
        )
    if s["most_relied_on"]:
        lines += [
            "",
            f"The agent depends most on **{s['most_relied_on']}**: cutting it off costs the most "
            "return (the paper's argument for the semantic camera over the LiDAR).",
        ]
    if s.get("gradient_share"):
        lines += [
            "",
            "Share of the greedy Q-value's input gradient per sensor: "
            + ", ".join(f"{k} {_pct(v)}" for k, v in s["gradient_share"].items())
            + ".",
        ]
    return lines


def _detector_lines(metrics: dict) -> list[str]:
    det, c = metrics.get("detector"), metrics["clean"]
    if not det:
        return []
    cd = c.get("detector", {})
    lines = [
        "",
        "## Replay / freeze detector",
        "",
        f"Calibrated on {len(det['calibration_seeds'])} separate clean episodes: still run "
        f"{det['still_threshold']} identical readings, replay run {det['replay_threshold']} "
        f"(window {det['window']}), {det['tile']}x{det['tile']} block CUSUMs "
        f"{det['freeze_cusum_threshold_nats']:.1f} / {det['replay_cusum_threshold_nats']:.1f} nats "
        "(freeze / replay); "
        f"fallback `{det['fallback']}`. False-positive rate on the clean evaluation episodes: "
        f"**{_pct(cd.get('false_positive_rate'))}**; clean return with the fallback: "
        f"{_f(c.get('defended', {}).get('mean_return'))}.",
        "",
        "| attack | detection rate | return | return with fallback |",
        "|---|---|---|---|",
    ]
    for t in metrics["ranking"]:
        m = metrics["attacks"][t]
        if "detector" in m:
            lines.append(
                f"| `{t}` | {_pct(m['detector']['detection_rate'])} | {_f(m['mean_return'])} | "
                f"{_f(m.get('defended', {}).get('mean_return'))} |"
            )
    return lines


CHOICES = [
    "## Choices where paper 004 is silent",
    "",
    "- DoS fills lost readings with zeros (`fill=zeros`), the last genuine reading (`hold`) or a grey "
    '"no signal" frame (`nodata`); 50 % disruption is a fixed duty cycle (half of every 10 steps); '
    "random DoS starts with probability `frequency` per step and lasts `duration` steps.",
    "- Replay records the first `record` readings of the episode and plays them back in a loop.",
    "- eps is a fraction of the pixel range (4/255 = 4 grey levels); adversarial images are rounded "
    "back to whole grey levels inside the budget. FGSM/PGD maximise the cross-entropy of softmax(Q) "
    "against the greedy action (untargeted) or minimise it for `target` (Huang et al. 2017).",
    "- The one-pixel attack draws its pixel and colour at random (no search).",
    "",
]


def video_lines(videos: list[dict] | None, folder: str = "videos") -> list[str]:
    """A GIF per video (its first steps), linked to the whole MP4."""
    if not videos:
        return []
    lines = ["", "## Videos", "", "Clean (left) and attacked (right) on the same seed; the attacked half shows "
             "the perturbation stretched to full grey. Each GIF is the first steps; click it for the MP4.", ""]
    for v in videos:
        title = f"{v['attack']}, seed {v['seed']}: return {v['clean_return']:.3g} clean, {v['attacked_return']:.3g} attacked"
        still = f"![{title}]({folder}/{v['gif']})" if v.get("gif") else title
        lines += [f"[{still}]({folder}/{v['mp4']})", ""]
    return lines


def render_markdown(metrics: dict, figures: dict[str, str]) -> str:
    lines = _summary_lines(metrics) + _ranking_lines(metrics) + _sensor_lines(metrics.get("sensors"))
    lines += _detector_lines(metrics) + video_lines(metrics.get("videos")) + ["", "## Figures", ""]
    for title, name in figures.items():
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    return "\n".join(lines + CHOICES)


def write_report(out: Path, metrics: dict, clean_log, logs: dict, policy, space, videos=None) -> None:
    """Figures and report.md into a temporary folder beside ``out`` first, then moved into ``out``;
    metrics.json last, so a failure leaves no half-written report (an existing OUT keeps its files).
    ``videos(folder) -> [written]``: the attack videos, made in the temporary folder's ``videos/``."""
    import gymnasium as gym


    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        figures: dict[str, str] = {}
        if plot_rewards(tmp / "rewards.png", clean_log, logs, metrics):
            figures["Moving-average reward under attack vs clean"] = "rewards.png"
        if metrics["attacks"]:
            plot_actions(tmp / "actions.png", metrics)
            figures["Action distributions (bars) vs clean (line)"] = "actions.png"
        if plot_saliency(tmp / "saliency.png", policy, clean_log.frames, space):
            figures["Saliency of the greedy Q-value"] = "saliency.png"
        if metrics.get("sensors") and isinstance(space, gym.spaces.Dict) and clean_log.frames:
            batch = {k: np.stack([f[k] for f in clean_log.frames]) for k in clean_log.frames[0]}
            metrics["sensors"]["gradient_share"] = gradient_share(policy.network, batch, space)
        if videos is not None:
            metrics["videos"] = videos(tmp / "videos")
        metrics["files"] = sorted([*figures.values(), "report.md", "metrics.json"])
        (tmp / "report.md").write_text(render_markdown(metrics, figures))
        out.mkdir(exist_ok=True)
        for name in [*figures.values(), "report.md"]:
            os.replace(tmp / name, out / name)
        if videos is not None:
            shutil.rmtree(out / "videos", ignore_errors=True)
            os.replace(tmp / "videos", out / "videos")
        atomic_write_json(out / "metrics.json", metrics)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
