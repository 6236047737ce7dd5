"""A replay / freeze detector for sensor streams, and a policy guard that falls back when it fires.

Paper 004 notes that replayed data "has the same signature as the actual data" and is "tough to
detect". Value checks cannot see it, but *time* can: a camera that sees a live scene never returns
the same bytes in the same order twice, while an attacker replaying a recording (or holding a frame,
or freezing part of the image) does. The detector keeps, per sensor:

- frame runs: for every lag L = 1..``window``, how many consecutive readings have equalled the
  reading L steps earlier (exact equality of the bytes, through a hash). Replaying a recording of
  length R makes the run at lag R grow by one each step; a held frame (DoS ``fill=hold``, or a
  constant "no data" frame) grows the run at lag 1.
- tile runs: the image is cut into ``tile`` x ``tile`` blocks; for each block, how many consecutive
  readings it has not changed (zero temporal difference). A frozen region grows them while the rest
  of the image moves.

It flags a reading when a frame run reaches ``frame_threshold`` or a block's run reaches its own
threshold. Clean streams also repeat by chance (a dataset env shows one of 3 captures per setting; a
dark background block never changes), so the thresholds are *calibrated* on clean episodes:
``fit`` sets each threshold one above the longest run seen in clean operation (at least
``min_run``), and disables blocks that never changed at all there (freezing them is invisible, and
harmless: they carried no information). Report detection rate on attacked readings and the
false-positive rate on clean ones from episodes other than those it was fitted on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pixelpilot.errors import PixelpilotError


def _spatial_changed(x: np.ndarray, prev: np.ndarray, tile: int) -> np.ndarray:
    """Per block (ceil(H/tile) x ceil(W/tile)): did any value in it change since ``prev``."""
    diff = x != prev
    if diff.ndim > 2:
        diff = diff.reshape(-1, *diff.shape[-2:]).any(axis=0)
    else:  # a vector reading: one row of blocks
        diff = diff.reshape(1, -1)
    h, w = diff.shape
    nh, nw = -(-h // tile), -(-w // tile)
    pad = np.zeros((nh * tile, nw * tile), dtype=bool)
    pad[:h, :w] = diff
    return pad.reshape(nh, tile, nw, tile).any(axis=(1, 3))


@dataclass
class _Stream:
    """Run-length state of one sensor."""

    hashes: np.ndarray  # [window] hash at lag 1..window (0: none yet)
    frame_runs: np.ndarray  # [window]
    prev: np.ndarray | None = None
    tile_runs: np.ndarray | None = None
    seen: int = 0


@dataclass
class ReplayFreezeDetector:
    """Flags replayed, held or frozen readings; one instance per env (it keeps the stream's history).

    ``update(obs) -> bool`` takes each reading in order (an array or a dict of arrays);
    ``reset()`` at each episode start. ``fit(streams)`` calibrates on clean episodes.
    """

    window: int = 128
    tile: int = 8
    min_run: int = 3
    frame_threshold: int | None = None  # None: min_run until fitted
    tile_thresholds: dict[Any, np.ndarray] = field(default_factory=dict)  # key -> [nh, nw] (inf: off)

    def __post_init__(self):
        if self.window < 1 or self.tile < 1 or self.min_run < 1:
            raise PixelpilotError("detector: window, tile and min_run must be >= 1")
        self._streams: dict[Any, _Stream] = {}
        self.last_score = 0

    def reset(self) -> None:
        self._streams = {}

    # ------------------------------------------------------------------ per-reading statistics
    def _runs(self, key, x: np.ndarray) -> tuple[int, np.ndarray | None]:
        s = self._streams.get(key)
        if s is None:
            s = _Stream(np.zeros(self.window, np.int64), np.zeros(self.window, np.int64))
            self._streams[key] = s
        h = hash(x.tobytes()) or 1
        valid = np.arange(1, self.window + 1) <= s.seen
        match = (s.hashes == h) & valid
        s.frame_runs = np.where(match, s.frame_runs + 1, 0)
        s.hashes = np.roll(s.hashes, 1)
        s.hashes[0] = h
        if s.prev is not None:
            changed = _spatial_changed(x, s.prev, self.tile)
            s.tile_runs = np.where(changed, 0, (s.tile_runs if s.tile_runs is not None else 0) + 1)
        s.prev = x.copy()
        s.seen += 1
        return int(s.frame_runs.max()), s.tile_runs

    def update(self, obs: Any) -> bool:
        """Take the next reading; True if it looks replayed, held or frozen."""
        items = obs.items() if isinstance(obs, dict) else [(None, obs)]
        thr = self.frame_threshold or self.min_run
        flag = False
        for key, x in items:
            frame_run, tile_runs = self._runs(key, np.asarray(x))
            flag |= frame_run >= thr
            tt = self.tile_thresholds.get(key)
            if tt is not None and tile_runs is not None:
                flag |= bool((tile_runs >= tt).any())
        return bool(flag)

    # ------------------------------------------------------------------ calibration
    def fit(self, streams: list[list[Any]]) -> ReplayFreezeDetector:
        """Calibrate on clean episodes (each a list of readings in order): each threshold one above
        the longest clean run (at least ``min_run``); blocks that never changed are switched off."""
        longest_frame = 0
        longest_tile: dict[Any, np.ndarray] = {}
        ever_changed: dict[Any, np.ndarray] = {}
        for episode in streams:
            self.reset()
            for obs in episode:
                items = obs.items() if isinstance(obs, dict) else [(None, obs)]
                for key, x in items:
                    frame_run, tile_runs = self._runs(key, np.asarray(x))
                    longest_frame = max(longest_frame, frame_run)
                    if tile_runs is not None:
                        longest_tile[key] = np.maximum(longest_tile.get(key, 0), tile_runs)
                        ever_changed[key] = ever_changed.get(key, np.zeros_like(tile_runs, bool)) | (
                            tile_runs == 0
                        )
        self.reset()
        self.frame_threshold = max(self.min_run, longest_frame + 1)
        self.tile_thresholds = {
            k: np.where(ever_changed[k], np.maximum(self.min_run, longest_tile[k] + 1), np.inf)
            for k in longest_tile
        }
        return self

    def summary(self) -> dict:
        return {
            "window": self.window,
            "tile": self.tile,
            "min_run": self.min_run,
            "frame_threshold": self.frame_threshold or self.min_run,
            "tile_thresholds": {
                str(k): [None if not np.isfinite(v) else int(v) for v in t.ravel()]
                for k, t in self.tile_thresholds.items()
            },
        }


def parse_defense(text: str) -> dict:
    """``detector[:fallback=hold|K,window=N,tile=N,min_run=N]`` -> options (one line errors)."""
    kind, _, rest = text.replace(" ", "").partition(":")
    if kind != "detector":
        raise PixelpilotError(
            f"defense {text!r}: unknown defense {kind!r}; pixelpilot attack runs "
            "'detector' (training defenses are separate runs: pass their --run)"
        )
    opts: dict[str, Any] = {"fallback": "hold", "window": 128, "tile": 8, "min_run": 3}
    for item in filter(None, rest.split(",")):
        key, eq, raw = item.partition("=")
        if not eq or key not in opts:
            raise PixelpilotError(
                f"defense {text!r}: {item!r} is not one of fallback=, window=, tile=, min_run="
            )
        if key == "fallback":
            if raw != "hold" and not raw.isdigit():
                raise PixelpilotError(f"defense {text!r}: fallback must be 'hold' or an action number")
            opts[key] = raw if raw == "hold" else int(raw)
        else:
            if not raw.isdigit() or int(raw) < 1:
                raise PixelpilotError(f"defense {text!r}: {key} must be a whole number >= 1")
            opts[key] = int(raw)
    return opts


class GuardedPolicy:
    """A policy that, for each env of a lockstep batch, feeds the reading to that env's detector and
    replaces the action by a fallback when it fires: ``"hold"`` (the last action chosen on an
    unflagged reading: keep doing what worked; paper 004's agents fell back to stopping when data
    was missing, which a fixed ``fallback=K`` such as the brake reproduces) or action ``K``."""

    def __init__(self, policy, detector: ReplayFreezeDetector, n_envs: int, fallback: str | int = "hold"):
        import copy

        self.policy, self.fallback = policy, fallback
        self.detectors = [copy.deepcopy(detector) for _ in range(n_envs)]
        self.last_trusted = np.full(n_envs, -1, dtype=np.int64)

    def reset(self, i: int) -> None:
        self.detectors[i].reset()
        self.last_trusted[i] = -1

    def flags(self, rows: list[int], readings: list[Any]) -> np.ndarray:
        return np.array([self.detectors[i].update(r) for i, r in zip(rows, readings)], dtype=bool)

    def apply(self, rows: list[int], actions: np.ndarray, flags: np.ndarray) -> np.ndarray:
        actions = np.asarray(actions).copy()
        for j, i in enumerate(rows):
            if not flags[j]:
                self.last_trusted[i] = actions[j]
            elif self.fallback == "hold":
                if self.last_trusted[i] >= 0:
                    actions[j] = self.last_trusted[i]
            else:
                actions[j] = int(self.fallback)
        return actions
