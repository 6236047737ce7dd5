"""The tasks: ``pixelpilot run NAME`` and ``pixelpilot sweep --task NAME`` look NAME up here.

Each entry names a module whose ``TASK`` is a :class:`pixelpilot.tasks.protocol.Task`; the first line
of the module's docstring is the task's one-line summary (``pixelpilot run --help`` lists them).
Modules are imported only when their task runs (they pull in mujoco, torchvision, diffusers), and the
summaries are read from the source without importing it.
"""

from __future__ import annotations

import ast
import importlib
import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.tasks.protocol import Task

TASKS: dict[str, str] = {
    "active-shooting": "pixelpilot.tasks.active_shooting",
    "atari": "pixelpilot.tasks.atari",
    "cartpole": "pixelpilot.tasks.cartpole",
    "driving": "pixelpilot.tasks.driving",
    "illumination": "pixelpilot.tasks.illumination",
    "navigation": "pixelpilot.tasks.navigation",
    "navigation-compare": "pixelpilot.tasks.navigation.compare",
    "robot": "pixelpilot.tasks.robot",
}


@dataclass
class TaskOptions:
    out: Path
    config: Path | None = None          # a YAML file replacing the task's default config
    overrides: list[str] = field(default_factory=list)  # --set a.b=value
    seed: int | None = None
    device: str | None = None
    quiet: bool = False
    extra: dict = field(default_factory=dict)  # task-specific CLI flags (e.g. dream=True)


def cli_overrides(overrides: list[str], seed: int | None = None, device: str | None = None) -> list[str]:
    """--set overrides plus the --seed/--device shortcuts, in that order."""
    out = list(overrides)
    if seed is not None:
        out.append(f"train.seed={seed}")
    if device is not None:
        out.append(f"train.device={device}")
    return out


def packaged_config(name: str) -> Path:
    """A config shipped with pixelpilot (src/pixelpilot/configs/NAME)."""
    return Path(str(importlib.resources.files("pixelpilot") / "configs" / name))


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise PixelpilotError(f"unknown task {name!r}; choose one of: {', '.join(sorted(TASKS))}")
    return importlib.import_module(TASKS[name]).TASK


def task_summaries() -> dict[str, str]:
    """name -> the first line of its module's docstring, read from the source (nothing imported)."""
    here = Path(__file__).resolve().parent  # the tasks package: its modules' files, found without importing them
    out = {}
    for name, module in TASKS.items():
        base = here.joinpath(*module.split(".")[2:])
        source = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
        doc = ast.get_docstring(ast.parse(source.read_text(encoding="utf-8"))) or ""
        out[name] = doc.strip().splitlines()[0] if doc.strip() else ""
    return out


__all__ = ["TASKS", "TaskOptions", "cli_overrides", "get_task", "packaged_config", "task_summaries"]
