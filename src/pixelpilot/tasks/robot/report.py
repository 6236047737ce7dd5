"""The robot task's report: Table 1 beside the paper's, detections on held-out frames, distance vs speed."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pixelpilot.core.io import atomic_write_bytes, atomic_write_text
from pixelpilot.perception.detector import predict
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import save_figure
from pixelpilot.worlds.robot.motion import min_stopping_distance
from pixelpilot.worlds.robot.rig import DETECT_CLASSES, yuv_to_rgb

COLOURS = {1: (255, 40, 40), 2: (40, 120, 255), 3: (255, 200, 0)}


def _f(v, fmt="{:.2f}") -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def draw_detections(out: Path, data, held, model, threshold: float, n: int = 6) -> Path:
    """Held-out frames (fold 0) with ground truth (thin white) and detections (coloured, with scores)."""
    idx = [i for i in np.flatnonzero(np.isin(data.seeds, held)) if len(data.boxes[i])][:n]
    frames = data.images[idx] if idx else data.images[:n]
    boxes, scores, labels = predict(model, frames)
    tiles = []
    for j, yuv in enumerate(frames):
        img = cv2.resize(yuv_to_rgb(yuv), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
        if idx:
            for b in data.boxes[idx[j]]:
                x0, y0, x1, y1 = (2 * b).astype(int)
                cv2.rectangle(img, (x0, y0), (x1, y1), (255, 255, 255), 1)
        for b, s, lab in zip(boxes[j], scores[j], labels[j], strict=True):
            if s < threshold:
                continue
            x0, y0, x1, y1 = (2 * b).astype(int)
            cv2.rectangle(img, (x0, y0), (x1, y1), COLOURS.get(int(lab), (0, 255, 0)), 2)
            cv2.putText(img, f"{DETECT_CLASSES[int(lab)]} {s:.2f}", (x0, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.35, COLOURS.get(int(lab), (0, 255, 0)), 1)
        tiles.append(img)
    rows = [np.concatenate(tiles[i:i + 2], axis=1) for i in range(0, len(tiles) - 1, 2)] or tiles[:1]
    grid = np.concatenate(rows, axis=0)
    path = out / "detections.png"
    _, png = cv2.imencode(".png", cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    atomic_write_bytes(path, png.tobytes())
    return path


def plot_distances(out: Path, episodes: list[dict], a_max: float) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    stopped = [e for e in episodes if e.get("stopped")]
    if stopped:
        ax.plot([e["hazard_speed_kmh"] for e in stopped], [e["total_stopping_distance_m"] for e in stopped], "o",
                label="total stopping (hazard onset to stop)")
        ax.plot([e["brake_speed_kmh"] for e in stopped], [e["braking_distance_m"] for e in stopped], "s",
                label="braking (brake onset to stop)")
    v = np.linspace(0, 80, 100)
    ax.plot(v, min_stopping_distance(v / 3.6, a_max), "k--", label=f"v^2 / (2 x {a_max:g} m/s^2)")
    ax.plot([30], [6.5], "r*", ms=12, label="paper: 6.5 m braking (speed not given)")
    ax.set_xlabel("speed at onset (km/h)")
    ax.set_ylabel("distance (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, out / "stopping_distance.png")


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _heat(kind: str) -> str:
    if kind == "faster_rcnn":
        return "heat map of fold 1's detector in the loop"
    return "segmentation heat map (a perfect detector)"


def write_report(out: Path, m: dict, data, seed_folds, model, a_max: float, threshold: float) -> Path:
    out = Path(out)
    draw_detections(out, data, seed_folds[0], model, threshold)
    plot_distances(out, m["episodes"], a_max)
    p = m["paper"]
    lines = ["# Detector-guided mobile robot (paper 003), 5-fold CV", "",
             f"Machine: 2 shared CPU cores. Data: {m['data']['images']} frames ({m['data']['boxes']} boxes) from "
             f"{m['data']['cameras']} cameras at {m['data']['camera'][0]}x{m['data']['camera'][1]}. "
             f"DQN: {m['train']['env_steps']:,} env steps in {m['train']['wall_clock_s']:.0f} s, trained with the "
             f"{_heat(m['dqn_observation_heatmap_in_training'])}; evaluated with the `{m['loop_detector']}` heat map "
             "of each fold's detector.", "",
             "Detection accuracy = recall@0.5 at the operating threshold "
             f"{threshold} (precision beside it), on the objects at least {m.get('min_object_height', 0)} px tall "
             "(smaller ones are don't-care); the same over every object beside it. Braking distance: brake onset to stop; total stopping distance: "
             "hazard onset to stop; ratio: braking distance / (v^2 / 2 a_max) at the speed at brake onset.", "",
             "## Table 1", "",
             "| fold | recall@0.5 (%) | precision (%) | mAP@0.5 | every object: recall / precision (%) | braking (m) "
             "| total stopping (m) | speed at hazard (km/h) | ratio to minimum | collisions (hazard eps) "
             "| mean speed (km/h) | loop FPS |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in m["folds"]:
        lines.append(f"| {r['fold'] + 1} | {_f(100 * r['detection_recall50'] if r['detection_recall50'] is not None else None, '{:.1f}')} "
                     f"| {_f(100 * r['detection_precision50'] if r['detection_precision50'] is not None else None, '{:.1f}')} "
                     f"| {_f(r['map50'], '{:.3f}')} | {_pct(r.get('recall50_all'))} / {_pct(r.get('precision50_all'))} "
                     f"| {_f(r['braking_distance_m'])} | {_f(r['total_stopping_distance_m'])} "
                     f"| {_f(r['hazard_speed_kmh'], '{:.0f}')} | {_f(r['braking_ratio'])} "
                     f"| {_f(r['hazard_collision_rate'])} ({r['hazard_episodes']}) | {_f(r['mean_speed_kmh'], '{:.1f}')} "
                     f"| {_f(r['loop_fps'], '{:.1f}')} |")
    rc = m["detection_recall50_range"]
    lines += [f"| **mean** | **{_f(100 * m['detection_recall50'] if m['detection_recall50'] is not None else None, '{:.1f}')}** "
              f"({_f(100 * rc[0] if rc[0] is not None else None, '{:.1f}')}-{_f(100 * rc[1] if rc[1] is not None else None, '{:.1f}')}) "
              f"| {_f(100 * m['detection_precision50'] if m['detection_precision50'] is not None else None, '{:.1f}')} "
              f"| {_f(m['map50'], '{:.3f}')} | {_pct(m.get('detection_recall50_all'))} / "
              f"{_pct(m.get('detection_precision50_all'))} | {_f(m['braking_distance_m']['mean'])} "
              f"| {_f(m['total_stopping_distance_m']['mean'])} | | {_f(m['braking_ratio_to_minimum']['mean'])} "
              f"| {_f(m['hazard_collision_rate'])} | {_f(m['mean_speed_kmh'], '{:.1f}')} | {_f(m['loop_fps'], '{:.1f}')} |",
              f"| paper | {p['detection_accuracy']} ({p['range'][0]}-{p['range'][1]}) | - | - | - | {p['braking_m']} "
              f"| {p['total_m']} | not given | - | - | - | {p['fps']} (Colab GPU) |", "",
              f"Faster R-CNN on CPU, one frame: {m['detector_fps_1_thread']:.1f} FPS on 1 thread, "
              f"{m['detector_fps_2_threads']:.1f} FPS on 2 threads.", "",
              "## By class (mean over folds, objects at least the minimum height)", "",
              "| class | ground-truth boxes | AP@0.5 | recall@0.5 (%) | precision (%) |", "|---|---|---|---|---|"]
    for name, c in m.get("by_class", {}).items():
        lines.append(f"| {name} | {c['gt_boxes']} | {_f(c['ap50'], '{:.3f}')} | {_pct(c['recall50_class'])} "
                     f"| {_pct(c['precision50_class'])} |")
    lines += ["", "## Goals", "", "| goal | value | target | met |", "|---|---|---|---|"]
    for name, g in m["goals"].items():
        lines.append(f"| {name} | {g['value']} | {g['target']} | {'yes' if g['met'] else 'no'} |")
    lines += ["", "## Detections on held-out frames (fold 1)", "",
              "White: boxes from the segmentation render; colours: the detector (red person, blue robot, yellow obstacle).",
              "", "![detections](detections.png)", "", "## Stopping distance against speed", "",
              "![distances](stopping_distance.png)", ""]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


__all__ = ["draw_detections", "plot_distances", "write_report"]
