"""Statistics of evaluation results (pure functions)."""

from __future__ import annotations

import numpy as np


def bootstrap_ci(values, level: float = 0.95, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan"), float("nan")
    if values.size == 1:
        return float(values[0]), float(values[0])
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(n, values.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


# Two-sided 95% Student-t quantiles t_{0.975, df}, df = 1..30 (beyond 30 the normal 1.96 is within 2%).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)


def t_ci95(values) -> tuple[float, float]:
    """95% Student-t confidence interval of the mean: the interval for a few seeds (bootstrapping three
    values gives an interval far too narrow). One value: (v, v); none: (nan, nan)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan"), float("nan")
    m = float(values.mean())
    if values.size == 1:
        return m, m
    df = values.size - 1
    half = (_T975[df - 1] if df <= len(_T975) else 1.96) * float(values.std(ddof=1)) / np.sqrt(values.size)
    return float(m - half), float(m + half)
