"""The Atari task's figures and report: learning curves (env steps, wall clock), frames, report.md."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pixelpilot.config import RunConfig
from pixelpilot.core.io import atomic_write, atomic_write_text
from pixelpilot.reporting.logger import read_progress
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import save_figure


class FrameGrabber:
    """Rollout callback: the newest frame of the agent's observation at ``count`` steps of the first
    game, 25 steps apart (the game's first moments, where an untrained agent still plays)."""

    EVERY = 25

    def __init__(self, count: int):
        self.count, self.frames, self.t = count, [], -1

    def on_step(self, slot, episode, seen, action, reward, info) -> None:
        if episode != 0 or len(self.frames) >= self.count:
            return
        self.t += 1
        if self.t % self.EVERY == 0:
            img = np.asarray(seen)
            self.frames.append(img[-1] if img.ndim == 3 else img)   # the last of a stack, (H, W)


def save_frames(frames: list[np.ndarray], path: Path) -> None:
    """The frames side by side, each scaled 3x, as a grey PNG."""
    if not frames:
        return
    strip = np.concatenate([np.pad(f, 2, constant_values=255) for f in frames], axis=1)
    strip = cv2.resize(strip, (strip.shape[1] * 3, strip.shape[0] * 3), interpolation=cv2.INTER_NEAREST)
    ok, buf = cv2.imencode(".png", strip)
    atomic_write(path, lambda p: p.write_bytes(buf.tobytes()))


def plot_curves(run_dir: Path, out_png: Path, title: str) -> Path:
    """Whole-game training returns (mean of the last 100) and evaluations, against env steps and
    against training wall clock."""
    rows = read_progress(run_dir / "progress.jsonl")
    evals = read_progress(run_dir / "evaluations.jsonl")
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    pts = [r for r in rows if r.get("return_recent_100") is not None]
    for ax, key, label in ((axes[0], "step", "env steps"), (axes[1], "time_s", "training wall clock (s)")):
        ax.plot([r[key] for r in pts], [r["return_recent_100"] for r in pts], "-", label="training games, last 100")
        if evals:
            x = [r["step"] if key == "step" else r["train_s"] for r in evals]
            ax.plot(x, [r["mean_return"] for r in evals], "o-", color="black", label="evaluation")
        ax.set_xlabel(label)
        ax.set_ylabel("game score (unclipped)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out_png)


def write_report(path: Path, cfg: RunConfig, m: dict, frames: bool) -> None:
    p, ref, lo_hi = m["protocol"], m["reference"], m["return_ci95"]
    hns = "n/a (the game is not in the published tables)" if m["human_normalised"] is None else \
        f"{m['human_normalised']:.3f} (random {ref['random']:g}, human {ref['human']:g})"
    standard = "the standard protocol" if p["standard"] else "NOT the standard protocol (sticky 0.25, 30 no-ops, " \
        "108,000 frames)"
    lines = [
        f"# {cfg.name}: {m['env_id']}", "",
        f"Trained {m['train_env_steps']:,} env steps ({cfg.agent.algo}, {cfg.env.vectorization} envs) in "
        f"{m['train_wall_clock_s']:.1f} s; evaluated checkpoint `{m['checkpoint']}` (step {m['checkpoint_step']:,}).", "",
        f"Evaluation: {m['episodes']} whole games, epsilon {m['epsilon']:g}, sticky actions "
        f"{p['repeat_action_probability']:g}, up to {p['noop_max']} no-op starts, at most {p['max_frames']:,} "
        f"frames a game: {standard}.", "",
        "| metric | value |", "|---|---|",
        f"| mean score (unclipped) | {m['mean_return']:.2f} (95% CI {lo_hi[0]:.2f} to {lo_hi[1]:.2f}) |",
        f"| human-normalised | {hns} |",
        f"| mean game length (agent steps) | {m['mean_length']:.1f} |", "",
        f"Reference scores: {m['scores_source']}", "",
        "![learning curve](learning_curve.png)", "",
    ]
    if frames:
        lines += ["Frames the agent saw (first evaluation game, every 25 steps):", "", "![frames](frames.png)", ""]
    atomic_write_text(path, "\n".join(lines))


__all__ = ["FrameGrabber", "plot_curves", "save_frames", "write_report"]
