"""A rich progress bar for training: steps, steps/s, recent return, epsilon, time left."""

from __future__ import annotations

import sys

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class TrainProgress:
    def __init__(self, total: int, start: int = 0, disable: bool = False, description: str = "train"):
        self.disabled = disable
        if disable:
            return
        self.progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[sps]:>7} steps/s"), TextColumn("return {task.fields[ret]:>8}"),
            TextColumn("eps {task.fields[eps]:.3f}"), TimeElapsedColumn(), TimeRemainingColumn(),
            transient=False, refresh_per_second=4 if sys.stderr.isatty() else 0.2,
            # Logs (no terminal) get a fixed, wide line instead of rich's 80-column default.
            console=Console(stderr=True, width=None if sys.stderr.isatty() else 130),
        )
        self.task = self.progress.add_task(description, total=total, completed=start, sps="-", ret="-", eps=1.0)
        self.progress.start()

    def update(self, step: int, recent_return: float | None, epsilon: float) -> None:
        if self.disabled:
            return
        task = self.progress.tasks[0]
        speed = task.speed
        self.progress.update(self.task, completed=step, eps=epsilon,
                             sps=f"{speed:,.0f}" if speed else "-",
                             ret="-" if recent_return is None else f"{recent_return:.2f}")

    def close(self) -> None:
        if not self.disabled:
            self.progress.stop()
