"""``pixelpilot/Illumination-v0``: adjust two luminaires until the camera image is in the quality zone.

Paper 000 section III.B.2. The state is the image captured at the current lamp setting (one of the
setting's captures, drawn at random each step); the 400 settings are sorted by combined level and an
action moves a fixed ``step_size`` along them:

    action 0 = decrease, 1 = no action, 2 = increase

The reward is paper eq. 5 (1 if the new image's quality q >= 0, else 0), minus an optional
``action_cost`` for each increase/decrease (not in the paper, default 0: with a 0/1 reward the agent is
indifferent between staying and stepping inside the zone, and steps at the zone's edge leave it).
``reward_margin`` > 0 rewards only q >= margin (a stricter zone for training, so the agent aims for the
zone's interior, where every capture is in the zone); ``info["in_zone"]`` is always q >= 0. Episodes are truncated after
``episode_length`` (paper: 500); with ``terminate_on_invalid`` an action that would leave the range
ends the episode (the paper's "inapplicable transition"), otherwise it is clipped. Every
``abrupt_interval`` steps the setting jumps to a very high or very low level (the top or bottom
``abrupt_band`` share of settings), simulating an abrupt change of the ambient light (section IV).

All of an episode's randomness (vehicle, start, capture per step, abrupt jumps) is drawn at reset, so
stepping is an index lookup into one preloaded uint8 array. :class:`IlluminationVectorEnv` does the
same for n envs at once, with gymnasium's NEXT_STEP autoreset; with the same seeds its frames equal
those of ``SyncVectorEnv([IlluminationEnv, ...])``.
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from pixelpilot.core.actions import discrete_action, discrete_actions
from pixelpilot.core.actuators import ACTUATOR_KEY
from pixelpilot.core.kwargs import check_ints, from_kwargs, invalid
from pixelpilot.core.seeding import rngs_for
from pixelpilot.core.metrics import METRICS_KEY, InfoMetric
from pixelpilot.worlds.illumination.actuator import lamp_ladder
from pixelpilot.worlds.illumination.dataset import VehicleImages, load_vehicles, split_captures
from pixelpilot.worlds.illumination.quality import QualityConfig, calibrate_c, image_stats, quality_terms
from pixelpilot.core.errors import PixelpilotError

DECREASE, NO_ACTION, INCREASE = 0, 1, 2
# What generic code reads from this world's infos: the share of in-zone images (pixelpilot.core.metrics).
METRICS = (InfoMetric("in_zone", "in_zone_fraction", "mean"),)
ACTION_NAMES = ("decrease", "no action", "increase")
DEFAULT_TRAIN_VEHICLES = ("white_sedan", "red_hatchback", "black_suv")


def default_cache_dir() -> Path:
    return Path(os.environ.get("PIXELPILOT_CACHE", "~/.cache/pixelpilot")).expanduser() / "illumination"


@dataclass
class EnvData:
    """Everything an env steps through, shared read-only between env instances."""

    vehicles: list[str]
    images: np.ndarray       # (V, S, C, 3, H, W) uint8
    flat_images: np.ndarray  # (V*S*C, 3, H, W) view of images
    lamps: np.ndarray        # (V, S, 2) DALI levels
    level: np.ndarray        # (V, S) combined level
    terms: dict[str, np.ndarray]  # quality terms, each (V, S, C)
    c: float

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.images.shape[:3]

    @property
    def in_zone(self) -> np.ndarray:
        return self.terms["q"] >= 0


def build_data(vehicle_images: Sequence[VehicleImages], quality: QualityConfig,
               c: float | None = None) -> EnvData:
    if not vehicle_images:
        raise PixelpilotError("no vehicles to build the illumination env from; list at least one")
    shapes = {v.images.shape for v in vehicle_images}
    if len(shapes) != 1:
        raise PixelpilotError(f"vehicles differ in grid or image size ({sorted(shapes)}); use one grid and size")
    images = np.stack([v.images for v in vehicle_images])
    level = np.stack([v.level for v in vehicle_images])
    E, L, _ = image_stats(images, quality.threshold)
    lvl = np.broadcast_to(level[:, :, None], E.shape)
    if c is None:
        c = quality.c
    if c is None:  # calibrate on these vehicles (the task passes the training vehicles' c instead)
        c = calibrate_c_per_vehicle(E, L, lvl, quality)
    terms = quality_terms(E, L, lvl, quality, c=c)
    images.setflags(write=False)
    return EnvData([v.vehicle for v in vehicle_images], images, images.reshape(-1, *images.shape[3:]),
                   np.stack([v.lamps for v in vehicle_images]), level, terms, float(c))


def calibrate_c_per_vehicle(E: np.ndarray, L: np.ndarray, level: np.ndarray, quality: QualityConfig) -> float:
    """c such that every given vehicle has at least ``zone_fraction`` of its images in the zone.

    One c for all vehicles, as the paper's metric is absolute; taking the least favoured vehicle (a
    black car saturates least) keeps every training vehicle's zone non-empty.
    """
    return float(max(calibrate_c(E[i], L[i], level[i], quality) for i in range(E.shape[0])))


@functools.lru_cache(maxsize=16)
def _data_cached(spec_json: str) -> EnvData:
    spec = json.loads(spec_json)
    quality = QualityConfig(**spec["quality"])
    manifests = spec["manifests"]
    if manifests is None:
        # deferred: the studio imports mujoco and an OpenGL backend, which stepping the env never needs
        from pixelpilot.worlds.illumination.studio import StudioConfig, render_dataset

        manifests, _ = render_dataset(spec["vehicles"] or DEFAULT_TRAIN_VEHICLES, StudioConfig(),
                                      default_cache_dir(), quiet=True)
    size = (spec["resolution"], spec["resolution"]) if spec["resolution"] else None
    vis = load_vehicles(manifests, spec["vehicles"], size=size, combined=quality.combined_level)
    if spec["split"] != "all":
        vis = [split_captures(v, spec["test_fraction"], spec["split_seed"])[spec["split"] == "test"] for v in vis]
    return build_data(vis, quality, spec["c"])


def resolve_data(manifests: Sequence[str] | None, vehicles: Sequence[str] | None, split: str,
                 split_seed: int, test_fraction: float, resolution: int | None,
                 quality: dict | QualityConfig | None, vehicle_data: Sequence[VehicleImages] | None) -> EnvData:
    if split not in ("all", "train", "test"):
        raise PixelpilotError(f"split={split!r}; use 'all', 'train' or 'test'")
    if vehicles and len(set(vehicles)) != len(vehicles):
        raise PixelpilotError(f"vehicles={list(vehicles)!r} names a vehicle twice; list each vehicle once")
    if isinstance(quality, QualityConfig):
        qcfg = quality
    else:
        try:
            qcfg = QualityConfig(**(quality or {}))
        except Exception as exc:
            raise PixelpilotError(f"illumination env quality settings: {str(exc).splitlines()[0]}; "
                                  f"valid keys: {', '.join(QualityConfig.model_fields)}") from None
    if vehicle_data is not None:
        vis = list(vehicle_data)
        if split != "all":
            vis = [split_captures(v, test_fraction, split_seed)[split == "test"] for v in vis]
        return build_data(vis, qcfg)
    spec = {"manifests": [str(m) for m in manifests] if manifests else None,
            "vehicles": list(vehicles) if vehicles else None, "split": split, "split_seed": split_seed,
            "test_fraction": test_fraction, "resolution": resolution,
            "quality": qcfg.model_dump(), "c": qcfg.c}
    return _data_cached(json.dumps(spec, sort_keys=True))


ENV_NAME = "Illumination-v0"


@dataclass(frozen=True)
class IlluminationConfig:
    """The env's keyword arguments (``gym.make("pixelpilot/Illumination-v0", **kwargs)``), shared by the
    single env and its native batch, validated once (:meth:`from_kwargs`).

    Data: ``manifests`` (paths of manifest.csv, rendered or captured) or ``vehicle_data`` (arrays);
    without either, the default studio vehicles are rendered into the cache. ``vehicles`` picks some,
    ``split`` selects the paper's 2:1 train/test split of each vehicle's captures. ``quality`` holds
    :class:`QualityConfig` settings; pass ``c`` there to use a constant calibrated elsewhere.
    """

    manifests: tuple | None = None    # paths of manifest.csv files (rendered or captured on a rig)
    vehicles: tuple | None = None     # the vehicles to use (None: every one in the data)
    split: str = "all"                # all, train or test (the 2:1 split of each vehicle's captures)
    split_seed: int = 0               # seed of that split
    test_fraction: float = 1 / 3      # paper section IV: 2:1 train/test
    resolution: int | None = None     # square images of this side (None: as rendered or captured)
    quality: dict | None = None       # QualityConfig settings (eq. 1-5)
    step_size: int = 20               # settings an action moves along the 400 sorted by level
    episode_length: int = 500         # paper section III.B.3: 500 steps
    abrupt_interval: int = 0          # steps between abrupt changes (0: none; paper section IV)
    abrupt_band: float = 0.05         # an abrupt change jumps into the top or bottom 5 % of settings
    terminate_on_invalid: bool = False  # an action that would leave the range ends the episode (paper's
                                        # "inapplicable transition"); otherwise it is clipped
    action_cost: float = 0.0          # not in the paper: a cost per increase/decrease
    reward_margin: float = 0.0        # not in the paper: reward only q >= margin (a stricter zone to train on)
    vehicle_data: tuple | None = None  # VehicleImages to use instead of manifests

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> IlluminationConfig:
        return from_kwargs(cls, ENV_NAME, kwargs, tuples=("manifests", "vehicles", "vehicle_data"))

    def validate(self) -> None:
        def bad(name: str, fix: str) -> PixelpilotError:
            return invalid(ENV_NAME, self, name, fix)

        check_ints(ENV_NAME, self, {"step_size": 1, "episode_length": 1, "abrupt_interval": 0})
        if self.split not in ("all", "train", "test"):
            raise bad("split", "pass 'all', 'train' or 'test'")
        if not 0.0 < self.abrupt_band <= 0.5:
            raise bad("abrupt_band", "pass a share of the settings in (0, 0.5]")
        if not 0.0 <= self.action_cost < 1.0:
            raise bad("action_cost", "pass a number in [0, 1)")
        if not isinstance(self.terminate_on_invalid, bool):
            raise bad("terminate_on_invalid", "pass true or false")


class _Episodes:
    """Draws an episode's randomness from a generator, in one fixed order (single and vector env)."""

    def __init__(self, n_vehicles: int, n_settings: int, n_captures: int, max_steps: int,
                 abrupt_interval: int, abrupt_band: float):
        self.V, self.S, self.C, self.T = n_vehicles, n_settings, n_captures, max_steps
        self.interval = abrupt_interval
        self.n_jumps = max_steps // abrupt_interval if abrupt_interval > 0 else 0
        self.band = max(1, int(round(abrupt_band * n_settings)))

    def draw(self, rng: np.random.Generator) -> tuple[int, int, np.ndarray, np.ndarray]:
        vehicle = int(rng.integers(self.V))
        start = int(rng.integers(self.S))
        captures = rng.integers(self.C, size=self.T + 1)
        high = rng.random(self.n_jumps) < 0.5
        offset = rng.integers(self.band, size=self.n_jumps)
        jumps = np.where(high, self.S - 1 - offset, offset)
        return vehicle, start, captures, jumps


class IlluminationEnv(gym.Env):
    """One camera, two lamps, one vehicle per episode. See the module docstring for the dynamics and
    :class:`IlluminationConfig` for the keyword arguments."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2, METRICS_KEY: METRICS, ACTUATOR_KEY: lamp_ladder}

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        self.cfg = c = IlluminationConfig.from_kwargs(kwargs)
        self.data = resolve_data(c.manifests, c.vehicles, c.split, c.split_seed, c.test_fraction, c.resolution,
                                 c.quality, c.vehicle_data)
        V, S, C = self.data.shape
        if not c.step_size < S:
            raise invalid(ENV_NAME, c, "step_size", f"pass an integer from 1 to {S - 1} (the settings count - 1)")
        # episode_length, not max_episode_steps: gymnasium.make() takes that name for its own TimeLimit
        # wrapper and never passes it on, so the env and its native batch would disagree on episode length
        self.step_size, self.episode_length = int(c.step_size), int(c.episode_length)
        self.abrupt_interval, self.terminate_on_invalid = int(c.abrupt_interval), bool(c.terminate_on_invalid)
        self.action_cost = float(c.action_cost)
        self.reward_margin = float(c.reward_margin)
        self.render_mode = render_mode
        self._episodes = _Episodes(V, S, C, self.episode_length, self.abrupt_interval, c.abrupt_band)
        self.observation_space = gym.spaces.Box(0, 255, self.data.images.shape[3:], np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self._vehicle = self._index = self._t = 0
        self._captures = np.zeros(self.episode_length + 1, np.int64)
        self._jumps = np.zeros(0, np.int64)

    # ---------------------------------------------------------------------------------------
    def _observe(self, abrupt: bool, invalid: bool) -> tuple[np.ndarray, dict]:
        # min(): stepping on after truncation without a reset reuses the last draw instead of failing
        v, s, k = self._vehicle, self._index, int(self._captures[min(self._t, self.episode_length)])
        obs = self.data.images[v, s, k].copy()
        t = self.data.terms
        info = {
            "vehicle": v, "level_index": s, "capture": k, "step": self._t,
            "lamp1": int(self.data.lamps[v, s, 0]), "lamp2": int(self.data.lamps[v, s, 1]),
            "combined_level": float(self.data.level[v, s]),
            "q": float(t["q"][v, s, k]), "in_zone": bool(t["q"][v, s, k] >= 0),
            "abrupt_change": abrupt, "invalid_action": invalid,
            # reward terms, paper eq. 1-4
            "entropy": float(t["entropy"][v, s, k]), "luminance": float(t["luminance"][v, s, k]),
            "weight": float(t["weight"][v, s, k]), "luminance_weighted": float(t["luminance_weighted"][v, s, k]),
        }
        return obs, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._vehicle, self._index, self._captures, self._jumps = self._episodes.draw(self.np_random)
        self._t = 0
        return self._observe(False, False)

    def step(self, action):
        a = discrete_action("Illumination-v0", action, len(ACTION_NAMES))
        S = self.data.shape[1]
        self._t += 1
        new = self._index + (a - 1) * self.step_size
        invalid = new < 0 or new > S - 1
        self._index = min(max(new, 0), S - 1)
        abrupt = (self.abrupt_interval > 0 and self._t % self.abrupt_interval == 0
                  and self._t // self.abrupt_interval <= len(self._jumps))
        if abrupt:
            self._index = int(self._jumps[self._t // self.abrupt_interval - 1])
        obs, info = self._observe(abrupt, invalid)
        cost = self.action_cost if a != NO_ACTION else 0.0
        info["reward_quality"] = 1.0 if info["q"] >= self.reward_margin else 0.0
        info["reward_action_cost"] = -cost
        reward = info["reward_quality"] - cost
        terminated = bool(invalid and self.terminate_on_invalid)
        truncated = self._t >= self.episode_length
        return obs, reward, terminated, truncated, info

    def render(self):
        v, s, k = self._vehicle, self._index, int(self._captures[min(self._t, self.episode_length)])
        return self.data.images[v, s, k].transpose(1, 2, 0).copy()


class IlluminationVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` IlluminationEnvs stepped together with numpy (gymnasium NEXT_STEP autoreset).

    ``copy=False`` returns the same observation buffer each step (faster; the caller must copy it
    before the next step, as a replay buffer does).
    """

    def __init__(self, num_envs: int = 1, copy: bool = True, **kwargs: Any):
        self.single = IlluminationEnv(**kwargs)
        self.num_envs, self.copy = int(num_envs), bool(copy)
        self.data = self.single.data
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP,
                         "render_modes": [], "render_fps": 2, METRICS_KEY: METRICS}
        self.render_mode = None
        self.single_observation_space = self.single.observation_space
        self.single_action_space = self.single.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.step_size, self.abrupt_interval = self.single.step_size, self.single.abrupt_interval
        self.T, self.terminate_on_invalid = self.single.episode_length, self.single.terminate_on_invalid
        self.action_cost, self.reward_margin = self.single.action_cost, self.single.reward_margin
        self._episodes = self.single._episodes
        V, S, C = self.data.shape
        n = self.num_envs
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._vehicle = np.zeros(n, np.int64)
        self._index = np.zeros(n, np.int64)
        self._t = np.zeros(n, np.int64)
        self._captures = np.zeros((n, self.T + 1), np.int64)
        self._jumps = np.zeros((n, self._episodes.n_jumps), np.int64)
        self._needs_reset = np.zeros(n, bool)
        self._obs = np.zeros((n, *self.single_observation_space.shape), np.uint8)
        self._rows = np.arange(n)

    def _reset_env(self, i: int) -> None:
        v, s, caps, jumps = self._episodes.draw(self._rngs[i])
        self._vehicle[i], self._index[i], self._t[i] = v, s, 0
        self._captures[i] = caps
        self._jumps[i] = jumps

    def _gather(self, abrupt: np.ndarray, invalid: np.ndarray) -> tuple[np.ndarray, dict]:
        V, S, C = self.data.shape
        k = self._captures[self._rows, self._t]
        flat = (self._vehicle * S + self._index) * C + k
        np.take(self.data.flat_images, flat, axis=0, out=self._obs)
        terms = {name: arr.reshape(-1)[flat] for name, arr in self.data.terms.items() if name != "reward"}
        lamps = self.data.lamps[self._vehicle, self._index]
        info = {"vehicle": self._vehicle.copy(), "level_index": self._index.copy(), "capture": k,
                "step": self._t.copy(), "lamp1": lamps[:, 0], "lamp2": lamps[:, 1],
                "combined_level": self.data.level[self._vehicle, self._index],
                "q": terms["q"], "in_zone": terms["q"] >= 0,
                "abrupt_change": abrupt, "invalid_action": invalid,
                "entropy": terms["entropy"], "luminance": terms["luminance"], "weight": terms["weight"],
                "luminance_weighted": terms["luminance_weighted"]}
        return (self._obs.copy() if self.copy else self._obs), info

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        self._rngs = rngs_for(seed, self._rngs)  # as SyncVectorEnv seeds its sub-envs
        for i in range(self.num_envs):
            self._reset_env(i)
        self._needs_reset[:] = False
        n = self.num_envs
        return self._gather(np.zeros(n, bool), np.zeros(n, bool))

    def step(self, actions):
        a = discrete_actions("Illumination-v0", actions, len(ACTION_NAMES), self.num_envs)
        S = self.data.shape[1]
        resetting = self._needs_reset.copy()
        for i in np.flatnonzero(resetting):
            self._reset_env(i)
        live = ~resetting
        self._t[live] += 1
        new = self._index + (a - 1) * self.step_size
        invalid = live & ((new < 0) | (new > S - 1))
        self._index = np.where(live, np.clip(new, 0, S - 1), self._index)
        if self.abrupt_interval > 0:
            abrupt = live & (self._t % self.abrupt_interval == 0) & (self._t > 0)
            if abrupt.any():
                rows = np.flatnonzero(abrupt)
                self._index[rows] = self._jumps[rows, self._t[rows] // self.abrupt_interval - 1]
        else:
            abrupt = np.zeros(self.num_envs, bool)
        obs, info = self._gather(abrupt, invalid)
        info["reward_quality"] = np.where(live & (info["q"] >= self.reward_margin), 1.0, 0.0)
        info["reward_action_cost"] = np.where(live & (a != NO_ACTION), -self.action_cost, 0.0)
        reward = info["reward_quality"] + info["reward_action_cost"]
        terminated = invalid & self.terminate_on_invalid
        truncated = live & (self._t >= self.T)
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info
