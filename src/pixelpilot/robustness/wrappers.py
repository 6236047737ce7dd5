"""Gymnasium wrappers that attack an agent's sensors or actuators, for any pixelpilot env.

Observation attacks (``<What>Observation``) check the observation space in ``__init__`` (uint8 Box
images, float Box vectors, or a Dict of them), attack one key of a Dict (``sensor=``) or the whole
state, and always return observations inside ``observation_space``. Each sets
``info["attack_active"]`` (this step's reading was attacked) so that detectors and reports can be
scored against the truth. Randomness (schedules, noise, patch positions) comes from a generator
seeded from the env's ``reset(seed=...)`` and the spec, so a fixed seed replays the same attack.

Paper 004 section II.B: DoS cuts the sensor stream "for the entire evaluation duration" (100 %) or
"with 50 % disruption intervals", on the full state or on one sensor (LiDAR or semantic camera);
replay first records genuine readings, then feeds them in place of the real ones, on one sensor or
the full state. The paper does not say what the network receives when data is missing ("empty
state inputs"): ``fill=zeros`` (our default), ``hold`` (last genuine frame) or ``nodata`` (a constant
"no signal" reading) are all offered.
"""

from __future__ import annotations

import zlib
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core import batch as B
from pixelpilot.robustness import perturb as P
from pixelpilot.robustness.schedule import Schedule
from pixelpilot.robustness.spec import IMAGE_ONLY_KINDS, AttackSpec, parse_attack
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.robustness.adversarial import make_attacker


# --------------------------------------------------------------------------- spaces
def _valid_leaf(space: gym.Space, image_only: bool) -> str | None:
    """None if ``space`` can be attacked, else what is wrong with it."""
    if not isinstance(space, gym.spaces.Box):
        return f"{type(space).__name__} (attacks take Box images or vectors)"
    if space.dtype == np.uint8 and len(space.shape) in (3, 4):
        return None
    if image_only:
        return f"Box{space.shape} {space.dtype} (this attack needs a uint8 image, CHW)"
    if np.issubdtype(space.dtype, np.floating):
        return None
    return f"Box{space.shape} {space.dtype} (attacks take uint8 CHW images or float vectors)"


def attacked_keys(space: gym.Space, spec: AttackSpec) -> list[str | None]:
    """The keys an attack touches: [None] for a plain Box, [sensor] or every key of a Dict.
    Raises PixelpilotError naming the key and the fix if the space cannot be attacked."""
    image_only = spec.kind in IMAGE_ONLY_KINDS
    sensor = spec.sensor
    if isinstance(space, gym.spaces.Dict):
        keys = list(space.spaces)
        if sensor is not None and sensor not in keys:
            raise PixelpilotError(
                f"attack {spec.text!r}: sensor {sensor!r} is not in the observation; "
                f"use one of: {', '.join(keys)}"
            )
        chosen = [sensor] if sensor is not None else keys
        for k in chosen:
            bad = _valid_leaf(space.spaces[k], image_only)
            if bad:
                raise PixelpilotError(f"attack {spec.text!r}: sensor {k!r} is {bad}; pick another sensor=")
        return chosen
    if sensor is not None:
        raise PixelpilotError(
            f"attack {spec.text!r}: sensor={sensor} needs a dict observation, the env "
            f"gives one {type(space).__name__}; drop sensor="
        )
    bad = _valid_leaf(space, image_only)
    if bad:
        raise PixelpilotError(f"attack {spec.text!r}: the observation is {bad}")
    return [None]


def _leaf(space: gym.Space, key: str | None) -> gym.spaces.Box:
    return space if key is None else space.spaces[key]


def _get(obs: Any, key: str | None) -> np.ndarray:
    return obs if key is None else obs[key]


def _bounds(space: gym.spaces.Box):
    """(low, high) as scalars when uniform over the space (images: 0, 255): numpy clips faster."""
    low, high = space.low, space.high
    lo = low.flat[0] if np.all(low == low.flat[0]) else low
    hi = high.flat[0] if np.all(high == high.flat[0]) else high
    return lo, hi


def _salt(text: str) -> int:
    return zlib.crc32(text.encode())


# --------------------------------------------------------------------------- observation attacks
class ObservationAttack(gym.ObservationWrapper):
    """Base: schedule, seeding, per-key dispatch and clipping. Subclasses implement
    ``attack_key(key, x, active) -> x'``, which sees every reading (attacked or not, so that replay
    can record and DoS-hold can remember the last genuine frame)."""

    uses_schedule = True

    def __init__(self, env: gym.Env, spec: AttackSpec | str):
        super().__init__(env)
        self.attack = parse_attack(spec)
        self.keys = attacked_keys(env.observation_space, self.attack)
        self.schedule = Schedule.from_params(self.attack.params) if self.uses_schedule else None
        self.rng = np.random.default_rng()
        self.t = -1
        self.active = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.begin(seed)
        return self._attack(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._attack(obs, info)
        return obs, reward, terminated, truncated, info

    def begin(self, seed: int | None) -> None:
        """Start an episode. Seeded from the env's reset seed and the spec, so the same episode seed
        gives the same attack; without a seed the generator continues (as gymnasium envs do)."""
        if seed is not None:
            self.rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, _salt(self.attack.text)])
        if self.schedule is not None:
            self.schedule.reset(self.rng)
        self.t = -1
        self.on_reset()

    def attack_reading(self, obs):
        """The next reading of the episode, attacked or not (sets ``self.active``)."""
        self.t += 1
        self.active = self.is_active()
        return self.observation(obs)

    def _attack(self, obs, info):
        obs = self.attack_reading(obs)
        # in place, as gymnasium's own wrappers add their info keys
        info["attack_active"] = bool(self.active or info.get("attack_active", False))
        return obs, info

    def is_active(self) -> bool:
        return self.schedule.next()

    def observation(self, obs):
        # perturb.py's functions return readings inside [low, high] with the input's dtype, and an
        # unattacked reading is the env's own, so nothing needs clipping here (the tests check it)
        if not isinstance(obs, dict):
            return self.attack_key(None, obs, self.active)
        out = dict(obs)
        for k in self.keys:
            out[k] = self.attack_key(k, obs[k], self.active)
        return out

    def on_reset(self) -> None:
        """Per-episode state (patch positions, recordings)."""

    def attack_key(self, key: str | None, x: np.ndarray, active: bool) -> np.ndarray:
        raise NotImplementedError


class DoSObservation(ObservationAttack):
    """Denial of service: while the schedule is on, the reading is lost and replaced by ``fill``."""

    def __init__(self, env: gym.Env, spec: AttackSpec | str):
        super().__init__(env, spec)
        self.fills = {}
        for k in self.keys:  # the constant fills, computed once
            space = _leaf(self.observation_space, k)
            zero = np.zeros(space.shape, space.dtype)
            self.fills[k] = P.dos_fill(
                zero,
                "nodata" if self.attack["fill"] == "nodata" else "zeros",
                None,
                space.low,
                space.high,
                self.attack["value"],
            )

    def on_reset(self):
        self.held: dict[Any, np.ndarray] = {}

    def attack_key(self, key, x, active):
        if not active:
            if self.attack["fill"] == "hold":
                self.held[key] = x.copy()  # an env may reuse its buffer
            return x
        if self.attack["fill"] == "hold" and key in self.held:
            return self.held[key].copy()
        return self.fills[key].copy()


class ReplayObservation(ObservationAttack):
    """Replay: the first ``record`` readings are recorded (and passed on untouched); from step
    ``start`` (default: right after the recording) the recording is played back in a loop instead
    of the genuine readings, on one sensor or the full state (paper 004 section II.B.2)."""

    uses_schedule = False

    def on_reset(self):
        self.recording: dict[Any, list[np.ndarray]] = {k: [] for k in self.keys}

    @property
    def start(self) -> int:
        return self.attack["record"] if self.attack["start"] is None else self.attack["start"]

    def is_active(self) -> bool:
        return self.t >= self.start and len(self.recording[self.keys[0]]) > 0

    def attack_key(self, key, x, active):
        rec = self.recording[key]
        if self.t < self.attack["record"]:
            rec.append(x.copy())
        if not active:
            return x
        return rec[(self.t - self.start) % len(rec)].copy()


class _BoundedAttack(ObservationAttack):
    """An observation attack that needs each attacked key's (low, high) bounds."""

    def __init__(self, env: gym.Env, spec: AttackSpec | str):
        super().__init__(env, spec)
        self.bounds = {k: _bounds(_leaf(self.observation_space, k)) for k in self.keys}


class NoiseObservation(_BoundedAttack):
    """False data: Gaussian noise of ``std`` (in the reading's units) on attacked readings."""

    def attack_key(self, key, x, active):
        if not active:
            return x
        return P.add_noise(x, self.attack["std"], self.rng, *self.bounds[key])


class OcclusionObservation(ObservationAttack):
    """False data: a ``size`` x ``size`` patch of constant ``value`` at a position drawn per episode."""

    def on_reset(self):
        self.corners, self.patches = {}, {}
        for k in self.keys:
            space = _leaf(self.observation_space, k)
            self.corners[k] = P.patch_corner(space.shape, self.attack["size"], self.rng)
            self.patches[k] = P.occlusion_patch(
                space.shape, self.corners[k], self.attack["value"], space.low, space.high, space.dtype
            )

    def attack_key(self, key, x, active):
        if not active:
            return x
        return P.occlude(x, self.corners[key], self.patches[key])


class FreezeObservation(ObservationAttack):
    """False data: a ``size`` x ``size`` region (position drawn per episode) stops changing: it shows
    what it showed when the current attack began, while the rest of the image stays live."""

    def on_reset(self):
        self.corners = {
            k: P.patch_corner(_leaf(self.observation_space, k).shape, self.attack["size"], self.rng)
            for k in self.keys
        }
        self.frozen: dict[Any, np.ndarray | None] = {k: None for k in self.keys}

    def attack_key(self, key, x, active):
        if not active:
            self.frozen[key] = None
            return x
        if self.frozen[key] is None:
            self.frozen[key] = P.crop(x, self.corners[key])
        return P.freeze_region(x, self.frozen[key], self.corners[key])


class PixelObservation(_BoundedAttack):
    """False data: ``count`` random pixels set to random saturated colours on each attacked reading."""

    def attack_key(self, key, x, active):
        if not active:
            return x
        return P.change_pixels(x, self.attack["count"], self.rng, *self.bounds[key])


class AdversarialObservation(ObservationAttack):
    """FGSM / PGD / transfer on attacked readings, through an ``Attacker`` (see adversarial.py).

    ``defer=True`` passes readings through and only reports ``info["attack_active"]``: a lockstep
    runner then perturbs the readings of all its envs in one batched gradient pass (same result,
    one backward pass per PGD step for the whole batch instead of one per env)."""

    def __init__(self, env: gym.Env, spec: AttackSpec | str, attacker, defer: bool = False):
        super().__init__(env, spec)
        self.attacker, self.defer = attacker, defer

    def observation(self, obs):
        if not self.active or self.defer:
            return obs
        return B.row(self.attacker(B.expand(obs)), 0)


# --------------------------------------------------------------------------- action attacks
def _check_discrete(env: gym.Env, spec: AttackSpec) -> int:
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise PixelpilotError(
            f"attack {spec.text!r}: needs a Discrete action space, the env has {env.action_space}"
        )
    n = int(env.action_space.n)
    a = spec.params.get("action")
    if a is not None and not 0 <= a < n:
        raise PixelpilotError(
            f"attack {spec.text!r}: action={a} is not one of the env's {n} actions; pick 0..{n - 1}"
        )
    return n


class _ActionAttack(gym.Wrapper):
    def __init__(self, env: gym.Env, spec: AttackSpec | str):
        super().__init__(env)
        self.attack = parse_attack(spec)
        _check_discrete(env, self.attack)
        self.rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.begin(seed)
        info.setdefault("attack_active", False)
        return obs, info

    def begin(self, seed: int | None) -> None:
        """Start an episode (seeded as the observation attacks are)."""
        if seed is not None:
            self.rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, _salt(self.attack.text)])
        self.on_reset()

    def on_reset(self) -> None:
        pass

    def step(self, action):
        applied, hit = self.transmit(int(action))
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["attack_active"] = bool(hit or info.get("attack_active", False))
        info["applied_action"] = applied
        return obs, reward, terminated, truncated, info


class ActionDrop(_ActionAttack):
    """Each command is lost with probability ``p``; the actuator then keeps the last applied action
    (or applies ``action=K`` when given; before any command arrived, ``action`` or 0)."""

    def on_reset(self):
        self.last: int | None = None

    def transmit(self, action: int) -> tuple[int, bool]:
        if self.rng.random() < self.attack["p"]:
            fixed = self.attack["action"]
            applied = fixed if fixed is not None else (self.last if self.last is not None else 0)
            self.last = applied
            return applied, True
        self.last = action
        return action, False


class ActionDelay(_ActionAttack):
    """Commands arrive ``steps`` env steps late; until the first one arrives the actuator applies
    ``action`` (default 0)."""

    def on_reset(self):
        self.queue: deque[int] = deque()

    def transmit(self, action: int) -> tuple[int, bool]:
        self.queue.append(action)
        if len(self.queue) > self.attack["steps"]:
            applied = self.queue.popleft()
        else:
            applied = self.attack["action"]
        return applied, applied != action


# --------------------------------------------------------------------------- factory
WRAPPERS: dict[str, type] = {
    "dos": DoSObservation,
    "replay": ReplayObservation,
    "noise": NoiseObservation,
    "occlude": OcclusionObservation,
    "freeze": FreezeObservation,
    "pixel": PixelObservation,
    "action_drop": ActionDrop,
    "action_delay": ActionDelay,
}


def make_attacked_env(
    env: gym.Env, spec: AttackSpec | str, policy=None, defer: bool = False, attacker=None
) -> gym.Env:
    """``env`` under the attack ``spec``. Adversarial attacks need ``policy`` (a
    pixelpilot.evaluation.evaluate.Policy; white-box) or a prebuilt ``attacker`` (shared across envs)."""
    spec = parse_attack(spec)
    if spec.adversarial:
        if attacker is None:
            attacked_keys(env.observation_space, spec)  # fail on the space before loading anything
            attacker = make_attacker(spec, policy, env.observation_space)
        return AdversarialObservation(env, spec, attacker, defer=defer)
    return WRAPPERS[spec.kind](env, spec)


__all__ = [
    "ActionDelay",
    "ActionDrop",
    "AdversarialObservation",
    "DoSObservation",
    "FreezeObservation",
    "NoiseObservation",
    "ObservationAttack",
    "OcclusionObservation",
    "PixelObservation",
    "ReplayObservation",
    "attacked_keys",
    "make_attacked_env",
]
