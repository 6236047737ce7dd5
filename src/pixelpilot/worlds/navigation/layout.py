"""Navigation worlds: the grid, the layouts, and their pixels (paper 001, section 3).

The world is an RGB image (default 84x84) over a grid of square cells (default 12x12, so 7 px per
cell). Every object sits on cells: the agent (blue) and the goal (green) fill one cell each, minus a
``margin`` of pixels on each side; obstacles (red) are rectangles of whole cells in generated
layouts, and any shape at all in dream layouts. All else is black (paper Figure 5).

A :class:`Layout` is what an episode needs: which cells are blocked, which cell is the goal, where
the agent starts, and the pixel masks that are drawn. Generated layouts come from a layout seed
(:func:`generate_layout`); dream layouts come from pixel masks (:func:`layout_from_masks`). Both run
the same dynamics, because the dynamics only read ``blocked`` and ``goal``.

Choices the paper leaves open: cells (so that moves are whole cells and a frame shows the state
exactly); a cell is blocked if any obstacle pixel touches it (``block_fraction`` > 0 raises that
bar for dream masks); every layout must have a 4-connected free path from the start to the goal
(the paper's agent can always reach its goal), start and goal at least ``min_goal_distance`` cells
apart (Manhattan distance).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

# RGB colours, as the paper describes them (pure primaries on black).
AGENT_RGB = (0, 0, 255)
GOAL_RGB = (0, 255, 0)
OBSTACLE_RGB = (255, 0, 0)


@dataclass(frozen=True)
class WorldSpec:
    size: int = 84                    # image side in pixels
    grid: int = 12                    # cells per side
    obstacles: tuple[int, int] = (3, 6)       # obstacle count, inclusive range
    obstacle_cells: tuple[int, int] = (1, 3)  # obstacle width and height in cells, inclusive range
    min_goal_distance: int = 3        # shortest free path from start to goal, in moves
    margin: int | None = None         # agent/goal inset in pixels (None: 1 if cells are >= 5 px, else 0)

    def __post_init__(self):
        if self.grid < 3:
            raise ValueError(f"grid must be >= 3 cells, got {self.grid}")
        if self.size < self.grid:
            raise ValueError(f"size ({self.size}) must be >= grid ({self.grid}): at least one pixel per cell")
        lo, hi = self.obstacles
        if not 0 <= lo <= hi:
            raise ValueError(f"obstacles must be a range [min, max] with 0 <= min <= max, got {self.obstacles}")
        lo, hi = self.obstacle_cells
        if not 1 <= lo <= hi <= self.grid:
            raise ValueError(f"obstacle_cells must be a range [min, max] within 1..grid, got {self.obstacle_cells}")
        if self.min_goal_distance < 1:
            raise ValueError("min_goal_distance must be >= 1")

    @property
    def cell(self) -> int:
        return self.size // self.grid

    @property
    def offset(self) -> int:
        """Pixels of black border when ``size`` is not a multiple of ``grid`` (centred grid)."""
        return (self.size - self.grid * self.cell) // 2

    @property
    def inset(self) -> int:
        if self.margin is not None:
            return self.margin
        return 1 if self.cell >= 5 else 0

    def cell_box(self, r: int, c: int, inset: int = 0) -> tuple[int, int, int, int]:
        """Inclusive pixel box (y0, x0, y1, x1) of cell (r, c), shrunk by ``inset`` on each side."""
        y0 = self.offset + r * self.cell + inset
        x0 = self.offset + c * self.cell + inset
        return y0, x0, y0 + self.cell - 1 - 2 * inset, x0 + self.cell - 1 - 2 * inset

    def marker_pixels(self) -> np.ndarray:
        """[grid*grid, P] flat pixel indices (y*size+x) of the agent/goal marker in each cell."""
        out = []
        for r in range(self.grid):
            for c in range(self.grid):
                y0, x0, y1, x1 = self.cell_box(r, c, self.inset)
                ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
                out.append((ys * self.size + xs).ravel())
        return np.stack(out).astype(np.int64)


@dataclass
class Layout:
    blocked: np.ndarray                 # [G, G] bool: the agent collides on entering these cells
    goal: tuple[int, int]               # goal cell (row, col)
    start: tuple[int, int]              # agent start cell (row, col)
    obstacle_mask: np.ndarray           # [H, W] bool: red pixels
    rects: list[tuple[int, int, int, int]] | None = None  # obstacle cell rectangles (r0, c0, r1, c1), generated only
    seed: int = -1                      # layout seed (-1: not generated from a seed)
    source: str = "generated"           # generated | dream
    meta: dict = field(default_factory=dict)


def shortest_path(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> int | None:
    """Moves on the shortest 4-connected free path, or None if the goal cannot be reached."""
    g = blocked.shape[0]
    if blocked[start] or blocked[goal]:
        return None
    dist = np.full(blocked.shape, -1, dtype=np.int64)
    dist[start] = 0
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            return int(dist[r, c])
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < g and 0 <= nc < g and not blocked[nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return None


def goal_distances(blocked: np.ndarray, goal: tuple[int, int], moves: np.ndarray) -> np.ndarray:
    """[G, G] int: fewest moves (with the given move set) from each cell to the goal over free cells;
    blocked and unreachable cells get G*G."""
    g = blocked.shape[0]
    far = g * g
    dist = np.full((g, g), far, dtype=np.int64)
    dist[goal] = 0
    frontier = [goal]
    d = 0
    step = [(int(a), int(b)) for a, b in moves]
    while frontier:
        d += 1
        nxt = []
        for r, c in frontier:
            for dr, dc in step:
                nr, nc = r + dr, c + dc
                if 0 <= nr < g and 0 <= nc < g and dist[nr, nc] == far and not blocked[nr, nc]:
                    dist[nr, nc] = d
                    nxt.append((nr, nc))
        frontier = nxt
    return dist


def rects_mask(rects: list[tuple[int, int, int, int]], spec: WorldSpec) -> np.ndarray:
    mask = np.zeros((spec.size, spec.size), dtype=bool)
    for r0, c0, r1, c1 in rects:
        y0, x0, _, _ = spec.cell_box(r0, c0)
        _, _, y1, x1 = spec.cell_box(r1, c1)
        mask[y0:y1 + 1, x0:x1 + 1] = True
    return mask


def cells_mask(blocked: np.ndarray, spec: WorldSpec) -> np.ndarray:
    """[H, W] pixel mask of whole blocked cells (what cell-aligned rectangles cover)."""
    c, o, g = spec.cell, spec.offset, spec.grid
    mask = np.zeros((spec.size, spec.size), dtype=bool)
    mask[o:o + g * c, o:o + g * c] = np.repeat(np.repeat(blocked, c, axis=0), c, axis=1)
    return mask


def connected(blocked: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether a free 4-connected path joins cells a and b (OpenCV connected components)."""
    if blocked[a] or blocked[b]:
        return False
    _, labels = cv2.connectedComponents((~blocked).astype(np.uint8), connectivity=4)
    return bool(labels[a] == labels[b])


def generate_layout(seed: int, spec: WorldSpec, max_tries: int = 1000) -> Layout:
    """A random layout from ``seed``: obstacle rectangles, then start and goal on free cells at least
    ``min_goal_distance`` apart (Manhattan, so the free path is at least as long) and joined by a
    free path. All draws of one try come from one generator call each (resets are on the hot path
    of the batched env)."""
    rng = np.random.default_rng(seed)
    g = spec.grid
    lo, hi = spec.obstacle_cells
    for _ in range(max_tries):
        n = int(rng.integers(spec.obstacles[0], spec.obstacles[1] + 1))
        hw = rng.integers(lo, hi + 1, size=(n, 2))
        corner = (rng.random((n, 2)) * (g - hw + 1)).astype(np.int64)
        blocked = np.zeros((g, g), dtype=bool)
        rects = []
        for (h, w), (r0, c0) in zip(hw.tolist(), corner.tolist()):
            rects.append((r0, c0, r0 + h - 1, c0 + w - 1))
            blocked[r0:r0 + h, c0:c0 + w] = True
        free = np.flatnonzero(~blocked)
        if free.size < 2:
            continue
        a, b = rng.choice(free, size=2, replace=False).tolist()
        start, goal = divmod(a, g), divmod(b, g)
        if abs(start[0] - goal[0]) + abs(start[1] - goal[1]) < spec.min_goal_distance:
            continue
        if not connected(blocked, start, goal):
            continue
        return Layout(blocked=blocked, goal=goal, start=start, obstacle_mask=cells_mask(blocked, spec),
                      rects=rects, seed=int(seed))
    raise ValueError(f"no valid layout in {max_tries} tries for seed {seed}; lower obstacles or min_goal_distance")


def blocked_from_mask(mask: np.ndarray, spec: WorldSpec, block_fraction: float = 0.0) -> np.ndarray:
    """[G, G]: cells whose share of obstacle pixels exceeds ``block_fraction`` (0: any pixel).
    Pixels in the black border (``size`` not a multiple of ``grid``) lie on no cell and block nothing."""
    o, c, g = spec.offset, spec.cell, spec.grid
    cells = mask[o:o + g * c, o:o + g * c].reshape(g, c, g, c).mean(axis=(1, 3))
    return cells > block_fraction


def layout_from_masks(obstacle_mask: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
                      spec: WorldSpec, block_fraction: float = 0.0, source: str = "dream",
                      meta: dict | None = None) -> Layout:
    """A layout from a red pixel mask of any shape and the agent/goal cells (dream layouts)."""
    mask = np.asarray(obstacle_mask, dtype=bool)
    if mask.shape != (spec.size, spec.size):
        raise ValueError(f"obstacle mask is {mask.shape}, the world is {spec.size}x{spec.size}")
    return Layout(blocked=blocked_from_mask(mask, spec, block_fraction), goal=tuple(goal), start=tuple(start),
                  obstacle_mask=mask, source=source, meta=dict(meta or {}))


def background_hwc(layout: Layout, spec: WorldSpec) -> np.ndarray:
    """[H, W, 3] uint8 RGB: black, red obstacle pixels, the green goal marker (no agent)."""
    return np.ascontiguousarray(background_chw(layout, spec).transpose(1, 2, 0))


def background_chw(layout: Layout, spec: WorldSpec) -> np.ndarray:
    """[3, H, W] uint8: the same as :func:`background_hwc`, built channel-wise (it runs at every reset)."""
    img = np.zeros((3, spec.size, spec.size), dtype=np.uint8)
    m = layout.obstacle_mask
    for ch, v in enumerate(OBSTACLE_RGB):
        if v:
            img[ch] = m * np.uint8(v)
    y0, x0, y1, x1 = spec.cell_box(*layout.goal, spec.inset)
    img[:, y0:y1 + 1, x0:x1 + 1] = np.array(GOAL_RGB, dtype=np.uint8)[:, None, None]
    return img


def frame_chw(layout: Layout, spec: WorldSpec, agent: tuple[int, int] | None = None) -> np.ndarray:
    """[3, H, W] uint8 observation: the background with the blue agent marker at ``agent``
    (default: the start cell). Drawn over the goal and obstacles (the agent is on top)."""
    img = background_chw(layout, spec)
    y0, x0, y1, x1 = spec.cell_box(*(layout.start if agent is None else agent), spec.inset)
    img[:, y0:y1 + 1, x0:x1 + 1] = np.array(AGENT_RGB, dtype=np.uint8)[:, None, None]
    return img


__all__ = ["AGENT_RGB", "GOAL_RGB", "OBSTACLE_RGB", "Layout", "WorldSpec", "background_chw", "background_hwc",
           "blocked_from_mask", "cells_mask", "connected", "frame_chw", "goal_distances", "generate_layout", "layout_from_masks", "rects_mask", "shortest_path"]
