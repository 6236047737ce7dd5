"""Finding the run in a folder: a run folder itself, or a task's output folder that holds one.

Every ``pixelpilot run TASK --out DIR`` writes its trained run into ``DIR/run/`` and its own results
(metrics.json, report.md, figures) beside it, so ``evaluate``, ``attack``, ``defend`` and
``train --resume`` accept ``DIR`` as well as ``DIR/run``. A folder holding several runs (a comparison)
is refused with the list of them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import read_text

RUN_SUBDIR = "run"  # where a task keeps its trained run, inside its --out folder


def is_run(path: Path) -> bool:
    return (path / "config.yaml").is_file()


def find_run(path: str | Path, flag: str = "--run") -> Path:
    """``path`` if it is a run folder, else the one run a task folder holds; one-line errors."""
    path = Path(path)
    if not path.is_dir():
        what = "a file, not a folder" if path.exists() else "no such run folder"
        raise PixelpilotError(f"{flag} {path}: {what}; pass a run folder or a task's --out folder")
    if is_run(path):
        return path
    if is_run(path / RUN_SUBDIR):
        return path / RUN_SUBDIR
    runs = sorted(p for p in path.iterdir() if p.is_dir() and is_run(p))
    if runs:
        names = ", ".join(str(p) for p in runs[:6]) + (", ..." if len(runs) > 6 else "")
        raise PixelpilotError(f"{flag} {path} is not a run but holds {len(runs)} (not a pixelpilot run itself: "
                              f"{names}); pass one of them")
    raise PixelpilotError(f"{flag} {path} is not a pixelpilot run (no config.yaml, nor a task folder with "
                          f"{RUN_SUBDIR}/config.yaml); pass a folder written by pixelpilot train or run")


LOGS = ("progress.jsonl", "evaluations.jsonl", "episodes.jsonl")
LOG_MAX_BYTES = 512 * 2**20


def check_logs(run_dir: Path) -> None:
    """The run's jsonl logs before a resume rewrites them: one JSON object per line with a numeric
    ``step`` (a half-written last line, from a kill mid-write, is allowed: it is dropped)."""
    for name in LOGS:
        path = Path(run_dir) / name
        if not path.is_file():
            continue
        fix = f"repair or delete {name} (the run's log) and resume again"
        lines = read_text(path, "run log", fix, LOG_MAX_BYTES).splitlines()
        for i, line in enumerate(lines, start=1):
            try:
                row = json.loads(line)
            except (ValueError, RecursionError):
                if i == len(lines):
                    break
                raise PixelpilotError(f"{path} line {i} is not JSON; {fix}") from None
            step = row.get("step") if isinstance(row, dict) else None
            if type(step) not in (int, float) or not math.isfinite(step):
                raise PixelpilotError(f"{path} line {i} is not a row with a numeric 'step'; {fix}")
