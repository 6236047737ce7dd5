"""When an attack is on: always, a duty cycle, or random bursts with a frequency and a duration.

Paper 004 (section I.A.1) characterises a DoS attack by its *frequency* ("the number of times a DoS
attack happens over a period") and its *duration* ("how long each attack lasts"), and runs 100 % and
50 % disruption (section II.B.1.a) without saying how the 50 % is laid out in time. Our choices:

- ``always``: every step from ``start`` on.
- ``duty``: steps ``start + k*period + [0, duty*period)`` are attacked, so any whole number of periods
  is attacked exactly ``duty`` of the time (the phase is fixed, not random, so the count is exact).
- ``random``: at each unattacked step an attack starts with probability ``frequency`` and lasts
  ``duration`` steps (this step included). Idle gaps are geometric with mean (1 - f)/f steps, so
  the long-run attacked share is ``f*d / (f*d + 1 - f)`` (f = 0.05, d = 10: 34 %); reports give the
  measured share.

Step 0 is the observation returned by ``reset``; step t the one returned by the t-th ``step``.
A schedule draws from the generator it is given at ``reset`` (the wrapper seeds it from the env's
reset seed), one draw per step for ``random``, so a fixed seed gives a fixed schedule.
"""

from __future__ import annotations

import numpy as np


class Schedule:
    """Sequential on/off schedule; call ``reset(rng)`` then ``next()`` once per observation."""

    def __init__(
        self,
        schedule: str = "always",
        duty: float = 0.5,
        period: int = 10,
        frequency: float = 0.05,
        duration: int = 10,
        start: int = 0,
    ):
        if schedule not in ("always", "duty", "random"):
            raise ValueError(f"unknown schedule {schedule!r}")
        self.kind, self.duty, self.period = schedule, float(duty), int(period)
        self.frequency, self.duration, self.start = float(frequency), int(duration), int(start)
        self.on_steps = round(self.duty * self.period)
        self._rng = np.random.default_rng(0)
        self._t = -1
        self._left = 0  # random: attacked steps left in the current burst

    @classmethod
    def from_params(cls, params: dict) -> Schedule:
        keys = ("schedule", "duty", "period", "frequency", "duration", "start")
        return cls(**{k: params[k] for k in keys if k in params})

    def reset(self, rng: np.random.Generator) -> None:
        self._rng, self._t, self._left = rng, -1, 0

    def next(self) -> bool:
        """Whether the next observation (step t = 0, 1, ...) is attacked."""
        self._t += 1
        t = self._t - self.start
        if t < 0:
            return False
        if self.kind == "always":
            return True
        if self.kind == "duty":
            return (t % self.period) < self.on_steps
        if self._left > 0:
            self._left -= 1
            return True
        if self._rng.random() < self.frequency:
            self._left = self.duration - 1
            return True
        return False


def schedule_mask(n: int, rng: np.random.Generator | int = 0, **params) -> np.ndarray:
    """The first ``n`` on/off steps of a schedule, as a bool array (pure: for tests and reports)."""
    s = Schedule(**params)
    s.reset(np.random.default_rng(rng) if isinstance(rng, int) else rng)
    return np.array([s.next() for _ in range(n)], dtype=bool)
