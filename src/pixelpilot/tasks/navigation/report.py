"""Report of ``pixelpilot run navigation`` and of the real-only vs dream comparison."""

from __future__ import annotations

from pathlib import Path

import cv2
from pixelpilot.reporting.mpl import plt
import numpy as np  # noqa: E402

from pixelpilot.core.io import atomic_write_text  # noqa: E402
from pixelpilot.envs import make_env  # noqa: E402
from pixelpilot.evaluation.evaluate import bootstrap_ci, load_policy  # noqa: E402
from pixelpilot.evaluation.rollout import rollout  # noqa: E402
from pixelpilot.runs.checkpoints import saved_config  # noqa: E402
from pixelpilot.tasks.navigation.config import test_config  # noqa: E402
from pixelpilot.worlds.navigation.env import make_spec  # noqa: E402
from pixelpilot.reporting.logger import read_progress  # noqa: E402
from pixelpilot.reporting.plots import plot_training_curve, save_figure  # noqa: E402


def plot_success(run_dir: Path, path: Path, title: str) -> Path | None:
    evals = [r for r in read_progress(run_dir / "evaluations.jsonl") if r.get("success_rate") is not None]
    if not evals:
        return None
    steps = [r["step"] for r in evals]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(steps, [r["success_rate"] for r in evals], "o-", label="success (goal reached)")
    ax.plot(steps, [r.get("collision_rate", np.nan) for r in evals], "s--", color="tab:red", label="collision")
    for r in read_progress(run_dir / "progress.jsonl"):
        if r.get("phase") == "sleep":
            ax.axvline(r["step"], color="tab:purple", alpha=0.25, lw=1)
    ax.set_xlabel("real env steps"); ax.set_ylabel("rate on validation layouts"); ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3); ax.legend(fontsize=8)
    ax.set_title(title + (" (purple: sleep phases)" if any(r.get("phase") == "sleep"
                                                         for r in read_progress(run_dir / "progress.jsonl")) else ""))
    return save_figure(fig, path)


class _Paths:
    """The first frame and the agent's cell path of each episode (rollout callback)."""

    def __init__(self):
        self.first: dict[int, np.ndarray] = {}
        self.cells: dict[int, list] = {}

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        self.first[episode] = obs.transpose(1, 2, 0).copy()
        self.cells[episode] = [tuple(info["agent"])]

    def on_step(self, slot: int, episode: int, seen, action: int, reward: float, info: dict) -> None:
        self.cells[episode].append(tuple(info["agent"]))


def trajectories(run_dir: Path, n: int = 6, seed: int = 3_000_000) -> list[tuple[np.ndarray, list, str, float]]:
    """Greedy episodes of the trained agent on test layouts: (first frame HWC, path cells, outcome, return)."""
    best = (run_dir / "checkpoints" / "best").is_dir()
    policy = load_policy(run_dir, checkpoint="best" if best else "latest")
    env = make_env(test_config(policy.config).env, evaluation=True)
    paths = _Paths()
    try:
        ep = rollout([env], lambda obs, slots, infos: policy.act(obs), [seed + i for i in range(n)], [paths])
    finally:
        env.close()
    out = []
    for e, info in enumerate(ep.final_infos):
        outcome = "goal" if info["is_success"] else "collision" if info["collision"] else "timeout"
        out.append((paths.first[e], paths.cells[e], outcome, float(ep.rewards[e].sum())))
    return out


def plot_trajectories(run_dir: Path, path: Path) -> Path:
    kw = saved_config(run_dir).env.kwargs
    spec = make_spec(kw.get("size", 84), kw.get("grid", 12), kw.get("obstacles", (3, 6)),
                     kw.get("obstacle_cells", (1, 3)), kw.get("min_goal_distance", 3), kw.get("margin"))
    eps = trajectories(run_dir)
    scale = max(1, 168 // spec.size)
    fig, axes = plt.subplots(1, len(eps), figsize=(2.3 * len(eps), 2.6))
    for ax, (frame, cells, outcome, ret) in zip(np.atleast_1d(axes), eps):
        img = cv2.resize(frame, (spec.size * scale, spec.size * scale), interpolation=cv2.INTER_NEAREST)
        pts = np.array([[(spec.offset + (c + 0.5) * spec.cell) * scale, (spec.offset + (r + 0.5) * spec.cell) * scale]
                        for r, c in cells], dtype=np.int32)
        cv2.polylines(img, [pts], False, (255, 255, 255), max(1, scale // 2))
        ax.imshow(img); ax.set_xticks([]); ax.set_yticks([])
        ax.set_title(f"{outcome}, {len(cells) - 1} moves\nreturn {ret:.0f}", fontsize=8)
    fig.suptitle("greedy agent on test layouts (white: its path)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_dreams(run_dir: Path, path: Path) -> Path | None:
    f = run_dir / "dream" / "samples.npz"
    if not f.is_file():
        return None
    d = np.load(f)
    dreams, reasons, real = d["dreams"], d["reasons"], d["real"]
    n_real, n_dream = min(8, len(real)), min(24, len(dreams))
    cols = 8
    rows = 1 + int(np.ceil(n_dream / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(1.5 * cols, 1.65 * rows))
    for ax in axes.ravel():
        ax.axis("off")
    for i in range(n_real):
        ax = axes[0, i]
        ax.imshow(real[i].transpose(1, 2, 0), interpolation="nearest"); ax.set_title("real", fontsize=7)
    for j in range(n_dream):
        ax = axes[1 + j // cols, j % cols]
        ax.imshow(dreams[j].transpose(1, 2, 0), interpolation="nearest")
        ok = reasons[j] == "ok"
        ax.set_title(str(reasons[j]), fontsize=7, color="tab:green" if ok else "tab:red")
    frac = float(np.mean(reasons == "ok"))
    fig.suptitle(f"top: real frames; below: dream samples of the last refresh ({frac:.0%} parse into layouts)",
                 fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def write_report(out: Path, run_dir: Path, metrics: dict, task) -> Path:
    dream = "dream_env_steps" in metrics
    title = "navigation (paper 001)" + (", with dreams" if dream else ", real only")
    plot_training_curve(run_dir / "progress.jsonl", out / "training_curve.png", title=title)
    success_png = plot_success(run_dir, out / "success.png", title)
    plot_trajectories(run_dir, out / "trajectories.png")
    dreams_png = plot_dreams(run_dir, out / "dreams.png") if dream else None
    lo, hi = metrics["reward_ci95"]
    lines = [
        f"# {title}", "",
        f"Trained {metrics['real_env_steps']:,} real env steps"
        + (f" and {metrics['dream_env_steps']:,} dream steps in {metrics['sleep_phases']} sleep phases" if dream else "")
        + f" in {metrics['train_wall_clock_s']:.0f} s; evaluated the {metrics['checkpoint']} checkpoint "
          f"(step {metrics['checkpoint_step']:,}) on {metrics['eval_episodes']} episodes of test layouts never "
          "seen in training.", "", *[n + "\n" for n in metrics.get("notes", [])],
        "| metric | value |", "|---|---|",
        f"| success rate | {metrics['success_rate']:.3f} (goal {metrics['goals']['success_rate']['target']}: "
        f"{'met' if metrics['goals']['success_rate']['met'] else 'NOT met'}) |",
        f"| collision rate | {metrics['collision_rate']:.3f} |",
        f"| timeout rate | {metrics['timeout_rate']:.3f} |",
        f"| mean reward | {metrics['mean_reward']:.2f} (95% CI {lo:.2f} to {hi:.2f}) |",
        f"| mean steps | {metrics['mean_steps']:.1f} |",
        f"| real env steps to {metrics['target']:.2f} success (validation) | {metrics['steps_to_target']} |",
    ]
    if dream:
        lines.append(f"| dream samples that parse into layouts | {metrics['dream_valid_fraction']:.3f} "
                     f"({metrics['dream_parse_counts']}) |")
    lines += ["", "![training curve](training_curve.png)", ""]
    if success_png:
        lines += ["![success rate](success.png)", ""]
    lines += ["![trajectories](trajectories.png)", ""]
    if dreams_png:
        lines += ["![dream samples](dreams.png)", ""]
    rows = metrics["table2"]
    if rows:
        shown = rows if len(rows) <= 12 else [rows[int(i)] for i in np.linspace(0, len(rows) - 1, 10).round()]
        lines += [f"## Table 2 layout: mean training reward per {task.table2_block} episodes", "",
                  "| episode | reward | real env step |", "|---|---|---|"]
        lines += [f"| {r['episode']} | {r['reward']:.0f} | {r['step']:,} |" for r in shown]
        lines.append("")
    return atomic_write_text(out / "report.md", "\n".join(lines))


def _mean_or_dash(values: list) -> str:
    return f"{np.mean(values):,.0f}" if values and all(v is not None for v in values) else "-"


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def write_comparison(out: Path, summary: dict) -> Path:
    fig, ax = plt.subplots(figsize=(6.6, 3.8))
    for name, color in (("real", "tab:blue"), ("dream", "tab:purple")):
        runs = summary["runs"][name]
        steps = sorted({e["step"] for r in runs for e in r["evals"]})
        if not steps:
            continue
        # align evaluations by index (every run evaluates at the same intervals)
        n = min(len(r["evals"]) for r in runs)
        xs = [int(np.mean([r["evals"][i]["step"] for r in runs])) for i in range(n)]
        vals = np.array([[r["evals"][i]["success_rate"] or 0.0 for r in runs] for i in range(n)])
        mean = vals.mean(axis=1)
        ci = np.array([bootstrap_ci(v) for v in vals])
        ax.plot(xs, mean, "o-", color=color, label=f"{name} ({len(runs)} seeds)")
        ax.fill_between(xs, ci[:, 0], ci[:, 1], color=color, alpha=0.2)
    ax.axhline(summary["target"], color="gray", ls="--", lw=1)
    ax.set_xlabel("real env steps"); ax.set_ylabel("success rate (validation layouts)")
    ax.set_ylim(-0.02, 1.02); ax.grid(alpha=0.3); ax.legend(fontsize=8)
    ax.set_title("real-only vs dream-augmented at equal real env steps (95% CI over seeds)", fontsize=9)
    save_figure(fig, out / "comparison.png")
    r, d = summary["real"], summary["dream"]
    ratio = summary["real_steps_ratio"]
    lines = [
        "# Navigation: real-only vs dream-augmented training", "",
        f"Seeds {summary['seeds']}; both variants get the same real env step budget "
        f"({r['real_env_steps']:,}); the dream runs also play {d['dream_env_steps']:,} dream steps.", "",
        "| variant | test success (mean, 95% CI) | real steps to reach "
        f"{summary['target']:.2f} on validation, per seed | training wall clock per run |",
        "|---|---|---|---|",
        f"| real only | {r['success_rate_mean']:.3f} ({r['success_rate_ci95'][0]:.3f} to {r['success_rate_ci95'][1]:.3f}) "
        f"| {r['steps_to_target']} | {r['wall_clock_s_mean']:.0f} s |",
        f"| dream | {d['success_rate_mean']:.3f} ({d['success_rate_ci95'][0]:.3f} to {d['success_rate_ci95'][1]:.3f}) "
        f"| {d['steps_to_target']} | {d['wall_clock_s_mean']:.0f} s |", "",
        (f"Dream runs needed {ratio:.2f}x the real env steps of real-only runs to reach {summary['target']:.2f} "
         f"(goal <= 0.5x: {'met' if summary['goal']['met'] else 'NOT met'})." if ratio is not None else
         f"Not every run reached {summary['target']:.2f} success, so no step ratio is given (goal NOT shown)."),
        "",
        "Real env steps to reach each validation success level (mean over seeds; - : not every seed reached it):",
        "",
        "| level | real only | dream | dream / real |", "|---|---|---|---|",
        *[f"| {t:.1f} | {_mean_or_dash(r['steps_to_threshold'][str(t)])} | {_mean_or_dash(d['steps_to_threshold'][str(t)])} "
          f"| {_ratio(summary['real_steps_ratio_by_threshold'].get(str(t)))} |" for t in summary["thresholds"]],
        "", "![comparison](comparison.png)", "",
    ]
    return atomic_write_text(out / "report.md", "\n".join(lines))
