"""Checks shared by the worlds' env arguments (dataclass configs built from gymnasium kwargs): an
unknown name, or a value that should be an integer of at least some size, is one line naming the
argument and the fix."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from pixelpilot.core.errors import PixelpilotError


def check_names(env: str, cls: type, kwargs: dict[str, Any]) -> None:
    """Every key of ``kwargs`` is a field of the dataclass ``cls``."""
    names = {f.name for f in fields(cls)}
    for k in kwargs:
        if k not in names:
            raise PixelpilotError(f"{env} has no argument {k!r}; remove it or use one of: {', '.join(sorted(names))}")


def invalid(env: str, obj: Any, name: str, fix: str) -> PixelpilotError:
    return PixelpilotError(f"{env} argument {name}={getattr(obj, name)!r} is invalid; {fix}")


def check_ints(env: str, obj: Any, minimums: dict[str, int]) -> None:
    """Each named attribute of ``obj`` is an integer (not a bool) >= its minimum."""
    for name, lo in minimums.items():
        v = getattr(obj, name)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
            raise invalid(env, obj, name, f"pass an integer >= {lo}")


__all__ = ["check_ints", "check_names", "invalid"]
