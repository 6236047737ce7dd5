"""Where a command may write its results: a folder that is new (or empty) or that the same command
wrote before. Anything else (a run, a task folder, another command's results, a user's own files)
is refused unless ``--force``, so no metrics.json or report.md is silently replaced.

What wrote a folder is read from what it holds (no marker file, so folders written before this
check are recognised too):

- ``attack``: metrics.json with ``clean`` and ``attacks`` (plus report.md, figures, comparison.*,
  vanilla/); never a run (config.yaml) or a task folder (run/).
- ``run``: a task folder: runs inside it (``run/``, ``NAME-seedN/``) and the task's results, no
  config.yaml of its own (a bare run folder is ``train``'s), no attack metrics.
- ``evaluate``: writes metrics.json into a run; an existing one must be an evaluation's.
"""

from __future__ import annotations

import json
from pathlib import Path

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.runs.folder import RUN_SUBDIR, is_run

_SMALL = 64 * 2**20


def _metrics(folder: Path) -> dict | None:
    f = folder / "metrics.json"
    if not f.is_file() or f.stat().st_size > _SMALL:
        return None
    try:
        m = json.loads(f.read_bytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return m if isinstance(m, dict) else None


def _is_attack_output(folder: Path) -> bool:
    m = _metrics(folder)
    return m is not None and "clean" in m and "attacks" in m


def _holds(folder: Path) -> str:
    if is_run(folder):
        return "a run"
    if is_run(folder / RUN_SUBDIR):
        return "a task's results and its run"
    if _is_attack_output(folder):
        return "attack results"
    if (folder / "metrics.json").exists():
        return "another command's metrics.json"
    return "files pixelpilot did not write"


def _made_by(folder: Path, command: str) -> bool:
    if command == "attack":
        return _is_attack_output(folder) and not is_run(folder) and not (folder / RUN_SUBDIR).exists()
    if command == "run":
        if is_run(folder) or _is_attack_output(folder):
            return False
        return any(p.is_dir() and is_run(p) for p in folder.iterdir())
    raise ValueError(command)


def check_output(out: str | Path, command: str, force: bool, flag: str = "--out") -> Path:
    """Refuse ``out`` unless it is new, empty, was written by ``command`` before, or ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PixelpilotError(f"{flag} {out} is a file, not a folder; choose a folder for the results")
    if not out.exists() or force or not any(out.iterdir()) or _made_by(out, command):
        return out
    raise PixelpilotError(f"{flag} {out} already holds {_holds(out)}, not the output of pixelpilot {command}; "
                          f"choose a new folder, or pass --force to write into it anyway")


def check_evaluation_target(run_dir: Path, force: bool) -> None:
    """``evaluate`` writes RUN/metrics.json: refuse to replace one that is not an evaluation's."""
    m = _metrics(run_dir)
    f = run_dir / "metrics.json"
    if force or not f.exists():
        return
    if m is not None and "mean_return" in m and "checkpoint_step" in m and "attacks" not in m:
        return
    holds = "attack results" if m and "attacks" in m else "something else"
    raise PixelpilotError(f"{f} is not an evaluation's metrics (it holds {holds}); move it away, or pass --force "
                          "to replace it")


__all__ = ["check_evaluation_target", "check_output"]
