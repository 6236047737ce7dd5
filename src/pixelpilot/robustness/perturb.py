"""Pure numpy math of the non-gradient attacks, on one reading (one sensor's array).

Arrays are what pixelpilot envs emit: uint8 images CHW (or stacked K,C,H,W; the spatial axes are
always the last two) or float vectors. Every function returns a new array of the input's dtype
inside ``[low, high]`` and never modifies its input.
"""

from __future__ import annotations

import numpy as np


def clip_to(x: np.ndarray, low: np.ndarray | float, high: np.ndarray | float, dtype: np.dtype) -> np.ndarray:
    """Round (integer dtypes) and clip into [low, high], cast to ``dtype``."""
    x = np.asarray(x)
    if np.issubdtype(dtype, np.integer):
        x = np.rint(x)
    return np.clip(x, low, high).astype(dtype, copy=False)


def nodata_value(low: np.ndarray, high: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The constant "no signal" reading of fill=nodata: the middle of a finite range (grey, 127 for
    uint8 images), else 0 clipped into the space."""
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    mid = np.where(np.isfinite(low) & np.isfinite(high), (low + high) / 2, 0.0)
    return clip_to(np.floor(mid), low, high, dtype)


def dos_fill(
    x: np.ndarray, fill: str, held: np.ndarray | None, low, high, value: float | None = None
) -> np.ndarray:
    """The reading a DoS attack leaves: ``zeros`` (0 clipped into the space), ``hold`` (the last
    genuine reading ``held``; zeros if there was none), ``nodata`` (``value`` or the mid-range)."""
    if fill == "hold" and held is not None:
        return held.copy()
    if fill == "nodata":
        v = (
            nodata_value(low, high, x.dtype)
            if value is None
            else clip_to(np.full(x.shape, value), low, high, x.dtype)
        )
        return np.broadcast_to(v, x.shape).astype(x.dtype, copy=True)
    return clip_to(np.zeros(x.shape), low, high, x.dtype)


_GAUSS: np.ndarray | None = None


def gaussian_table() -> np.ndarray:
    """The 65536 equiprobable quantiles of N(0, 1) (bin midpoints, tails at +-4.3 sigma)."""
    global _GAUSS
    if _GAUSS is None:
        import torch

        u = (torch.arange(65536, dtype=torch.float64) + 0.5) / 65536
        _GAUSS = torch.special.ndtri(u).float().numpy()
    return _GAUSS


def add_noise(x: np.ndarray, std: float, rng: np.random.Generator, low, high) -> np.ndarray:
    """Gaussian sensor noise of standard deviation ``std`` (the reading's units), rounded and clipped.

    The normal draws come from a 65536-quantile table indexed by random uint16s: 2.5x faster than
    numpy's normal sampler per frame (it kept noise attacks from the < 1.2x evaluation-time goal),
    and indistinguishable from N(0, std) once rounded to grey levels (truncated at 4.3 sigma)."""
    if std == 0:
        return x.copy()
    noisy = gaussian_table()[rng.integers(0, 65536, x.shape, dtype=np.uint16)]
    noisy *= np.float32(std)
    noisy += x
    if np.issubdtype(x.dtype, np.integer):
        np.rint(noisy, out=noisy)
    np.clip(noisy, low, high, out=noisy)
    return noisy.astype(x.dtype)


def patch_corner(shape: tuple[int, ...], size: int, rng: np.random.Generator) -> tuple[int, int, int]:
    """A uniformly drawn top-left corner for a ``size`` square patch fully inside the image (H, W last);
    returns (row, col, size) with the size cut to the image."""
    h, w = shape[-2], shape[-1]
    s = min(size, h, w)
    return int(rng.integers(0, h - s + 1)), int(rng.integers(0, w - s + 1)), s


def occlusion_patch(
    shape: tuple[int, ...], corner: tuple[int, int, int], value: float, low, high, dtype: np.dtype
) -> np.ndarray:
    """The constant patch of ``occlude``, clipped into [low, high] element by element."""
    r, c, s = corner
    lo = np.broadcast_to(low, shape)[..., r : r + s, c : c + s]
    hi = np.broadcast_to(high, shape)[..., r : r + s, c : c + s]
    return clip_to(np.full(lo.shape, value, np.float64), lo, hi, dtype)


def occlude(
    x: np.ndarray, corner: tuple[int, int, int], value: float | np.ndarray, low=None, high=None
) -> np.ndarray:
    """A square patch painted with a constant ``value`` on every channel (a sticker on the lens);
    ``value`` may be the prepared ``occlusion_patch``."""
    r, c, s = corner
    patch = (
        value
        if isinstance(value, np.ndarray)
        else occlusion_patch(x.shape, corner, value, low, high, x.dtype)
    )
    y = x.copy()
    y[..., r : r + s, c : c + s] = patch
    return y


def freeze_region(x: np.ndarray, frozen: np.ndarray, corner: tuple[int, int, int]) -> np.ndarray:
    """``x`` with the patch at ``corner`` replaced by ``frozen`` (that patch as it was when the
    attack began): part of the image stops changing."""
    r, c, s = corner
    y = x.copy()
    y[..., r : r + s, c : c + s] = frozen
    return y


def crop(x: np.ndarray, corner: tuple[int, int, int]) -> np.ndarray:
    r, c, s = corner
    return x[..., r : r + s, c : c + s].copy()


def change_pixels(x: np.ndarray, count: int, rng: np.random.Generator, low, high) -> np.ndarray:
    """``count`` pixels at random positions set to a random saturated colour (each channel at its
    minimum or maximum): the random form of the one-pixel attack paper 004 cites ([20] Su et al.
    search the pixel and colour by differential evolution; we draw them, which needs no model)."""
    y = x.copy()
    h, w = x.shape[-2], x.shape[-1]
    where = rng.integers(0, h * w, count)
    rows, cols = where // w, where % w
    bits = rng.integers(0, 2, (*x.shape[:-2], count), dtype=np.uint8).astype(bool)
    if np.ndim(low) == 0 and np.ndim(high) == 0:
        y[..., rows, cols] = np.where(bits, high, low).astype(x.dtype)
    else:
        lo, hi = np.broadcast_to(low, x.shape), np.broadcast_to(high, x.shape)
        y[..., rows, cols] = np.where(bits, hi[..., rows, cols], lo[..., rows, cols]).astype(x.dtype)
    return y
