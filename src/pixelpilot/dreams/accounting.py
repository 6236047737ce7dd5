"""How good a world model is, on real transitions it was never trained on (frames.HOLD_OUT), and the
picture of it: real frames beside the model's continuations under the same actions.

Every error comes with the error of a model that predicts nothing changes (the newest frame again, the
mean reward), so a small number is read against what copying would score.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pixelpilot.core.io import atomic_write
from pixelpilot.dreams.frames import model_batch, runs_from
from pixelpilot.dreams.imagine import push
from pixelpilot.dreams.world_model import WorldModel
from pixelpilot.replay.buffer import ReplayBuffer


def pixel_mse(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared error of uint8 frames on the [0, 1] scale."""
    return float(np.mean((a.astype(np.float32) / 255.0 - b.astype(np.float32) / 255.0) ** 2))


def moving_mse(pred: np.ndarray, real: np.ndarray, start: np.ndarray) -> float | None:
    """MSE on [0, 1] over the pixels where ``real`` differs from ``start`` (the frame the prediction
    started from): the error on what moves, which a whole-frame MSE averages away when the moving
    object is a few pixels. None when nothing moved. Pure."""
    moved = real != start
    if not moved.any():
        return None
    d = pred.astype(np.float32) / 255.0 - real.astype(np.float32) / 255.0
    return float(np.mean(d[moved] ** 2))


def one_step_errors(model: WorldModel, replay: ReplayBuffer, held: np.ndarray, k: int) -> dict:
    """One-step frame error, reward error and termination accuracy on the held-out slots ``held``."""
    mb = model_batch(replay, held, k)
    pred = model.predict(mb.context, mb.actions)
    term = mb.terminated
    row = {"model_one_step_mse": pixel_mse(pred.next_frame, mb.next_frame),
           "copy_one_step_mse": pixel_mse(mb.context[:, -1], mb.next_frame),
           "model_one_step_moving_mse": moving_mse(pred.next_frame, mb.next_frame, mb.context[:, -1]),
           "copy_one_step_moving_mse": moving_mse(mb.context[:, -1], mb.next_frame, mb.context[:, -1]),
           "reward_mae": float(np.mean(np.abs(pred.rewards - mb.rewards))),
           "mean_reward_mae": float(np.mean(np.abs(mb.rewards.mean() - mb.rewards))),
           "termination_accuracy": float(np.mean(pred.terminated == term)),
           "held_out": int(len(held))}
    # terminations are rare: how many of the real ones the model calls, and how many it invents
    row["termination_recall"] = float(pred.terminated[term].mean()) if term.any() else None
    row["false_terminations"] = float(pred.terminated[~term].mean()) if (~term).any() else None
    return row


def open_loop(model: WorldModel, replay: ReplayBuffer, starts: np.ndarray, k: int, steps: int) -> tuple[np.ndarray, ...]:
    """From real slots ``starts`` (each followed by ``steps`` real transitions of its episode), the real
    frames and the model's frames after 1..``steps`` steps under the real actions: both uint8
    [B, steps, C, H, W]."""
    context = model_batch(replay, starts, k).context
    real, dreamt = [], []
    for j in range(steps):
        mb = model_batch(replay, starts + j, k)  # the real transition j steps on (same stream: same row)
        pred = model.predict(context, mb.actions)
        real.append(mb.next_frame)
        dreamt.append(pred.next_frame)
        context = push(context, pred.next_frame)
    return np.stack(real, 1), np.stack(dreamt, 1)


def k_step_errors(model: WorldModel, replay: ReplayBuffer, held: np.ndarray, k: int, steps: int) -> dict:
    """The frame error after ``steps`` open-loop steps from held-out starts (and copying's)."""
    starts = runs_from(replay, held, steps)
    if len(starts) == 0:
        return {"model_k_step_mse": None, "copy_k_step_mse": None, "k_step_starts": 0}
    real, dreamt = open_loop(model, replay, starts, k, steps)
    first = model_batch(replay, starts, k).context[:, -1]
    return {"model_k_step_mse": pixel_mse(dreamt[:, -1], real[:, -1]), "copy_k_step_mse": pixel_mse(first, real[:, -1]),
            "model_k_step_moving_mse": moving_mse(dreamt[:, -1], real[:, -1], first),
            "copy_k_step_moving_mse": moving_mse(first, real[:, -1], first),
            "k_step_starts": int(len(starts))}


def error_by_step(model: WorldModel, replay: ReplayBuffer, held: np.ndarray, k: int, steps: int) -> list[dict]:
    """For j = 1..``steps`` open-loop steps from the held-out starts that have ``steps`` real steps
    ahead: the whole-frame MSE and the MSE on the pixels that moved since the start (copying's moving
    MSE is the moved pixels' own change): how many steps the model stays accurate, the ``horizon``."""
    starts = runs_from(replay, held, steps)
    if len(starts) == 0:
        return []
    real, dreamt = open_loop(model, replay, starts, k, steps)
    first = model_batch(replay, starts, k).context[:, -1]
    return [{"step": j + 1, "model_mse": pixel_mse(dreamt[:, j], real[:, j]), "copy_mse": pixel_mse(first, real[:, j]),
             "model_moving_mse": moving_mse(dreamt[:, j], real[:, j], first),
             "copy_moving_mse": moving_mse(first, real[:, j], first), "starts": int(len(starts))}
            for j in range(steps)]


def continuation_image(real: np.ndarray, dreamt: np.ndarray, path: Path, scale: int = 4) -> Path:
    """A PNG: for each start, a row of real frames above a row of the model's continuation (uint8
    [B, T, C, H, W] each), ``scale`` x nearest-neighbour, a 2 px gap between starts."""
    rows = []
    for r, d in zip(real, dreamt):
        for seq in (r, d):
            tiles = [np.pad(_rgb(f), ((0, 0), (0, 1), (0, 0)), constant_values=128) for f in seq]
            rows.append(np.concatenate(tiles, 1))
        rows.append(np.full((2, rows[-1].shape[1], 3), 255, np.uint8))
    grid = np.concatenate(rows, 0)
    grid = cv2.resize(grid, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    ok, png = cv2.imencode(".png", grid[:, :, ::-1])
    return atomic_write(path, lambda tmp: tmp.write_bytes(png.tobytes()))


def _num(x, fmt: str = ".4g") -> str:
    return "-" if x is None else format(x, fmt)


def report_page(refits: list[dict], fields: dict, image: str | None) -> str:
    """``dream/report.md``: the model's held-out errors at each refit (``refits``: one row each, with
    ``step``, ``model_fit_steps``, ``model_fit_phase_s`` and :func:`one_step_errors` /
    :func:`k_step_errors`' keys), the run's dream counters and seconds (``fields``), and ``image`` (the
    continuation picture's file name, beside the page) under its caption. Pure."""
    lines = ["# World-model dreams", "",
             "The world model's errors on held-out real transitions (every tenth replay slot, never trained on) at "
             "each refit: frame MSE on [0, 1] pixels beside copying the newest frame, reward MAE beside predicting "
             "the mean reward, termination accuracy, the share of real ends the model calls (recall) and of other "
             "rows it ends (false ends).", "",
             "| real step | fit steps | fit | one-step MSE / copy | k-step MSE / copy | reward MAE / mean | "
             "termination accuracy | recall | false ends |", "|---|---|---|---|---|---|---|---|---|"]
    for r in refits:
        lines.append(f"| {r['step']:,} | {r.get('model_fit_steps', '-')} | {_num(r.get('model_fit_phase_s'), '.1f')} s | "
                     f"{_num(r.get('model_one_step_mse'))} / {_num(r.get('copy_one_step_mse'))} | "
                     f"{_num(r.get('model_k_step_mse'))} / {_num(r.get('copy_k_step_mse'))} | "
                     f"{_num(r.get('reward_mae'), '.3f')} / {_num(r.get('mean_reward_mae'), '.3f')} | "
                     f"{_num(r.get('termination_accuracy'), '.3f')} | {_num(r.get('termination_recall'), '.3f')} | "
                     f"{_num(r.get('false_terminations'), '.3f')} |")
    lines += ["", "Dreaming so far: " + ", ".join(f"{k} {v:,}" if isinstance(v, int) else f"{k} {v:.1f}"
                                                  for k, v in fields.items()) + ".", ""]
    if image:
        lines += [f"![real frames beside dreamed continuations]({image})", "",
                  "Real frames beside the model's continuation, from held-out real states of the last refit: for each "
                  "start, the real frames (upper row) and the model's frames under the same real actions, open loop "
                  "(lower row), one column per step."]
    return "\n".join(lines) + "\n"


def _rgb(frame: np.ndarray) -> np.ndarray:
    """(C, H, W) uint8 -> (H, W, 3): grey for one channel, the first three otherwise."""
    hwc = frame.transpose(1, 2, 0)
    return np.repeat(hwc[:, :, :1], 3, axis=2) if hwc.shape[2] < 3 else np.ascontiguousarray(hwc[:, :, :3])


__all__ = ["continuation_image", "error_by_step", "k_step_errors", "moving_mse", "one_step_errors", "open_loop", "pixel_mse", "report_page"]
