"""Checks shared by the worlds' env arguments (dataclass configs built from gymnasium kwargs): an
unknown name, or a value that should be an integer of at least some size, is one line naming the
argument and the fix."""

from __future__ import annotations

import difflib
from dataclasses import fields
from typing import Any, TypeVar

import numpy as np

from pixelpilot.core.errors import PixelpilotError


T = TypeVar("T")


def check_names(env: str, cls: type, kwargs: dict[str, Any]) -> None:
    """Every key of ``kwargs`` is an init field of the dataclass ``cls``."""
    names = sorted(f.name for f in fields(cls) if f.init)
    for k in kwargs:
        if k not in names:
            near = difflib.get_close_matches(str(k), names, n=1)
            hint = f"did you mean {near[0]!r}? Otherwise " if near else ""
            raise PixelpilotError(f"{env} has no argument {k!r}; {hint}remove it or use one of: {', '.join(names)}")


def from_kwargs(cls: type[T], env: str, kwargs: dict[str, Any], tuples: tuple[str, ...] = ()) -> T:
    """A world's frozen settings dataclass from gymnasium kwargs: unknown names refused, the lists a
    YAML config gives for ``tuples`` made tuples, then ``validate()`` (one line naming the argument)."""
    check_names(env, cls, kwargs)
    kw = dict(kwargs)
    for k in tuples:
        if isinstance(kw.get(k), list):
            kw[k] = tuple(kw[k])
    cfg = cls(**kw)
    cfg.validate()
    return cfg


def invalid(env: str, obj: Any, name: str, fix: str) -> PixelpilotError:
    return PixelpilotError(f"{env} argument {name}={getattr(obj, name)!r} is invalid; {fix}")


def check_ints(env: str, obj: Any, minimums: dict[str, int]) -> None:
    """Each named attribute of ``obj`` is an integer (not a bool) >= its minimum."""
    for name, lo in minimums.items():
        v = getattr(obj, name)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
            raise invalid(env, obj, name, f"pass an integer >= {lo}")


__all__ = ["check_ints", "check_names", "from_kwargs", "invalid"]
