"""Run logging: progress.jsonl rows (one JSON object a line), episodes.jsonl (one row per finished
training episode), evaluations.jsonl and TensorBoard scalars."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pixelpilot.core.io import atomic_write_text, naming

# progress.jsonl key -> TensorBoard tag (CleanRL-style names)
TB_TAGS = {
    "episode_return": "charts/episodic_return",
    "episode_length": "charts/episodic_length",
    "loss": "losses/td_loss",
    "mean_q": "losses/q_values",
    "epsilon": "charts/epsilon",
    "steps_per_s": "charts/SPS",
}


def read_progress(path: Path) -> list[dict]:
    """Rows of a progress.jsonl; a half-written last line (run killed mid-write) is skipped."""
    rows = []
    if not Path(path).is_file():
        return rows
    for line in Path(path).read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class RunLogger:
    def __init__(self, run_dir: Path, resume_step: int | None = None, tensorboard: bool = True):
        self.path = Path(run_dir) / "progress.jsonl"
        if resume_step is not None:
            # Keep only rows up to the checkpoint we resume from, so the log reads as one run.
            kept = [r for r in read_progress(self.path) if r.get("step", 0) <= resume_step]
            atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in kept))
        self.eval_path = Path(run_dir) / "evaluations.jsonl"
        if resume_step is not None and self.eval_path.exists():
            kept = [r for r in read_progress(self.eval_path) if r.get("step", 0) <= resume_step]
            atomic_write_text(self.eval_path, "".join(json.dumps(r) + "\n" for r in kept))
        self.episodes_path = Path(run_dir) / "episodes.jsonl"
        if resume_step is not None and self.episodes_path.exists():
            kept = [r for r in read_progress(self.episodes_path) if r.get("step", 0) <= resume_step]
            atomic_write_text(self.episodes_path, "".join(json.dumps(r) + "\n" for r in kept))
        self._episodes: list[str] = []
        self.fh = open(self.path, "a", buffering=1)
        self.tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter
            self.tb = SummaryWriter(str(Path(run_dir) / "tb"), purge_step=resume_step)

    def log(self, row: dict) -> None:
        self.flush_episodes()
        row = {k: _clean(v) for k, v in row.items()}
        with naming(self.path):
            self.fh.write(json.dumps(row) + "\n")
            self.fh.flush()
        if self.tb is not None:
            step = row["step"]
            for key, tag in TB_TAGS.items():
                if row.get(key) is not None:
                    self.tb.add_scalar(tag, row[key], step)

    def log_episode(self, row: dict) -> None:
        """One finished training episode (step, return, length, success); written with ``log``."""
        self._episodes.append(json.dumps({k: _clean(v) for k, v in row.items()}) + "\n")

    def flush_episodes(self) -> None:
        if self._episodes:
            with naming(self.episodes_path), open(self.episodes_path, "a") as fh:
                fh.write("".join(self._episodes))
            self._episodes = []

    def log_eval(self, row: dict) -> None:
        with naming(self.eval_path), open(self.eval_path, "a") as fh:
            fh.write(json.dumps({k: _clean(v) for k, v in row.items()}) + "\n")
        if self.tb is not None:
            self.tb.add_scalar("eval/mean_return", row["mean_return"], row["step"])
            for key in ("success_rate", "collision_rate"):
                if row.get(key) is not None:
                    self.tb.add_scalar(f"eval/{key}", row[key], row["step"])

    def log_gif(self, tag: str, gif: Path, step: int) -> None:
        """An animated GIF as a TensorBoard image (what ``SummaryWriter.add_video`` writes, without
        moviepy: the video writer made the GIF already)."""
        if self.tb is None:
            return
        from PIL import Image
        from tensorboard.compat.proto.summary_pb2 import Summary

        with Image.open(gif) as im:
            w, h = im.size
        image = Summary.Image(height=h, width=w, colorspace=3, encoded_image_string=Path(gif).read_bytes())
        self.tb.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)

    def close(self) -> None:
        self.flush_episodes()
        self.fh.close()
        if self.tb is not None:
            self.tb.close()
