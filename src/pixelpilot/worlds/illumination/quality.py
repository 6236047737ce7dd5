"""Image quality metric and reward of paper 000 section III.B.1 (equations 1-5), as pure functions.

    E   = -sum_i p_i log2 p_i            entropy of the 8-bit histogram (eq. 1; the paper drops the minus)
    L   = fraction of pixels with CIELAB L* (scaled to 0-255) >= 230           (eq. 2)
    L_w = w(level) * L,  w from the user-feedback Gaussian N(205.3, 20.2)       (eq. 3)
    q   = w1 * E + w2 * L_w + c,  w1 = 0.3, w2 = 0.7                            (eq. 4)
    r   = 1 if q >= 0 else 0                                                    (eq. 5)

Where the paper is silent, the choices are settings of :class:`QualityConfig`:

* The histogram is that of the grey image (OpenCV's RGB->GRAY luma), 256 bins.
* ``entropy_scale``: E is divided by log2(256) = 8 by default so that E and L_w both lie in [0, 1] and
  q is the "weighted average between entropy and luminance" the paper describes; 1 keeps bits.
* ``weight_norm``: the raw pdf peaks at 1/(20.2 sqrt(2 pi)) = 0.0197, which makes L_w tiny next to
  E; ``peak`` (default) scales the Gaussian so its peak is 1, ``pdf`` keeps the paper's raw density.
* The combined level of a setting (the Gaussian's argument) is formed by :func:`combined_level`,
  default the mean of the two lamps' DALI levels (0-254, the same scale as mu = 205.3).
* c is not given: :func:`calibrate_c` picks it on the training vehicles so that a chosen fraction of
  their images lies in the zone q >= 0.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

ENTROPY_BITS = 8.0  # log2(256): the largest entropy of an 8-bit histogram


class QualityConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    w1: float = 0.3                     # paper eq. 4: weight of the entropy
    w2: float = 0.7                     # paper eq. 4: weight of the weighted luminance
    c: float | None = None              # paper eq. 4 shift; None: calibrate on the training vehicles
    zone_fraction: float = Field(0.2, gt=0.0, lt=1.0)  # calibration: share of training images with q >= 0
    threshold: float = Field(230.0, ge=0.0, le=255.0)  # paper eq. 2: L* saturation point (0-255 scale)
    mu: float = 205.3                   # paper Fig. 2c: user-feedback Gaussian mean (combined level)
    sigma: float = Field(20.2, gt=0.0)  # paper Fig. 2c: its standard deviation
    weight_norm: Literal["peak", "pdf"] = "peak"
    entropy_scale: float = Field(ENTROPY_BITS, gt=0.0)  # E is divided by this (1: bits)
    combined_level: Literal["mean", "max", "sum"] = "mean"


def combined_level(lamp1: np.ndarray, lamp2: np.ndarray, how: str = "mean") -> np.ndarray:
    """The single illumination level of a two-lamp setting (paper: 'combined illumination level')."""
    a, b = np.asarray(lamp1, np.float64), np.asarray(lamp2, np.float64)
    if how == "mean":
        return (a + b) / 2.0
    if how == "max":
        return np.maximum(a, b)
    if how == "sum":
        return a + b
    raise ValueError(f"unknown combined level {how!r}")


def _hwc(img: np.ndarray) -> np.ndarray:
    """Accept CHW (3,H,W) as in observations or HWC (H,W,3); return contiguous HWC uint8."""
    if img.dtype != np.uint8:
        raise TypeError(f"expected a uint8 image, got {img.dtype}")
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
        img = img.transpose(1, 2, 0)
    return np.ascontiguousarray(img)


def entropy(img: np.ndarray) -> float:
    """Shannon entropy in bits of the 256-bin grey-level histogram (eq. 1 with its minus sign)."""
    hwc = _hwc(img)
    grey = cv2.cvtColor(hwc, cv2.COLOR_RGB2GRAY) if hwc.ndim == 3 else hwc
    counts = np.bincount(grey.ravel(), minlength=256).astype(np.float64)
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log2(p)).sum())


def lightness(img: np.ndarray) -> np.ndarray:
    """CIELAB L* of each pixel on the 0-255 scale (OpenCV's 8-bit Lab stores L* * 255 / 100)."""
    return cv2.cvtColor(_hwc(img), cv2.COLOR_RGB2LAB)[..., 0]


def luminance_fraction(img: np.ndarray, threshold: float = 230.0) -> float:
    """Fraction of pixels whose L* (0-255) is >= threshold (eq. 2)."""
    return float((lightness(img) >= threshold).mean())


def mean_lightness(img: np.ndarray) -> float:
    """Mean L* on the 0-255 scale; the brightness measured by the classic feedback controller."""
    return float(lightness(img).mean())


def user_weight(level: np.ndarray | float, cfg: QualityConfig) -> np.ndarray:
    """The user-feedback Gaussian over the combined level (eq. 3), normalised per ``weight_norm``."""
    z = (np.asarray(level, np.float64) - cfg.mu) / cfg.sigma
    g = np.exp(-0.5 * z * z)
    return g if cfg.weight_norm == "peak" else g / (cfg.sigma * np.sqrt(2.0 * np.pi))


def quality_terms(E: np.ndarray, L: np.ndarray, level: np.ndarray, cfg: QualityConfig,
                  c: float | None = None) -> dict[str, np.ndarray]:
    """All terms of eq. 1-5 for arrays of entropy E (bits), luminance L and combined level."""
    c = cfg.c if c is None else c
    if c is None:
        raise ValueError("quality constant c is not set; calibrate it with calibrate_c first")
    E = np.asarray(E, np.float64)
    w = user_weight(level, cfg)
    Lw = w * np.asarray(L, np.float64)
    q = cfg.w1 * E / cfg.entropy_scale + cfg.w2 * Lw + c
    return {"entropy": E, "luminance": np.asarray(L, np.float64), "weight": w, "luminance_weighted": Lw,
            "q": q, "reward": (q >= 0).astype(np.float64)}


def quality_no_shift(E: np.ndarray, L: np.ndarray, level: np.ndarray, cfg: QualityConfig) -> np.ndarray:
    """q without the constant c (w1 E + w2 L_w)."""
    return quality_terms(E, L, level, cfg, c=0.0)["q"]


def calibrate_c(E: np.ndarray, L: np.ndarray, level: np.ndarray, cfg: QualityConfig) -> float:
    """c such that a ``zone_fraction`` share of the given (training) images has q >= 0."""
    q0 = quality_no_shift(E, L, level, cfg).ravel()
    return float(-np.quantile(q0, 1.0 - cfg.zone_fraction))


def reward(q: np.ndarray | float) -> np.ndarray:
    """Paper eq. 5 / Fig. 3: 1 for q >= 0, else 0."""
    return (np.asarray(q) >= 0).astype(np.float64)


def image_stats(images: np.ndarray, threshold: float = 230.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entropy, luminance fraction and mean L* of every image in an (..., 3, H, W) uint8 array."""
    flat = images.reshape(-1, *images.shape[-3:])
    E = np.empty(len(flat))
    L = np.empty(len(flat))
    M = np.empty(len(flat))
    for i, img in enumerate(flat):
        E[i] = entropy(img)
        lstar = lightness(img)
        L[i] = float((lstar >= threshold).mean())
        M[i] = float(lstar.mean())
    shape = images.shape[:-3]
    return E.reshape(shape), L.reshape(shape), M.reshape(shape)
