"""Schedules as pure functions of the step counter."""


def linear_schedule(start: float, end: float, duration: int, step: int) -> float:
    """Linear from ``start`` at step 0 to ``end`` at ``duration``, then constant."""
    if duration <= 0:
        return end
    frac = min(max(step / duration, 0.0), 1.0)
    return start + frac * (end - start)
