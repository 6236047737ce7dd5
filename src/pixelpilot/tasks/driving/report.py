"""Report of ``pixelpilot run driving``: training curve, frame strip, top-down paths, baselines table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixelpilot.core.io import atomic_write_text
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import plot_training_curve, save_figure
from pixelpilot.tasks.driving.evaluate import AEB_POLICY, Trace
from pixelpilot.worlds.driving.vehicle import ACTION_NAMES

LABELS = {"dqn": "DQN", AEB_POLICY: "DQN + the car's AEB", "lane_keeper": "lane keeper (ground truth)",
          "random": "random"}
COLORS = {"dqn": "tab:blue", AEB_POLICY: "tab:orange", "lane_keeper": "tab:green", "random": "tab:gray"}


def plot_strip(trace: Trace, path: Path) -> Path | None:
    """The DQN's readings on its first held-out episode: the newest semantic frame over its LiDAR BEV."""
    if not trace.readings or not isinstance(trace.readings[0][1], dict):
        return None
    n = len(trace.readings)
    fig, axes = plt.subplots(2, n, figsize=(1.9 * n, 4.0), squeeze=False)
    for j, (step, obs) in enumerate(trace.readings):
        cam, lidar = obs["camera"], obs["lidar"]
        axes[0][j].imshow(cam[-3:].transpose(1, 2, 0), interpolation="nearest")
        axes[0][j].set_title(f"step {step}", fontsize=8)
        axes[1][j].imshow(lidar[-1], cmap="gray", interpolation="nearest")
        for ax in (axes[0][j], axes[1][j]):
            ax.set_xticks([]); ax.set_yticks([])
    axes[0][0].set_ylabel("semantic camera", fontsize=8)
    axes[1][0].set_ylabel("LiDAR bird's-eye", fontsize=8)
    fig.suptitle("what the DQN sees on a held-out road (newest of the 3 stacked frames)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _road_outline(ax, road) -> None:
    s = np.linspace(0.0, road.length, 400)
    sp = road.spec
    for d, style in ((sp.edge_right, "-"), (sp.edge_left, "-"), (0.0, ":")):
        x, y, _ = road.frenet_to_world(s, np.full_like(s, d))
        ax.plot(x, y, style, color="0.35", lw=0.8)
    for s0, mark in ((road.start_s, "o"), (road.route_end_s, "s")):
        x, y, _ = road.frenet_to_world(s0, 0.0)
        ax.plot(x, y, mark, color="black", ms=4)


def plot_trajectories(traces: dict[str, Trace], results: dict, path: Path) -> Path | None:
    """Top-down: each of the first episodes' road (kerbs; start o, route end s) and every policy's path."""
    episodes = sorted(traces["dqn"].xy)
    if not episodes:
        return None
    fig, axes = plt.subplots(1, len(episodes), figsize=(3.6 * len(episodes), 3.6), squeeze=False)
    for ax, e in zip(axes[0], episodes):
        _road_outline(ax, traces["dqn"].roads[e])
        for name in traces:
            xy = np.array(traces[name].xy.get(e, []))
            if xy.size:
                rc = results[name]["route_completions"][e]
                crash = results[name]["collided_with"][e]
                ax.plot(xy[:, 0], xy[:, 1], color=COLORS[name], lw=1.4,
                        label=f"{LABELS[name]}: {rc:.0%}" + (f", hit {crash}" if crash else ""))
                if crash:
                    ax.plot(xy[-1, 0], xy[-1, 1], "x", color="tab:red", ms=7, mew=2)
        ax.set_aspect("equal"); ax.set_xticks([]); ax.set_yticks([])
        ax.set_title(f"held-out episode {e} (road {traces['dqn'].roads[e].seed})", fontsize=8)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle("top-down paths (legend: route completion; x: collision)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _ci(m: dict, name: str, fmt: str = "{:.2f}") -> str:
    key = "return_ci95" if name == "mean_return" else f"{name}_ci95"
    lo, hi = m[key]
    return f"{fmt.format(m[name])} [{fmt.format(lo)}, {fmt.format(hi)}]"


def baselines_table(results: dict) -> list[str]:
    lines = ["| policy | return [95 % CI] | route completion | routes finished | collision rate | off-road rate "
             "| mean speed km/h | steps the AEB braked in |", "|---|---|---|---|---|---|---|---|"]
    for name, m in results.items():
        aeb = _ci(m, "aeb_step_share", "{:.3f}") if name == AEB_POLICY else "-"
        lines.append(f"| {LABELS[name]} | {_ci(m, 'mean_return', '{:.1f}')} | {_ci(m, 'route_completion')} "
                     f"| {_ci(m, 'success_rate')} | {_ci(m, 'collision_rate')} | {_ci(m, 'off_road_rate')} "
                     f"| {_ci(m, 'mean_speed_kmh', '{:.1f}')} | {aeb} |")
    return lines


def actions_line(results: dict) -> str:
    parts = []
    for name in ("dqn", "lane_keeper"):
        dist = results[name]["action_distribution"]
        parts.append(f"{LABELS[name]}: " + ", ".join(f"{a} {p:.0%}" for a, p in zip(ACTION_NAMES, dist)))
    return "Action shares on the held-out episodes. " + "; ".join(parts) + "."


def crash_lines(results: dict, name: str = "dqn") -> list[str]:
    """A DQN's collisions: what it hit, how fast, whether it was braking (``crashes`` of evaluate)."""
    c = results.get(name, {}).get("crashes", [])
    if not c:
        return []
    kinds = sorted({x["with"] or "?" for x in c})
    lines = [f"## How the {LABELS[name]} crashes", "",
             "| hit | crashes | mean km/h at the crash | mean km/h 1 s before | braking in the last 1 s (share of steps) "
             "| the AEB braking in the last 1 s |", "|---|---|---|---|---|---|"]
    for kind in kinds + ["all"]:
        sel = [x for x in c if kind == "all" or (x["with"] or "?") == kind]
        lines.append(f"| {kind} | {len(sel)} | {np.mean([x['speed_kmh'] for x in sel]):.1f} | "
                     f"{np.mean([x['speed_1s_before_kmh'] for x in sel]):.1f} | "
                     f"{np.mean([x['brake_share_last_1s'] for x in sel]):.0%} | "
                     f"{np.mean([x.get('aeb_share_last_1s', 0.0) for x in sel]):.0%} |")
    never = sum(x["brake_share_last_1s"] == 0 for x in c)
    lines += ["", f"The {LABELS[name]}'s mean speed over all episodes: {results[name]['mean_speed_kmh']:.1f} km/h; in "
              f"{never} of its {len(c)} crashes the agent did not brake at all in the last second.", ""]
    return lines


def aeb_goal_lines(goals: dict, results: dict) -> list[str]:
    """The goals for the same DQN in a car with its own emergency braking, where it was evaluated."""
    if "collision_rate_with_aeb" not in goals:
        return []
    met = lambda g: "met" if g["met"] else "NOT met"  # noqa: E731
    rc, col = goals["route_completion_with_aeb"], goals["collision_rate_with_aeb"]
    share = goals.get("aeb_step_share_with_aeb", {"value": results[AEB_POLICY]["aeb_step_share"], "target": "-",
                                                  "met": True})
    return [f"- The same DQN in a car with its own emergency braking (Driving-v0 `aeb`, not in the paper): route "
            f"completion {rc['value']:.3f} (goal {rc['target']}: **{met(rc)}**), collision rate {col['value']:.3f} "
            f"(goal {col['target']}: **{met(col)}**), the AEB braking in {share['value']:.1%} of the steps (goal "
            f"{share['target']}: **{met(share)}**)"]


def write_report(out: Path, run_dir: Path, metrics: dict, traces: dict[str, Trace]) -> Path:
    results, goals, ev, tr = metrics["policies"], metrics["goals"], metrics["eval"], metrics["train"]
    plot_training_curve(run_dir / "progress.jsonl", out / "training_curve.png", title="driving (paper 004): DQN")
    strip = plot_strip(traces["dqn"], out / "frames.png")
    paths = plot_trajectories(traces, results, out / "trajectories.png")
    met = lambda g: "met" if g["met"] else "NOT met"  # noqa: E731
    rc, col = goals["route_completion"], goals["collision_rate"]
    lines = [
        "# Driving under attack (paper 004): the DQN driver", "",
        f"Trained {tr['env_steps']:,} env steps ({tr['episodes']:,} episodes) in {tr['wall_clock_s']:.0f} s; "
        f"evaluated the {tr['checkpoint']} checkpoint (step {tr['checkpoint_step']:,}) on {ev['episodes']} "
        f"episodes (seeds {ev['seed']}..{ev['seed'] + ev['episodes'] - 1}) of {ev['num_roads']} held-out roads "
        f"(road seeds {ev['road_seed_offset']}+), never driven in training nor used to pick the checkpoint. "
        "Every policy plays the same seeds: the same roads, traffic and pedestrians.", "",
        "## Goals on held-out roads", "",
        f"- DQN route completion {rc['value']:.3f} (goal {rc['target']}: **{met(rc)}**; lane keeper "
        f"{results['lane_keeper']['route_completion']:.3f})",
        f"- DQN collision rate {col['value']:.3f} (goal {col['target']}: **{met(col)}**; lane keeper "
        f"{results['lane_keeper']['collision_rate']:.3f})",
        *aeb_goal_lines(goals, results), "",
        "## Baselines (means over episodes, 95 % bootstrap CIs)", "",
        *baselines_table(results), "",
        "Route completion is the furthest share of the 150 m route reached before the episode ends (a crash, "
        "or 25 s); routes finished is the share of episodes that reached its end.", "",
        actions_line(results), "",
        *[line for name in results for line in crash_lines(results, name)],   # every policy's crashes
        "![training curve](training_curve.png)", "",
    ]
    if strip:
        lines += ["![semantic camera and LiDAR frames](frames.png)", ""]
    if paths:
        lines += ["![top-down trajectories](trajectories.png)", ""]
    if metrics.get("notes"):
        lines += ["## Notes", "", *[f"- {n}" for n in metrics["notes"]], ""]
    if metrics.get("attack"):
        a = metrics["attack"]
        lines += ["## Under attack", "", f"Paper 004's grid on this agent: [attack/report.md](attack/report.md) "
                  f"({a['seed_sets']} seed sets x {a['episodes_per_set']} episodes).", ""]
    return atomic_write_text(out / "report.md", "\n".join(lines))


__all__ = ["aeb_goal_lines", "baselines_table", "crash_lines", "plot_strip", "plot_trajectories", "write_report"]
