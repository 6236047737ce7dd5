"""Parse a dream frame into a playable layout by colour segmentation (issue 4, item 3(d)).

A dream frame is what the diffusion model samples: roughly the real frames' colours (black
background, red obstacles, green goal, blue agent; paper section 3, Figure 5), but blurry, off-colour
and with elements amalgamated into shapes no generated layout has (paper Figure 3: "the elements they
amalgamate can be distorted or surreal"). The parser keeps what an episode needs and rejects the rest:

* a pixel has colour c when channel c is bright (``>= min_value``) and beats the other two channels
  by ``min_margin``. Channel dominance, not exact equality, so blurred edges (e.g. (180, 40, 30)) and
  tinted pixels still count, while dark noise and mixed colours (purple, yellow, grey) count as
  background. The paper is silent on this; these thresholds are ours. ``min_value`` = 80 rather than
  128 keeps dim markers: an 84x84 world trained at 24x24 with area averaging (``DiffusionConfig.
  downscale = "area"``) has markers at about half brightness and samples that keep them dim; with 100
  instead of 80, 7% instead of 3% of such samples lost their agent or goal.
* agent = the largest 8-connected blue blob, goal = the largest green blob (``cv2.connectedComponents
  WithStats``); each sits on the cell under its centroid. Blobs smaller than ``min_blob_pixels`` do
  not count: a speck of blue is noise, not an agent.
* obstacles = the red mask in whatever shape it has, minus red specks smaller than
  ``min_obstacle_pixels``; :func:`~pixelpilot.worlds.navigation.layout.layout_from_masks` blocks every
  cell the mask touches (or more than ``block_fraction`` of it).

Rejection reasons, checked in this order: ``no_agent``, ``no_goal``, ``overlap`` (agent and goal in the
same cell, or either on a blocked cell), ``unreachable`` (no 4-connected free path,
:func:`~pixelpilot.worlds.navigation.layout.shortest_path`), ``too_close`` (a path shorter than
``min_distance`` moves; with the default of 1 this never fires, since ``overlap`` already catches the
same cell). ``ok`` is a playable layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pixelpilot.worlds.navigation.layout import Layout, WorldSpec, layout_from_masks, shortest_path

REASONS = ("ok", "no_agent", "no_goal", "overlap", "unreachable", "too_close")


@dataclass(frozen=True)
class ParseResult:
    layout: Layout | None     # None unless reason == "ok"
    reason: str               # one of REASONS

    @property
    def ok(self) -> bool:
        return self.reason == "ok"


def colour_masks(img_chw: np.ndarray, min_value: int = 80, min_margin: int = 50) -> dict[str, np.ndarray]:
    """[H, W] bool masks ``red``, ``green``, ``blue``: the channel is >= ``min_value`` and exceeds both
    other channels by >= ``min_margin``. The masks are disjoint (one channel can dominate at most)."""
    img = np.asarray(img_chw)
    if img.ndim != 3 or img.shape[0] != 3 or img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 [3, H, W] RGB frame, got {img.dtype} {img.shape}")
    x = img.astype(np.int16)
    out = {}
    for i, name in enumerate(("red", "green", "blue")):
        others = np.maximum(x[(i + 1) % 3], x[(i + 2) % 3])
        out[name] = (x[i] >= min_value) & (x[i] - others >= min_margin)
    return out


def blobs(mask: np.ndarray, min_pixels: int) -> list[tuple[int, float, float]]:
    """(area, y, x) of every 8-connected component of ``mask`` with >= ``min_pixels`` pixels, largest
    first (ties: the order OpenCV labels them, i.e. top-most first)."""
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    out = [(int(stats[k, cv2.CC_STAT_AREA]), float(centroids[k, 1]), float(centroids[k, 0])) for k in range(1, n)]
    out = [b for b in out if b[0] >= min_pixels]
    out.sort(key=lambda b: -b[0])  # stable: equal areas keep OpenCV's order
    return out


def largest_blob(mask: np.ndarray, min_pixels: int) -> tuple[float, float] | None:
    """Centroid (y, x) of the largest 8-connected component of ``mask``, or None if it has fewer than
    ``min_pixels`` pixels."""
    found = blobs(mask, min_pixels)
    return (found[0][1], found[0][2]) if found else None


def drop_specks(mask: np.ndarray, min_pixels: int) -> np.ndarray:
    """``mask`` without its 8-connected components smaller than ``min_pixels``."""
    if min_pixels <= 1:
        return mask.astype(bool)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_pixels
    return keep[labels]


def pixel_to_cell(y: float, x: float, spec: WorldSpec) -> tuple[int, int]:
    """The cell under pixel position (y, x), clamped into the grid (a centroid in the black border of a
    world whose size is not a multiple of the grid lands on the nearest edge cell)."""
    r = int(np.floor((y - spec.offset) / spec.cell))
    c = int(np.floor((x - spec.offset) / spec.cell))
    return min(max(r, 0), spec.grid - 1), min(max(c, 0), spec.grid - 1)


def default_min_blob_pixels(spec: WorldSpec) -> int:
    """Half the agent/goal marker's area (a 2x2 marker at 2 px per cell: 2 px; 5x5 at 7 px: 12 px)."""
    side = spec.cell - 2 * spec.inset
    return max(1, side * side // 2)


def parse_frame(img_chw: np.ndarray, spec: WorldSpec, block_fraction: float = 0.0,
                min_blob_pixels: int | None = None, min_obstacle_pixels: int = 1, min_distance: int = 1,
                min_value: int = 80, min_margin: int = 50) -> ParseResult:
    """One uint8 [3, H, W] frame (H = W = ``spec.size``) -> :class:`ParseResult`.

    ``min_blob_pixels`` defaults to :func:`default_min_blob_pixels`. ``min_obstacle_pixels`` = 1 keeps
    every red pixel (any of them blocks its cell, as in real frames); raise it to ignore red specks.
    The layout's ``meta`` holds the shortest path, the pixel count of each colour and the number of
    agent- and goal-sized blobs (more than one: an amalgamated, surreal sample; the largest wins)."""
    img = np.asarray(img_chw)
    if img.shape[1:] != (spec.size, spec.size):
        raise ValueError(f"frame is {img.shape[1:]}, the world is {spec.size}x{spec.size}")
    masks = colour_masks(img, min_value=min_value, min_margin=min_margin)
    min_blob = default_min_blob_pixels(spec) if min_blob_pixels is None else int(min_blob_pixels)
    agents = blobs(masks["blue"], min_blob)
    if not agents:
        return ParseResult(None, "no_agent")
    goals = blobs(masks["green"], min_blob)
    if not goals:
        return ParseResult(None, "no_goal")
    start, goal = pixel_to_cell(*agents[0][1:], spec), pixel_to_cell(*goals[0][1:], spec)
    obstacles = drop_specks(masks["red"], min_obstacle_pixels)
    # Extra agent/goal blobs are dropped (the dream world is redrawn from the layout with one of each);
    # their count says how surreal the sample was.
    meta = {"pixels": {k: int(v.sum()) for k, v in masks.items()},
            "blobs": {"agent": len(agents), "goal": len(goals)}}
    layout = layout_from_masks(obstacles, start, goal, spec, block_fraction=block_fraction, source="dream",
                               meta=meta)
    if start == goal or layout.blocked[start] or layout.blocked[goal]:
        return ParseResult(None, "overlap")
    d = shortest_path(layout.blocked, start, goal)
    if d is None:
        return ParseResult(None, "unreachable")
    if d < min_distance:
        return ParseResult(None, "too_close")
    layout.meta["shortest_path"] = d
    return ParseResult(layout, "ok")


def parse_frames(imgs: np.ndarray, spec: WorldSpec, **kwargs) -> list[ParseResult]:
    """:func:`parse_frame` over [N, 3, H, W] frames, in order (the figure titles each with its reason)."""
    return [parse_frame(img, spec, **kwargs) for img in imgs]


def count_reasons(results: list[ParseResult]) -> dict[str, int]:
    """How many results have each reason; every one of :data:`REASONS` is present, zeros included."""
    counts = dict.fromkeys(REASONS, 0)
    for r in results:
        counts[r.reason] += 1
    return counts


def parse_batch(imgs: np.ndarray, spec: WorldSpec, **kwargs) -> tuple[list[Layout], dict[str, int]]:
    """Parse [N, 3, H, W] frames: the valid layouts (in sample order) and the count of each reason.
    Valid fraction = counts["ok"] / N. ``kwargs`` go to :func:`parse_frame`."""
    results = parse_frames(imgs, spec, **kwargs)
    return [r.layout for r in results if r.layout is not None], count_reasons(results)


__all__ = ["REASONS", "ParseResult", "blobs", "colour_masks", "count_reasons", "default_min_blob_pixels", "drop_specks",
           "largest_blob", "parse_batch", "parse_frame", "parse_frames", "pixel_to_cell"]
