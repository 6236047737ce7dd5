"""``pixelpilot/Navigation-v0``: paper 001's image world as a gymnasium env.

Observation: uint8 [3, H, W] RGB (default 84x84). Actions: 4 moves (up, down, left, right) or, with
``actions=8``, the diagonals too; each moves the agent one cell. Rewards (paper Table 1):
``move_reward`` (-1) per move, ``collision_reward`` (-300) for entering an obstacle cell (the episode
terminates), ``goal_reward`` (+25) for entering the goal cell (terminates). The terminal step earns
its event reward only (not the move cost as well): an optimal episode of n moves returns
25 - (n - 1), which matches the paper's final +19 for paths of about 7 moves. Moving off the image
is blocked (the agent stays, -1) unless ``wall="collide"``. ``max_steps`` truncates.

``shaping`` > 0 (not in the paper, off by default) adds potential-based shaping for training:
F = gamma * phi(s') - phi(s) with phi = -shaping * (free-path moves to the goal), which leaves the
optimal policy unchanged (Ng et al. 1999) and tells the agent after every move whether it got
closer. ``info["unshaped_reward"]`` then carries the Table 1 reward, which is what pixelpilot logs
as episode returns; evaluation envs should run with ``shaping: 0``.

Layouts come from layout seeds in three disjoint splits (``layout_split``): train (seeds 3k),
val (3k+1: periodic evaluation and the best checkpoint) and test (3k+2: the final report), so the
reported layouts were never seen in training nor used to pick the weights; ``num_layouts`` limits
the pool of distinct layouts per split. ``layouts=`` (a list of :class:`Layout`, e.g. parsed dreams)
replaces the generator: each episode picks one at random. infos carry ``is_success``,
``collision`` and ``layout_seed`` on every step.

``NavigationEnv`` draws with OpenCV and is the reference; ``NavigationVectorEnv`` is the natively
batched numpy version (same frames for the same seeds, tested pixel for pixel), with gymnasium's
next-step autoreset.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from pixelpilot.core.actions import discrete_action
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.kwargs import check_ints, from_kwargs, invalid
from pixelpilot.core.seeding import rngs_for
from pixelpilot.core.metrics import GUIDES_KEY, METRICS_KEY, TASK_REWARD_KEY, InfoMetric
from pixelpilot.core.symmetry import MOVES_KEY
from pixelpilot.worlds.navigation.layout import (AGENT_RGB, GOAL_RGB, OBSTACLE_RGB, Layout, WorldSpec,
                                               background_chw, generate_layout, goal_distances)

MOVES4 = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)
MOVES8 = np.concatenate([MOVES4, np.array([(-1, -1), (-1, 1), (1, -1), (1, 1)], dtype=np.int64)])
ACTION_NAMES = ("up", "down", "left", "right", "up_left", "up_right", "down_left", "down_right")
LAYOUT_SEEDS = 2**30  # seed pool per split when num_layouts is None
ENV_NAME = "Navigation-v0"


def make_spec(size: int, grid: int, obstacles, obstacle_cells, min_goal_distance: int,
              margin: int | None) -> WorldSpec:
    return WorldSpec(size=int(size), grid=int(grid), obstacles=tuple(int(x) for x in obstacles),
                     obstacle_cells=tuple(int(x) for x in obstacle_cells),
                     min_goal_distance=int(min_goal_distance), margin=margin)


SPLITS = {"train": 0, "val": 1, "test": 2}


def layout_seed(rng: np.random.Generator, split: str, num_layouts: int | None) -> int:
    """Draw a layout seed of the split: seeds 3k train, 3k+1 validate (periodic evaluation, best
    checkpoint), 3k+2 test (the final report); "all" draws from every seed."""
    k = int(rng.integers(num_layouts or LAYOUT_SEEDS))
    if split == "all":
        return k
    return 3 * k + SPLITS[split]


@dataclass(frozen=True)
class NavigationConfig:
    """The env's keyword arguments (``gym.make("pixelpilot/Navigation-v0", **kwargs)``), shared by the
    single env, its numpy batch and its torch batch, validated once (:meth:`from_kwargs`)."""

    size: int = 84                    # image side in pixels
    grid: int = 12                    # cells per side
    actions: int = 4                  # 4 moves, or 8 with the diagonals
    obstacles: tuple = (3, 6)         # obstacle count, inclusive range
    obstacle_cells: tuple = (1, 3)    # obstacle width and height in cells, inclusive range
    min_goal_distance: int = 3        # shortest free path from start to goal, in moves
    margin: int | None = None         # agent/goal inset in pixels (None: 1 if cells are >= 5 px, else 0)
    max_steps: int = 100
    move_reward: float = -1.0         # paper Table 1
    collision_reward: float = -300.0  # paper Table 1
    goal_reward: float = 25.0         # paper Table 1
    wall: str = "block"               # block (stay in place) or collide (moving off the image ends it)
    layout_split: str = "train"       # train, val, test or all (layout seeds 3k, 3k+1, 3k+2)
    num_layouts: int | None = None    # distinct layouts per split (None: any seed)
    layouts: tuple | None = None      # Layouts to pick from (e.g. parsed dreams) instead of generated ones
    shaping: float = 0.0              # not in the paper: potential-based shaping (module docstring)
    shaping_gamma: float = 0.99
    shaping_potential: str = "distance"  # distance or value (:meth:`potential`)

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> NavigationConfig:
        return from_kwargs(cls, ENV_NAME, kwargs, tuples=("obstacles", "obstacle_cells", "layouts"))

    def validate(self) -> None:
        def bad(name: str, fix: str) -> PixelpilotError:
            return invalid(ENV_NAME, self, name, fix)

        check_ints(ENV_NAME, self, {"size": 1, "grid": 1, "min_goal_distance": 1, "max_steps": 1})
        if self.actions not in (4, 8):
            raise bad("actions", "pass 4 or 8")
        if self.wall not in ("block", "collide"):
            raise bad("wall", "pass 'block' or 'collide'")
        if self.layout_split not in ("train", "val", "test", "all"):
            raise bad("layout_split", "pass train, val, test or all")
        if self.num_layouts is not None and (isinstance(self.num_layouts, bool) or self.num_layouts < 1):
            raise bad("num_layouts", "pass an integer >= 1 or None")
        if self.shaping < 0:
            raise bad("shaping", "pass a number >= 0 (0: no shaping)")
        if not 0.0 <= self.shaping_gamma <= 1.0:
            raise bad("shaping_gamma", "pass a number in [0, 1]")
        if self.shaping_potential not in ("distance", "value"):
            raise bad("shaping_potential", "pass 'distance' or 'value'")
        far = 2 * (self.grid - 1)  # corner to corner: no generated layout puts start and goal further apart
        if self.layouts is None and self.min_goal_distance > far:
            raise bad("min_goal_distance", f"pass at most {far}, the farthest two cells of a {self.grid}x{self.grid} "
                                           "grid are apart (no layout could be generated)")
        try:
            spec = self.spec
        except (TypeError, ValueError) as exc:
            raise PixelpilotError(f"{ENV_NAME} arguments: {exc}; fix that argument") from None
        if self.layouts is not None:
            if not self.layouts:
                raise bad("layouts", "pass at least one Layout, or None for generated layouts")
            for lay in self.layouts:
                if lay.blocked.shape != (spec.grid, spec.grid) or lay.obstacle_mask.shape != (spec.size,) * 2:
                    raise bad("layouts", f"a layout is for a different world (blocked {lay.blocked.shape}, mask "
                                         f"{lay.obstacle_mask.shape}); pass layouts of grid {spec.grid} and "
                                         f"size {spec.size}")

    @functools.cached_property
    def spec(self) -> WorldSpec:
        return make_spec(self.size, self.grid, self.obstacles, self.obstacle_cells, self.min_goal_distance,
                         self.margin)

    @property
    def moves(self) -> np.ndarray:
        return MOVES4 if self.actions == 4 else MOVES8

    def distances(self, lay: Layout) -> np.ndarray:
        return goal_distances(lay.blocked, tuple(lay.goal), self.moves)

    def potential(self, d):
        """phi(s) from the free-path distance d to the goal. "distance": -shaping * d. "value":
        shaping * the Table 1 return of walking that path, -(1 - g^(d-1)) / (1 - g) + goal * g^(d-1)
        with g = shaping_gamma (the optimal value where no obstacle is in the way), so that the
        shaped optimal Q is about 0 for the best move in every state and the network only has to
        learn the gaps between moves."""
        d = np.asarray(d, dtype=np.float64)
        if self.shaping_potential == "distance":
            return -self.shaping * d
        g = self.shaping_gamma
        k = np.maximum(d - 1.0, 0.0)
        walk = k if g >= 1.0 else (1.0 - g ** k) / (1.0 - g)
        return self.shaping * (self.move_reward * walk + self.goal_reward * g ** k)

    def shaping_term(self, d_before, d_after, terminated):
        """Potential-based shaping F = gamma * phi(s') - phi(s), phi = 0 at terminal states
        (Ng et al. 1999): it leaves the optimal policy unchanged."""
        phi_after = np.where(terminated, 0.0, self.potential(d_after))
        return self.shaping_gamma * phi_after - self.potential(d_before)

    def next_layout(self, rng: np.random.Generator) -> Layout:
        if self.layouts is not None:
            return self.layouts[int(rng.integers(len(self.layouts)))]
        return generate_layout(layout_seed(rng, self.layout_split, self.num_layouts), self.spec)

    def spaces(self) -> tuple[gym.spaces.Box, gym.spaces.Discrete]:
        s = self.spec.size
        return gym.spaces.Box(0, 255, (3, s, s), np.uint8), gym.spaces.Discrete(len(self.moves))

    def declared_moves(self) -> tuple[tuple[int, int], ...]:
        """metadata[MOVES_KEY]: each action's (rows, columns) step, the same in pixels' directions.
        The grid, its walls, rewards and shaping look the same turned or mirrored (core/symmetry.py)."""
        return tuple((int(dy), int(dx)) for dy, dx in self.moves)


def _rgb_to_bgr(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    return rgb[2], rgb[1], rgb[0]


# What generic code reads from this world's infos (pixelpilot.core.metrics).
METRICS = (
    InfoMetric("is_success", "success_rate", "any", role="success"),
    InfoMetric("collision", "collision_rate", "any", role="failure", higher_is_better=False),
)
# scripted policies a training run may be guided by (the config's guide: section)
GUIDES = {"shortest_path": "pixelpilot.worlds.navigation.baselines:shortest_path_guide"}
DECLARED = {METRICS_KEY: METRICS, TASK_REWARD_KEY: "unshaped_reward", GUIDES_KEY: GUIDES}


class NavigationEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, **DECLARED}

    def __init__(self, render_mode: str | None = None, **kwargs):
        self.s = NavigationConfig.from_kwargs(kwargs)
        self.spec_world = self.s.spec
        self.observation_space, self.action_space = self.s.spaces()
        self.metadata = {**NavigationEnv.metadata, MOVES_KEY: self.s.declared_moves()}
        self.render_mode = render_mode
        self.layout: Layout | None = None
        self.pos = (0, 0)
        self.t = 0
        self._frame: np.ndarray | None = None

    def _draw(self) -> np.ndarray:
        """The frame, drawn with OpenCV (BGR canvas, returned as RGB CHW)."""
        spec, lay = self.s.spec, self.layout
        canvas = np.zeros((spec.size, spec.size, 3), dtype=np.uint8)
        if lay.rects is not None:
            for r0, c0, r1, c1 in lay.rects:
                y0, x0, _, _ = spec.cell_box(r0, c0)
                _, _, y1, x1 = spec.cell_box(r1, c1)
                cv2.rectangle(canvas, (x0, y0), (x1, y1), _rgb_to_bgr(OBSTACLE_RGB), thickness=cv2.FILLED)
        else:  # dream layout: the red mask in whatever shape it has
            canvas[lay.obstacle_mask] = _rgb_to_bgr(OBSTACLE_RGB)
        for cell, rgb in ((lay.goal, GOAL_RGB), (self.pos, AGENT_RGB)):
            y0, x0, y1, x1 = spec.cell_box(*cell, spec.inset)
            cv2.rectangle(canvas, (x0, y0), (x1, y1), _rgb_to_bgr(rgb), thickness=cv2.FILLED)
        rgb = cv2.cvtColor(canvas, cv2.COLOR_BGR2RGB)
        self._frame = rgb
        return np.ascontiguousarray(rgb.transpose(2, 0, 1))

    def _info(self, success=False, collision=False) -> dict:
        return {"is_success": success, "collision": collision, "layout_seed": self.layout.seed,
                "agent": self.pos, "goal": self.layout.goal}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.layout = (options or {}).get("layout") or self.s.next_layout(self.np_random)
        self.pos = tuple(self.layout.start)
        self.t = 0
        self._dist = self.s.distances(self.layout) if self.s.shaping else None
        return self._draw(), self._info()

    def step(self, action):
        if self.layout is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        g = self.s.spec.grid
        dr, dc = self.s.moves[discrete_action("Navigation-v0", action, len(self.s.moves))]
        before = self.pos
        r, c = self.pos[0] + int(dr), self.pos[1] + int(dc)
        self.t += 1
        success = collision = False
        if not (0 <= r < g and 0 <= c < g):
            if self.s.wall == "collide":
                collision = True
            r, c = self.pos  # blocked by the image edge (or crashed into it): stays in place
        self.pos = (r, c)
        if not collision and self.layout.blocked[r, c]:
            collision = True
        if not collision and (r, c) == tuple(self.layout.goal):
            success = True
        base = (self.s.collision_reward if collision else self.s.goal_reward if success else self.s.move_reward)
        terminated = success or collision
        truncated = (not terminated) and self.t >= self.s.max_steps
        info = self._info(success, collision)
        reward = base
        if self._dist is not None:
            reward = base + float(self.s.shaping_term(self._dist[before], self._dist[r, c], terminated))
            info["unshaped_reward"] = base
        return self._draw(), reward, terminated, truncated, info

    def render(self):
        return None if self._frame is None else self._frame.copy()


class NavigationVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` navigation worlds stepped together with numpy, no Python loop per env per step.

    Each env keeps its background (obstacles + goal) from its last reset; a step moves all agents,
    looks up ``blocked``/goal cells, copies the backgrounds and paints each agent marker with one
    fancy-indexed write. Layouts are generated (or picked) only at resets, per env, from the env's
    own generator seeded like gymnasium's SyncVectorEnv (env i gets ``seed + i``), so the frames
    equal those of ``NavigationEnv``.
    """

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, copy: bool = True, **kwargs):
        self.s = NavigationConfig.from_kwargs(kwargs)
        spec = self.s.spec
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = self.s.spaces()
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                         **DECLARED, MOVES_KEY: self.s.declared_moves()}
        self.render_mode = render_mode
        self.copy = copy
        n, g, hw = self.num_envs, spec.grid, spec.size * spec.size
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self._bg = np.zeros((n, 3, spec.size, spec.size), dtype=np.uint8)
        self._blocked = np.zeros((n, g, g), dtype=bool)
        self._goal = np.zeros((n, 2), dtype=np.int64)
        self._seed = np.full(n, -1, dtype=np.int64)
        self._pos = np.zeros((n, 2), dtype=np.int64)
        self._t = np.zeros(n, dtype=np.int64)
        self._needs_reset = np.ones(n, dtype=bool)
        self._dist = np.zeros((n, g, g), dtype=np.int64)
        self._marker = spec.marker_pixels()                      # [G*G, P]
        self._agent_rgb = np.array(AGENT_RGB, dtype=np.uint8)[None, :, None]   # [1, 3, 1]
        self._obs = np.zeros((n, 3, hw), dtype=np.uint8)
        self._moves = self.s.moves
        self._rows3 = np.arange(n)[:, None, None]
        self._chan3 = np.arange(3)[None, :, None]

    def set_layouts(self, layouts) -> None:
        """Pick from these layouts from the next reset on (the dream phases hand in fresh ones)."""
        self.s = replace(self.s, layouts=tuple(layouts))
        self.s.validate()

    def _reset_envs(self, idx: np.ndarray) -> None:
        spec = self.s.spec
        for i in idx:
            lay = self.s.next_layout(self._rngs[i])
            self._bg[i] = background_chw(lay, spec)
            self._blocked[i] = lay.blocked
            self._goal[i] = lay.goal
            self._seed[i] = lay.seed
            self._pos[i] = lay.start
            if self.s.shaping:
                self._dist[i] = self.s.distances(lay)
        self._t[idx] = 0
        self._needs_reset[idx] = False

    def _render(self) -> np.ndarray:
        n, g = self.num_envs, self.s.spec.grid
        if self.copy:  # a fresh array each step (callers may keep it)
            obs = self._bg.reshape(n, 3, -1).copy()
        else:          # one buffer, overwritten by the next step
            obs = self._obs
            np.copyto(obs, self._bg.reshape(n, 3, -1))
        pix = self._marker[self._pos[:, 0] * g + self._pos[:, 1]]  # [N, P]
        obs[self._rows3, self._chan3, pix[:, None, :]] = self._agent_rgb
        return obs.reshape(n, 3, self.s.spec.size, self.s.spec.size)

    def _infos(self, success: np.ndarray, collision: np.ndarray) -> dict:
        return {"is_success": success, "collision": collision, "layout_seed": self._seed.copy(),
                "agent": self._pos.copy(), "goal": self._goal.copy()}

    def reset(self, *, seed=None, options=None):
        self._rngs = rngs_for(seed, self._rngs)  # as SyncVectorEnv seeds its sub-envs
        self._reset_envs(np.arange(self.num_envs))
        z = np.zeros(self.num_envs, dtype=bool)
        return self._render(), self._infos(z, z.copy())

    def step(self, actions):
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        g = self.s.spec.grid
        restart = np.flatnonzero(self._needs_reset)
        live = ~self._needs_reset
        before = self._pos
        new = self._pos + self._moves[a]
        off = ((new < 0) | (new >= g)).any(axis=1)
        collision = off & live if self.s.wall == "collide" else np.zeros(self.num_envs, dtype=bool)
        new = np.where(off[:, None], self._pos, new)
        new = np.where(live[:, None], new, self._pos)
        self._pos = new
        hit = self._blocked[np.arange(self.num_envs), new[:, 0], new[:, 1]]
        collision |= hit & live
        success = (new == self._goal).all(axis=1) & live & ~collision
        self._t += live
        reward = np.where(collision, self.s.collision_reward,
                          np.where(success, self.s.goal_reward, self.s.move_reward))
        reward = np.where(live, reward, 0.0)
        terminated = success | collision
        truncated = live & ~terminated & (self._t >= self.s.max_steps)
        infos = self._infos(success, collision)
        if self.s.shaping:
            rows = np.arange(self.num_envs)
            f = self.s.shaping_term(self._dist[rows, before[:, 0], before[:, 1]],
                                    self._dist[rows, new[:, 0], new[:, 1]], terminated)
            infos["unshaped_reward"] = reward
            reward = reward + np.where(live, f, 0.0)
        if restart.size:
            self._reset_envs(restart)
        self._needs_reset = terminated | truncated
        return self._render(), reward, terminated, truncated, infos

    def render(self):
        return self._render().transpose(0, 2, 3, 1)


__all__ = ["ACTION_NAMES", "MOVES4", "MOVES8", "NavigationConfig", "NavigationEnv", "NavigationVectorEnv", "layout_seed", "make_spec"]
