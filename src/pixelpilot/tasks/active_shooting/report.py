"""Report of ``pixelpilot run active-shooting``: paper 002's Table 2 beside ours, the goals, the
training curve, first/last frames per test person (the paper's figures of control sequences) and a
top-down plot of the drone's paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixelpilot.core.io import atomic_write_text
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import plot_training_curve, save_figure
from pixelpilot.tasks.active_shooting.episodes import END_KINDS, TRUE_VIEW, Recorder

# Paper 002 Table 2 (500 episodes each): mean reward and mean distance error (m)
PAPER_TABLE2 = {("stay", "train"): (140, 0.604), ("drl", "train"): (10_500, 0.148),
                ("stay", "test"): (137, 0.605), ("drl", "test"): (6_250, 0.164)}
LABELS = {"drl": "DRL", "stay": "Baseline (stay)", "scripted": "Scripted (knows the face pose)",
          TRUE_VIEW: "DRL on the true face view (a perfect detector)"}


def _cell(rec: Recorder | None, person: str, key: str, label: str) -> tuple[np.ndarray | None, str]:
    entry = rec.frames.get(person, {}) if rec is not None else {}
    return entry.get(key), f"{label}, d {entry.get('d0' if key == 'first' else 'd', np.nan):.2f} m"


def plot_frames(recs: dict[str, Recorder], path: Path) -> Path | None:
    """One row per test person: the first frame, and the last frame of DRL and of the scripted
    controller on the same episode (the first episode of that person)."""
    drl, scripted = recs.get("drl"), recs.get("scripted")
    if drl is None or not drl.frames:
        return None
    people = sorted(drl.frames)
    cols = [(drl, "first", "start"), (drl, "last", "DRL end"), (scripted, "last", "scripted end")]
    fig, axes = plt.subplots(len(people), len(cols), figsize=(2.3 * len(cols), 2.4 * len(people)),
                             squeeze=False)
    for r, p in enumerate(people):
        for c, (rec, key, label) in enumerate(cols):
            img, title = _cell(rec, p, key, label)
            ax = axes[r, c]
            ax.set_xticks([]); ax.set_yticks([])
            if img is not None:
                ax.imshow(img, interpolation="nearest")
            ax.set_title(title, fontsize=8)
            if c == 0:
                ax.set_ylabel(p, fontsize=8)
    fig.suptitle("test people: first and last frames of one episode each (same start for both)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_paths(recs: dict[str, Recorder], path: Path, shot_distance: float, d1: float,
               d2: float) -> Path | None:
    """Top-down paths in each episode's person frame: the target viewpoint fp at the origin, the face
    ``shot_distance`` below it, x across the face normal, y along it."""
    shown = [(n, r) for n, r in recs.items() if n != "stay" and r.paths]
    if not shown:
        return None
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 4.4), squeeze=False)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    for ax, (name, rec) in zip(axes[0], shown):
        for k, (e, pts) in enumerate(sorted(rec.paths.items())):
            a = np.array(pts)
            col = colors[k % 10]
            ax.plot(a[:, 1], a[:, 0], "-", color=col, lw=1.2, alpha=0.85)
            ax.plot(a[0, 1], a[0, 0], "o", color=col, ms=4)
            ax.plot(a[-1, 1], a[-1, 0], "x", color=col, ms=6, mew=2)
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(d1 * np.cos(t), d1 * np.sin(t), "g-", lw=1, label=f"d1 = {d1} m (shot zone)")
        ax.plot(d2 * np.cos(t), d2 * np.sin(t), "r--", lw=0.8, label=f"d2 = {d2} m (episode ends)")
        ax.plot([0], [-shot_distance], "s", color="saddlebrown", ms=8, label="the face (looking up)")
        ax.plot([0], [0], "*", color="green", ms=10)
        ax.set_aspect("equal"); ax.grid(alpha=0.3)
        ax.set_xlim(-1.4, 1.4); ax.set_ylim(-shot_distance - 0.2, 1.4)
        ax.set_xlabel("across the face normal (m)"); ax.set_ylabel("along the face normal from fp (m)")
        ax.set_title(f"{LABELS[name]}: {len(rec.paths)} test episodes (o start, x end)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)


def _fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, spec)


def table2_lines(metrics: dict, splits: list[str]) -> list[str]:
    lines = ["| method | people | mean reward | paper | mean distance error (m) | paper "
             "| mean angle error (rad) | success rate | failure rate | mean steps |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for split in splits:
        for name in ("stay", "drl", TRUE_VIEW, "scripted"):
            m = metrics.get(name, {}).get(split)
            if m is None:
                continue
            paper = PAPER_TABLE2.get((name, split), (None, None))
            lines.append(f"| {LABELS[name]} | {split} | {m['mean_reward']:,.0f} | {_fmt(paper[0], ',')} "
                         f"| {m['mean_distance_error']:.3f} | {_fmt(paper[1], '.3f')} "
                         f"| {m['mean_angle_error']:.3f} | {m['success_rate']:.3f} | {m['failure_rate']:.3f} "
                         f"| {m['mean_steps']:.1f} |")
    return lines


def goal_lines(goals: dict) -> list[str]:
    lines = ["| goal (test people, same episodes) | value | target | |", "|---|---|---|---|"]
    for g in goals.values():
        lines.append(f"| {g['what']} | {_fmt(g['value'], '.3f')} | {g['target']} | "
                     f"{'met' if g['met'] else 'NOT met'} |")
    return lines


def face_lines(metrics: dict) -> list[str]:
    """The face detector's scores and how far DRL's detected face views were from the face."""
    fd = metrics.get("face_detector")
    if not fd:
        return []
    lines = ["## Face detector", "",
             f"torchvision Faster R-CNN (`{fd['arch']}`, from scratch), {fd['iterations']} iterations on {fd['frames']} "
             f"frames of the training people ({fd['seconds']:.0f} s); on {fd['test_frames']} frames of the test "
             f"people: mAP@0.5 {_fmt(fd['map50'], '.3f')}, recall {_fmt(fd['recall50'], '.3f')} and precision "
             f"{_fmt(fd['precision50'], '.3f')} "
             f"at score {fd['threshold']}; the episode's person's face found in {fd['person_face_found']:.1%} of the "
             f"frames, its centre off by {_fmt(fd['person_face_centre_error_px_median'], '.1f')} px (median, "
             f"source render); {fd['ms_per_frame']:.1f} ms a frame.", ""]
    r = fd.get("refiner")
    if r:
        lines += [f"The face refiner (a small CNN on the {r.get('side', '')} source crop around each find, "
                  f"tasks/active_shooting/face_refiner.py), {r['steps']} steps: "
                  f"on {r['test_crops']} crops of the test "
                  f"people moved by up to {r['max_offset_px']:g} px (median {r['offset_px_median']:.1f} px) it finds the "
                  f"face within {r['error_px_median']:.2f} px (median; 90th percentile {r['error_px_p90']:.2f}).", ""]
    lines += ["| split | DRL's face view: centre error median (px) | 90th percentile | within 2 px | within 8 px "
              "| the detector's own centre, median (px) | no face found |",
              "|---|---|---|---|---|---|---|"]
    compare = []
    for split, m in metrics["drl"].items():
        v = m.get("face_view")
        if v:
            lines.append(f"| {split} | {_fmt(v['centre_error_px_median'], '.1f')} | {_fmt(v['centre_error_px_p90'], '.1f')} "
                         f"| {_fmt(v.get('share_within_2px'), '.1%')} | {_fmt(v['share_within_8px'], '.1%')} "
                         f"| {_fmt(v.get('detector_centre_error_px_median'), '.1f')} | {v['miss_rate']:.1%} |")
            true = metrics.get(TRUE_VIEW, {}).get(split)
            if true and "mean_distance_error_first" in v:
                compare.append(f"{split} people: DRL on the detected view {v['mean_distance_error_first']:.3f} m, on the "
                               f"true view {true['mean_distance_error']:.3f} m")
    if compare:
        n = metrics["drl"][next(iter(metrics["drl"]))]["face_view"]["first_episodes"]
        lines += ["", f"The true-view row plays the first {n} episodes of each split (the same starts); on those "
                  "episodes: " + "; ".join(compare) + "."]
    return [*lines, ""]


def ends_lines(metrics: dict, splits: list[str]) -> list[str]:
    """How DRL's episodes (and the true view's) end, per split, and where DRL holds its shot per
    person: where the mean distance error comes from."""
    cols = [(n, sp) for sp in splits for n in ("drl", TRUE_VIEW) if "ends" in metrics.get(n, {}).get(sp, {})]
    if not cols:
        return []
    lines = ["## How the episodes end", "",
             "Per end (the first that holds, in this order; the last two are the step limit): episodes, their mean "
             "final distance error and their share of the summed error.", "",
             "| end | " + " | ".join(f"{LABELS[n].split(' (')[0]}, {sp} people" for n, sp in cols) + " |",
             "|---" * (len(cols) + 1) + "|"]
    for k in END_KINDS:
        cells = []
        for n, sp in cols:
            e = metrics[n][sp]["ends"].get(k)
            cells.append("-" if e is None else f"{e['episodes']} ({e['share']:.0%}): {e['mean_distance_error']:.3f} m, "
                                               f"{e['share_of_error']:.0%} of the error")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    rows = [(sp, p, h) for sp in splits for p, h in metrics["drl"].get(sp, {}).get("held_shots", {}).items()]
    if rows:
        lines += ["", "Where DRL holds its shot (episodes that ran to the step limit; the drone's final place "
                  "relative to the target viewpoint fp, in the person's frame, metres):", "",
                  "| person | people | episodes | along the face normal, median (+ = too far) "
                  "| across, median of its size | up, median |", "|---|---|---|---|---|---|"]
        lines += [f"| {p} | {sp} | {h['episodes']} | {h['along_median']:+.3f} | {h['across_abs_median']:.3f} "
                  f"| {h['up_median']:+.3f} |" for sp, p, h in rows]
    return [*lines, ""]


def write_report(out: Path, run_dir: Path, metrics: dict, recorders: dict, settings,
                 notes: list[str]) -> Path:
    plot_training_curve(run_dir / "progress.jsonl", out / "training_curve.png",
                        title="active shooting (paper 002): training on the train people")
    test = {name: recs["test"] for name, recs in recorders.items() if "test" in recs}
    frames = plot_frames(test, out / "frames.png")
    paths = plot_paths(test, out / "trajectories.png", settings.shot_distance, settings.d1, settings.d2)
    splits = [s for s in ("train", "test") if s in metrics["drl"]]
    t = metrics["training"]
    lines = [
        "# Drone active shooting (paper 002)", "",
        f"Trained {t['env_steps']:,} env steps in {t['wall_clock_s']:.0f} s on the ten training people; "
        f"evaluated the {metrics['checkpoint']} checkpoint (step {metrics['checkpoint_step']:,}) greedily on "
        f"{metrics['eval_episodes']} episodes per split (seeds {metrics['eval_seed']} on), the same episodes "
        f"for every policy. Evaluation took {metrics['eval_wall_clock_s']:.0f} s.", "",
        "## Table 2 (ours beside the paper's)", "",
        *table2_lines(metrics, splits), "",
        "The paper's rewards are its own simulator's (eq. 4 summed over ~200 steps); ours use the same "
        "eq. 4 and constants, so the rewards compare in kind, not exactly. The scripted controller is not "
        "in the paper: it reads the face pose from the simulator and is an upper bound for an agent that "
        "only sees pixels.", "",
        f"DRL observed {metrics.get('face_view', 'the whole frame')}.", "",
        *face_lines(metrics),
        "## Goals", "", *goal_lines(metrics["goals"]), "",
        *ends_lines(metrics, splits),
        "## Training", "", "![training curve](training_curve.png)", "",
    ]
    if frames:
        lines += ["## Test people: first and last frames", "", "![frames](frames.png)", ""]
    if paths:
        lines += ["## Paths seen from above", "", "![trajectories](trajectories.png)", ""]
    shown = [n for n in ("drl", TRUE_VIEW, "stay", "scripted") if "test" in metrics.get(n, {})]
    per = {name: metrics[name]["test"]["per_person_distance_error"] for name in shown}
    lines += ["## Per test person (mean distance error, m)", "",
              "| person | " + " | ".join(LABELS[n] for n in shown) + " |", "|---" * (len(shown) + 1) + "|"]
    for p in per["drl"]:
        lines.append(f"| {p} | " + " | ".join(f"{per[n][p]:.3f}" for n in shown) + " |")
    lines += ["", "## Notes", "", *[f"- {n}" for n in notes], ""]
    return atomic_write_text(out / "report.md", "\n".join(lines))


__all__ = ["PAPER_TABLE2", "ends_lines", "plot_frames", "plot_paths", "write_report"]
