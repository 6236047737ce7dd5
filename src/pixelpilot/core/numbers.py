"""Numbers as users write them in specs and configs: ``0.5``, ``1e-3`` or a fraction ``4/255``."""

from __future__ import annotations

import math


def parse_number(text: str) -> float:
    """``"4/255"`` -> 0.0157, ``"0.5"`` -> 0.5; ValueError (with the fix) on anything else."""
    try:
        if "/" in text:
            num, den = text.split("/")
            value = float(num) / float(den)
        else:
            value = float(text)
    except (ValueError, ZeroDivisionError):
        raise ValueError(f"{text!r} is not a number (write e.g. 0.5 or 4/255)") from None
    if not math.isfinite(value):
        raise ValueError(f"{text!r} is not a finite number (write e.g. 0.5 or 4/255)")
    return value


def fraction_of_range(value: float | str, name: str) -> float:
    """A budget in (0, 1] as a fraction of the observation's range (``4/255`` = 4 grey levels)."""
    v = parse_number(value) if isinstance(value, str) else float(value)
    if not 0.0 < v <= 1.0:
        raise ValueError(f"{name}={value} is not in (0, 1]; it is a fraction of the observation's range "
                         "(4 grey levels of a uint8 image: 4/255)")
    return v
