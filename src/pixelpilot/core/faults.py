"""Fault injection for the kill tests: ``PIXELPILOT_FAULT=POINT[:N]`` ends the process at the Nth
time it reaches ``fault(POINT)`` (default the first), with ``os._exit`` (no cleanup, no flush: as a
SIGKILL or a power cut would), so every save step can be tested for resumability without timing luck.

Points (in the order a checkpoint save reaches them): ``checkpoint.files_written``,
``checkpoint.fsynced``, ``checkpoint.renamed``, ``checkpoint.latest_written``, ``checkpoint.pruned``;
``best.files_written``, ``best.pointer_written``, ``best.pruned``; ``io.before_replace`` (every
atomic file write); ``train.logged`` (after each progress row, before any checkpoint too). Outside
training: ``staged.before_swap`` and ``staged.swapped`` (a command's staged output folder, e.g. attack's).
"""

from __future__ import annotations

import os

ENV = "PIXELPILOT_FAULT"
POINTS = ("train.logged", "checkpoint.files_written", "checkpoint.fsynced", "checkpoint.renamed",
          "checkpoint.latest_written", "checkpoint.pruned", "best.files_written", "best.pointer_written",
          "best.pruned", "io.before_replace")
EXIT_STATUS = 86  # what a faulted process exits with
_hits: dict[str, int] = {}


def _exit(point: str) -> None:
    os._exit(EXIT_STATUS)


# what a fault does; tests replace it (e.g. to raise) to run the kill matrix inside one process
action = _exit


def fault(point: str) -> None:
    spec = os.environ.get(ENV)
    if not spec:
        return
    name, _, count = spec.partition(":")
    if name != point:
        return
    _hits[point] = _hits.get(point, 0) + 1
    if _hits[point] == (int(count) if count.isdigit() else 1):
        action(point)


def reset() -> None:
    _hits.clear()
