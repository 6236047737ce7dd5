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
import re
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


# the folders a task keeps its runs in: run/, or NAME-seedN/ (one per seed of a comparison)
TASK_RUN = re.compile(rf"^(?:{RUN_SUBDIR}|[A-Za-z0-9][A-Za-z0-9._-]*-seed\d+)$")
# what a run writes into its own folder: no command's --out may go there
RUN_OWN = ("checkpoints", "tb", RUN_SUBDIR, "config.yaml", ".lock")


def _made_by(folder: Path, command: str) -> bool:
    if command == "attack":
        return _is_attack_output(folder) and not is_run(folder) and not (folder / RUN_SUBDIR).exists()
    if command == "run":
        if is_run(folder) or _is_attack_output(folder):
            return False
        # a task's own run folder, by the names tasks give them (a user's folder holding some run is not one)
        return any(TASK_RUN.match(p.name) and p.is_dir() and is_run(p) for p in folder.iterdir())
    raise ValueError(command)


def check_not_in_run(out: str | Path, flag: str = "--out", own_run: Path | None = None) -> None:
    """``out`` may not sit inside a run folder (its checkpoints, logs, or a run beside them): that would
    write into another run. An attack's results may go inside the run it attacks (``RUN/attack``),
    never into what the run writes itself (checkpoints/, tb/)."""
    out = Path(out).absolute()
    own = Path(own_run).resolve() if own_run is not None else None
    child = out
    for parent in out.parents:
        if is_run(parent):
            real = parent.resolve()
            if real != own or child.name in RUN_OWN:
                where = "the run it attacks" if real == own else "another run"
                raise PixelpilotError(f"{flag} {out} is inside {where} ({parent}); a command writes only into "
                                      "its own folder: choose a folder outside the run")
        child = parent


def check_new_run(out: str | Path, flag: str = "--out") -> None:
    """train/defend ``--out``: a new or empty folder (or one holding a run: train says to resume it),
    never a folder of the user's own files (a progress.jsonl there would be appended to)."""
    out = Path(out)
    check_not_in_run(out, flag)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        what = "a symbolic link" if out.is_symlink() else "a file"
        raise PixelpilotError(f"{flag} {out} is {what}, not a folder; choose a new folder for the run")
    if not out.is_dir() or is_run(out) or (out / "checkpoints").is_dir():
        return
    names = sorted(p.name for p in out.iterdir() if p.name != ".lock")
    if names:
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        raise PixelpilotError(f"{flag} {out} already holds files pixelpilot did not write ({shown}); choose a new "
                              "or empty folder for the run")


def check_output(out: str | Path, command: str, force: bool, flag: str = "--out", own_run: Path | None = None) -> Path:
    """Refuse ``out`` unless it is new, empty, was written by ``command`` before, or ``force``; and
    (force or not) unless it is outside every run but ``own_run``."""
    out = Path(out)
    check_not_in_run(out, flag, own_run)
    if out.exists() and not out.is_dir():
        raise PixelpilotError(f"{flag} {out} is a file, not a folder; choose a folder for the results")
    if not out.exists() or force or not any(out.iterdir()) or _made_by(out, command):
        return out
    raise PixelpilotError(f"{flag} {out} already holds {_holds(out)}, not the output of pixelpilot {command}; "
                          f"choose a new folder, or pass --force to write into it anyway")


def owns_output(out: str | Path, command: str) -> bool:
    """Whether ``command``'s new set of files replaces all of ``out`` (new, empty, or its own earlier
    output), rather than going in beside files it did not write (``--force``)."""
    out = Path(out)
    return not out.is_dir() or not any(out.iterdir()) or _made_by(out, command)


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


__all__ = ["check_evaluation_target", "check_new_run", "check_not_in_run", "check_output", "owns_output"]
