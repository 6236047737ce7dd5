"""Replay memory that stores each image frame once.

Layout: one ring ("stream") per env of ``L`` slots. Slot ``s`` holds the newest frame of the
observation at time t and, if ``valid[s]``, the transition (action, reward, flags) taken from it; the
next observation is the frame in slot ``s+1``. So a transition costs one frame, not two. When an
episode ends, slot ``s+1`` keeps the true final frame (not the reset frame) and the next episode
starts at ``s+2``: one extra frame per episode.

Stacked observations ((K, C, H, W), e.g. gymnasium's FrameStackObservation) are stored as single
frames: the first stack of an episode writes its K-1 older frames into the slots before it, so the
stack of any slot is just the K contiguous slots ending there, and no frame is duplicated.

n-step returns are computed at sample time by walking forward in the stream: they stop at the
episode end (termination: no bootstrap; truncation: bootstrap from the true final frame) and at the
newest frame (a shorter, still correct, return).

Prioritized replay (Schaul et al. 2016, proportional): priorities p = (|td| + eps)^alpha in a sum
tree over all slots; slots that hold no valid transition have priority 0; new transitions get the
maximum priority seen so far; importance weights (N * P(i))^-beta are divided by the batch maximum.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from pixelpilot.config import AgentConfig, ReplayConfig
from pixelpilot.core import batch as B
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import read_json
from pixelpilot.replay.sum_tree import SumTree


_take = B.take


class Batch(NamedTuple):
    obs: Any               # np.ndarray [B, ...] or dict of them
    actions: np.ndarray    # [B] int64
    rewards: np.ndarray    # [B] float32, the n-step discounted return
    discounts: np.ndarray  # [B] float32, gamma^m, 0 where the episode terminated within the n steps
    next_obs: Any
    weights: np.ndarray    # [B] float32 importance weights (ones without prioritization)
    indices: np.ndarray    # [B] int64 flat slot indices, for update_priorities
    demo: np.ndarray | None = None  # [B] bool: the action came from a guide (a demonstration)

    def slice(self, sl: slice) -> Batch:
        return Batch(_take(self.obs, sl), self.actions[sl], self.rewards[sl], self.discounts[sl],
                     _take(self.next_obs, sl), self.weights[sl], self.indices[sl],
                     None if self.demo is None else self.demo[sl])

    @property
    def nbytes(self) -> int:
        return B.nbytes(self.obs) + B.nbytes(self.next_obs)


def available_memory_bytes() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} TiB"


@dataclass(frozen=True)
class ReplaySettings:
    """What a replay memory holds and how it samples: ``capacity`` transitions over ``num_envs``
    streams of ``frame_stack``-frame observations, ``n_step`` returns discounted by ``gamma``,
    proportional priorities (``prioritized``, ``alpha``, ``priority_eps``) drawn with ``seed``; it
    refuses to take more than ``max_memory_fraction`` of the available memory."""

    capacity: int
    num_envs: int = 1
    frame_stack: int = 1
    n_step: int = 1
    gamma: float = 0.99
    prioritized: bool = False
    alpha: float = 0.6
    priority_eps: float = 1e-6
    seed: int = 0
    max_memory_fraction: float = 0.8

    @classmethod
    def from_config(cls, replay: ReplayConfig, agent: AgentConfig, num_envs: int, seed: int) -> ReplaySettings:
        """A run's replay: the config's ``replay:`` section and the agent's n-step return and priorities."""
        return cls(replay.capacity, num_envs, frame_stack=replay.frame_stack, n_step=agent.n_step, gamma=agent.gamma,
                   prioritized=agent.prioritized, alpha=replay.alpha, priority_eps=replay.priority_eps, seed=seed,
                   max_memory_fraction=replay.max_memory_fraction)


class ReplayBuffer:
    def __init__(self, observation_space: gym.Space, settings: ReplaySettings, verbose: bool = True):
        self.settings = s = settings
        self.num_envs = int(s.num_envs)
        self.k = int(s.frame_stack)
        self.n_step = int(s.n_step)
        self.gamma = float(s.gamma)
        self.prioritized = bool(s.prioritized)
        self.alpha = float(s.alpha)
        self.priority_eps = float(s.priority_eps)
        self.capacity = int(s.capacity)
        # Slots per stream: capacity/num_envs transitions plus room for the pending next frame and the
        # first stack's padding.
        self.L = int(math.ceil(self.capacity / self.num_envs)) + self.k + 1
        self.rng = np.random.default_rng(s.seed)

        self.is_dict = isinstance(observation_space, gym.spaces.Dict)
        spaces = dict(observation_space.spaces) if self.is_dict else {"": observation_space}
        self.frame_shapes: dict[str, tuple[int, ...]] = {}
        self.dtypes: dict[str, np.dtype] = {}
        for key, sp in spaces.items():
            if not isinstance(sp, gym.spaces.Box):
                raise PixelpilotError(f"replay stores Box observations; '{key or 'obs'}' is {sp}")
            shape = tuple(sp.shape)
            if self.k > 1:
                if len(shape) < 1 or shape[0] != self.k:
                    raise PixelpilotError(
                        f"replay.frame_stack={self.k} but observation '{key or 'obs'}' has shape {shape}; "
                        f"stack frames on axis 0 (FrameStackObservation) or set replay.frame_stack=1")
                shape = shape[1:]
            self.frame_shapes[key] = shape
            self.dtypes[key] = np.dtype(sp.dtype)

        slots = self.num_envs * self.L
        frame_bytes = sum(int(np.prod(s)) * self.dtypes[k].itemsize for k, s in self.frame_shapes.items())
        per_slot = frame_bytes + 4 + 4 + 4
        total = slots * per_slot + (2 * SumTree(slots).leaves * 8 if self.prioritized else 0)
        avail = available_memory_bytes()
        self.nbytes = total
        shapes = ", ".join(f"{k or 'obs'} {'x'.join(map(str, s))} {self.dtypes[k].name}"
                           for k, s in self.frame_shapes.items())
        # the frames themselves, one per transition: what a replay that stores each frame once must cost
        self.frame_bytes = self.capacity * frame_bytes
        self.summary = (f"replay: {self.capacity:,} transitions, one frame each ({shapes}) = "
                        f"{_fmt_bytes(total)} ({total / max(self.frame_bytes, 1):.3f}x the frames' own "
                        f"{_fmt_bytes(self.frame_bytes)}) of {_fmt_bytes(avail)} available")
        max_memory_fraction = s.max_memory_fraction
        if total > max_memory_fraction * avail:
            raise PixelpilotError(
                f"replay.capacity={self.capacity:,} needs {_fmt_bytes(total)} but only "
                f"{_fmt_bytes(avail)} is available (limit {max_memory_fraction:.0%}); lower replay.capacity "
                f"to at most {int(self.capacity * max_memory_fraction * avail / total):,} or use smaller images")
        if verbose:
            print(self.summary, flush=True)

        E, L = self.num_envs, self.L
        self.frames = {k: np.zeros((E, L, *s), dtype=self.dtypes[k]) for k, s in self.frame_shapes.items()}
        self.actions = np.zeros((E, L), dtype=np.int32)
        self.rewards = np.zeros((E, L), dtype=np.float32)
        self.terminated = np.zeros((E, L), dtype=bool)
        self.ended = np.zeros((E, L), dtype=bool)
        self.valid = np.zeros((E, L), dtype=bool)
        self.demo = np.zeros((E, L), dtype=bool)         # the action came from a guide
        self.pos = np.zeros(E, dtype=np.int64)           # slot of the current frame of each stream
        self.has_current = np.zeros(E, dtype=bool)       # current frame already written at pos
        self.filled = np.zeros(E, dtype=np.int64)        # slots ever written (capped at L)
        self.num_valid = 0
        self.tree = SumTree(E * L) if self.prioritized else None
        self.max_priority = 1.0

    # ------------------------------------------------------------------ writing
    def __len__(self) -> int:
        return self.num_valid

    def _split(self, obs: Any) -> dict[str, np.ndarray]:
        return obs if self.is_dict else {"": obs}

    def _invalidate(self, envs: np.ndarray, slots: np.ndarray) -> None:
        """Frames are about to be overwritten at ``slots``: every transition whose stack or next frame
        uses them stops being valid (slot-1 uses the frame as its next obs; slots..slots+K-1 stack it)."""
        for d in range(-1, self.k):
            s = (slots + d) % self.L
            was = self.valid[envs, s]
            if was.any():
                self.valid[envs[was], s[was]] = False
                self.num_valid -= int(was.sum())
                if self.tree is not None:
                    self.tree.update(envs[was] * self.L + s[was], 0.0)

    def _write_frames(self, envs: np.ndarray, slots: np.ndarray, frames: dict[str, np.ndarray]) -> None:
        self._invalidate(envs, slots)
        for key, arr in frames.items():
            self.frames[key][envs, slots] = arr
        self.filled[envs] = np.minimum(np.maximum(self.filled[envs], slots + 1), self.L)

    def add(self, obs: Any, actions: np.ndarray, rewards: np.ndarray, next_obs: Any,
            terminated: np.ndarray, truncated: np.ndarray, mask: np.ndarray | None = None,
            demo: np.ndarray | None = None) -> None:
        """Store one vector step. ``next_obs`` must be the true next observation (the final one for
        envs whose episode ended); ``mask`` leaves out envs whose step was not a real transition
        (the reset step of gymnasium's next-step autoreset); ``demo`` flags the envs whose action
        came from a guide."""
        envs = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if envs.size == 0:
            return
        obs_d, next_d = self._split(obs), self._split(next_obs)
        sel = (slice(None),) if mask is None else (envs,)
        L = self.L
        new = ~self.has_current[envs]
        if new.any():
            e_new = envs[new]
            rows = np.flatnonzero(new)
            # First frame(s) of an episode: the K-1 older frames of the initial stack, then the newest.
            for j in range(self.k):
                frames = {}
                for key, arr in obs_d.items():
                    a = np.asarray(arr)[sel][rows]
                    frames[key] = a[:, j] if self.k > 1 else a
                self._write_frames(e_new, self.pos[e_new], frames)
                if j < self.k - 1:
                    self.pos[e_new] = (self.pos[e_new] + 1) % L
            self.has_current[e_new] = True
        p = self.pos[envs]
        self.actions[envs, p] = np.asarray(actions)[sel].reshape(-1)
        self.rewards[envs, p] = np.asarray(rewards, dtype=np.float32)[sel].reshape(-1)
        self.demo[envs, p] = False if demo is None else np.asarray(demo, dtype=bool)[sel].reshape(-1)
        term = np.asarray(terminated, dtype=bool)[sel].reshape(-1)
        end = term | np.asarray(truncated, dtype=bool)[sel].reshape(-1)
        self.terminated[envs, p] = term
        self.ended[envs, p] = end
        nxt = {key: (np.asarray(arr)[sel][:, -1] if self.k > 1 else np.asarray(arr)[sel])
               for key, arr in next_d.items()}
        self._write_frames(envs, (p + 1) % L, nxt)
        self.valid[envs, p] = True
        self.num_valid += envs.size
        if self.tree is not None:
            self.tree.update(envs * L + p, self.max_priority)
        # Advance: past the final frame when the episode ended, else onto the frame just written.
        self.pos[envs] = (p + np.where(end, 2, 1)) % L
        self.has_current[envs] = ~end

    def end_episodes(self) -> None:
        """Close every stream's running episode, as a truncation at its newest frame.

        Call this when the envs are reset outside the normal flow (a resumed run starts new episodes):
        the last stored transition then bootstraps from its true next frame, and no transition or
        n-step return spans the cut.
        """
        envs = np.flatnonzero(self.has_current)
        if envs.size == 0:
            return
        last = (self.pos[envs] - 1) % self.L
        self.ended[envs, last] = True
        self.pos[envs] = (self.pos[envs] + 1) % self.L  # keep the newest frame as the final frame
        self.has_current[envs] = False

    # ------------------------------------------------------------------ sampling
    def _sample_uniform(self, batch_size: int) -> np.ndarray:
        filled = self.filled.astype(np.float64)
        cum = np.cumsum(filled)
        out = np.empty(0, dtype=np.int64)
        for _ in range(1000):
            need = batch_size - out.size
            u = self.rng.random(max(need * 2, 8)) * cum[-1]
            e = np.searchsorted(cum, u, side="right")
            s = (u - (cum[e] - filled[e])).astype(np.int64)
            s = np.minimum(s, self.filled[e] - 1)
            ok = self.valid[e, s]
            out = np.concatenate([out, (e * self.L + s)[ok][:need]])
            if out.size >= batch_size:
                return out
        raise RuntimeError("replay sampling found too few valid transitions")

    def sample(self, batch_size: int, beta: float = 1.0) -> Batch:
        if self.num_valid == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        if self.tree is not None:
            flat = self.tree.sample_stratified(batch_size, self.rng)
            probs = self.tree.get(flat) / self.tree.total
            w = (self.num_valid * probs) ** (-beta)
            weights = (w / w.max()).astype(np.float32)
        else:
            flat = self._sample_uniform(batch_size)
            weights = np.ones(batch_size, dtype=np.float32)
        return self.batch_at(flat, weights)

    def valid_indices(self) -> np.ndarray:
        """Flat indices of every stored transition (in stream order)."""
        return np.flatnonzero(self.valid.ravel())

    def batch_at(self, flat: np.ndarray, weights: np.ndarray | None = None) -> Batch:
        """The transitions at flat slot indices (n-step returns and stacks assembled)."""
        flat = np.asarray(flat, dtype=np.int64)
        e, s = np.divmod(flat, self.L)
        if not self.valid[e, s].all():
            raise IndexError("batch_at: some indices hold no valid transition")
        returns, discounts, m = self._n_step(e, s)
        obs = self._gather(e, s)
        next_obs = self._gather(e, (s + m) % self.L)
        if weights is None:
            weights = np.ones(flat.size, dtype=np.float32)
        return Batch(obs, self.actions[e, s].astype(np.int64), returns, discounts, next_obs, weights, flat,
                     self.demo[e, s])

    def _n_step(self, e: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        B = e.size
        ret = np.zeros(B, dtype=np.float64)
        m = np.zeros(B, dtype=np.int64)
        term = np.zeros(B, dtype=bool)
        active = np.ones(B, dtype=bool)
        for j in range(self.n_step):
            sj = (s + j) % self.L
            if j > 0:
                # Stop at the newest frame: slot sj holds no transition yet.
                active &= self.valid[e, sj]
            ret += np.where(active, (self.gamma ** j) * self.rewards[e, sj], 0.0)
            m += active
            ended = active & self.ended[e, sj]
            term |= ended & self.terminated[e, sj]
            active &= ~ended
        discounts = np.where(term, 0.0, self.gamma ** m)
        return ret.astype(np.float32), discounts.astype(np.float32), m

    def _gather(self, e: np.ndarray, s: np.ndarray) -> Any:
        if self.k > 1:
            window = (s[:, None] + np.arange(-self.k + 1, 1)) % self.L
            out = {key: arr[e[:, None], window] for key, arr in self.frames.items()}
        else:
            out = {key: arr[e, s] for key, arr in self.frames.items()}
        return out if self.is_dict else out[""]

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        if self.tree is None:
            return
        p = (np.abs(np.asarray(td_errors, dtype=np.float64)) + self.priority_eps) ** self.alpha
        e, s = np.divmod(np.asarray(indices), self.L)
        p = np.where(self.valid[e, s], p, 0.0)
        self.tree.update(indices, p)
        self.max_priority = max(self.max_priority, float(p.max(initial=0.0)))

    # ------------------------------------------------------------------ persistence
    def _arrays(self) -> dict[str, np.ndarray]:
        arrays = {f"frames_{i}": a for i, a in enumerate(self.frames.values())}
        arrays.update(actions=self.actions, rewards=self.rewards, terminated=self.terminated,
                      ended=self.ended, valid=self.valid, demo=self.demo, pos=self.pos, has_current=self.has_current,
                      filled=self.filled)
        if self.tree is not None:
            arrays["tree"] = self.tree.tree
        return arrays

    def save(self, folder: Path) -> None:
        """Write raw .npy arrays (no pickle) and a JSON header into ``folder`` (caller makes it atomic)."""
        folder.mkdir(parents=True, exist_ok=True)
        for name, arr in self._arrays().items():
            np.save(folder / f"{name}.npy", arr, allow_pickle=False)
        meta = {"num_valid": self.num_valid, "max_priority": self.max_priority, "L": self.L,
                "num_envs": self.num_envs, "keys": list(self.frames), "rng": self.rng.bit_generator.state}
        (folder / "replay.json").write_text(json.dumps(meta))

    def load(self, folder: Path, n_actions: int | None = None) -> None:
        """Read a saved replay back, checked (an untrusted folder): layout, shapes, dtypes and ranges;
        anything else is one PixelpilotError line naming the file."""
        fix = (f"delete {folder} to resume without it (the replay refills), or resume from an earlier "
               "checkpoint")
        meta = read_json(folder / "replay.json", "saved replay", fix, max_bytes=1 * 2**20)
        if meta.get("L") != self.L or meta.get("num_envs") != self.num_envs or meta.get("keys") != list(self.frames):
            raise PixelpilotError(f"{folder}: saved replay does not match this config's replay layout; {fix}")
        loaded: dict[str, np.ndarray] = {}
        for name, arr in self._arrays().items():
            f = folder / f"{name}.npy"
            if name == "demo" and not f.is_file():     # saved before guide flags existed: none were guided
                loaded[name] = np.zeros_like(arr)
                continue
            try:
                src = np.load(f, allow_pickle=False)
            except (OSError, ValueError, EOFError) as exc:
                why = "is missing" if not f.is_file() else f"is unreadable ({str(exc).splitlines()[0][:80]})"
                raise PixelpilotError(f"{f} {why}; {fix}") from None
            if src.shape != arr.shape or src.dtype != arr.dtype:
                raise PixelpilotError(f"{f} has shape {src.shape} {src.dtype}, expected {arr.shape} {arr.dtype}; {fix}")
            loaded[name] = src
        num_valid, max_priority = meta.get("num_valid"), meta.get("max_priority")
        problems = [
            (not ((loaded["pos"] >= 0) & (loaded["pos"] < self.L)).all(), "pos.npy: slots outside the stream"),
            (not ((loaded["filled"] >= 0) & (loaded["filled"] <= self.L)).all(), "filled.npy: counts outside 0..L"),
            (bool((loaded["actions"] < 0).any())
             or (n_actions is not None and bool((loaded["actions"] >= n_actions).any())),
             "actions.npy: actions outside the action space"),
            (not np.isfinite(loaded["rewards"]).all(), "rewards.npy: NaN or infinite rewards"),
            (type(num_valid) is not int or num_valid != int(loaded["valid"].sum()),
             "replay.json: num_valid does not match valid.npy"),
            (type(max_priority) not in (int, float) or not math.isfinite(max_priority) or max_priority < 0,
             "replay.json: max_priority is not a number >= 0"),
        ]
        if "tree" in loaded:
            problems.append((not (np.isfinite(loaded["tree"]).all() and (loaded["tree"] >= 0).all()),
                             "tree.npy: priorities must be finite and >= 0"))
        for bad, what in problems:
            if bad:
                raise PixelpilotError(f"{folder}/{what}; {fix}")
        try:
            self.rng.bit_generator.state = meta.get("rng")
        except (TypeError, ValueError, KeyError) as exc:
            raise PixelpilotError(f"{folder}/replay.json: 'rng' is not a generator state ({type(exc).__name__}); "
                                  f"{fix}") from None
        for name, arr in self._arrays().items():
            arr[...] = loaded[name]
        self.num_valid = num_valid
        self.max_priority = float(max_priority)
