"""The tamper detector: replay / freeze detection on sensor streams, and a policy guard that falls
back when it fires (``--defense detector``). Not an object detector: those are in
:mod:`pixelpilot.perception.detector`.

Paper 004 notes that replayed data "has the same signature as the actual data" and is "tough to
detect". Value checks cannot see it, but *time* can: a live sensor does not return the same bytes
in the same order twice, and its picture responds to what the agent does; a replayed recording, a
held frame or a frozen region does neither. Per sensor the detector tracks four statistics:

- still run: how many consecutive readings were byte-identical (held frames, constant DoS fills);
- replay run: for every lag L = 2..``window``, how many consecutive readings equalled the reading L
  steps earlier, counting only readings that changed (a still scene equals itself at every lag; a
  replayed recording of R <= ``window`` readings repeats a sequence of *changes* at lag R);
- per ``tile`` x ``tile`` block, two CUSUMs (Page 1954) of log-likelihood ratios of "did the block
  change" given the action the agent sent before the reading, against clean operation:
  *freeze* (the block stays unchanged with probability 0.95 whatever the agent does) and *replay*
  (the block changes as often as in clean operation, but regardless of the action). A frozen block
  after "increase the light" is a 1-in-100 event in a live studio, after "no action" it is normal;
  a block that never changed in clean operation (a black background) carries no evidence.

A reading is flagged when a statistic reaches its threshold. Clean streams repeat too (the
illumination env's test split holds one capture per setting, so an agent that holds still sees the
same bytes every step, and one that oscillates between two settings repeats at lag 2), so every
threshold is calibrated on clean episodes (``fit``): just above the largest value seen there (runs:
+1 reading; CUSUMs: + log 10 nats), and at least ``min_run`` readings / log(1000) nats. What no
stream statistic can see: a frozen picture while the agent does nothing that would change it.
Report the detection rate on attacked readings and the false-positive rate on clean episodes other
than the calibration ones (``pixelpilot attack --defense detector`` does both).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pixelpilot.core.errors import PixelpilotError

MIN_EVIDENCE = math.log(1000.0)  # nats: never flag on less than a 1-in-1000 event under clean operation
EVIDENCE_MARGIN = math.log(10.0)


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


FREEZE_STAYS = 0.95  # the freeze alternative: a frozen block stays unchanged with this probability


@dataclass
class _Stream:
    """State of one sensor's stream."""

    hashes: np.ndarray  # [window] hash at lag 1..window
    replay_runs: np.ndarray  # [window]
    still_run: int = 0
    prev: np.ndarray | None = None
    cusum_freeze: np.ndarray | float = 0.0  # [nh, nw] nats
    cusum_replay: np.ndarray | float = 0.0
    seen: int = 0


@dataclass
class _Tables:
    """Per-block log-likelihood ratios, rows = action (last row: action unknown) x [nh, nw]."""

    freeze_unchanged: np.ndarray
    freeze_changed: np.ndarray
    replay_unchanged: np.ndarray
    replay_changed: np.ndarray
    p_changed: np.ndarray


@dataclass
class _Stats:
    still: int
    replay: int
    freeze_nats: float
    replay_nats: float
    changed: np.ndarray | None


@dataclass
class ReplayFreezeDetector:
    """Flags replayed, held or frozen readings; one instance per env (it keeps the stream's history).

    ``update(obs, action) -> bool`` takes each reading in order (an array or a dict of arrays) with
    the action sent just before it (None after a reset); ``reset()`` at each episode start;
    ``fit(streams, actions)`` calibrates on clean episodes. Unfitted, only the two runs are used,
    with threshold ``min_run``.
    """

    window: int = 128
    tile: int = 8
    min_run: int = 3
    still_threshold: int | None = None
    replay_threshold: int | None = None
    freeze_threshold: float = MIN_EVIDENCE
    replay_cusum_threshold: float = MIN_EVIDENCE
    tables: dict[Any, _Tables] = field(default_factory=dict)

    def __post_init__(self):
        if self.window < 2 or self.tile < 1 or self.min_run < 1:
            raise PixelpilotError("detector: window must be >= 2, tile and min_run >= 1")
        self._streams: dict[Any, _Stream] = {}

    def reset(self) -> None:
        self._streams = {}

    # ------------------------------------------------------------------ per-reading statistics
    def _step(self, key, x: np.ndarray, action: int | None) -> _Stats:
        s = self._streams.get(key)
        if s is None:
            s = _Stream(np.zeros(self.window, np.int64), np.zeros(self.window, np.int64))
            self._streams[key] = s
        h = hash(x.tobytes()) or 1
        valid = np.arange(1, self.window + 1) <= s.seen
        moved = s.seen == 0 or h != s.hashes[0]
        s.still_run = 0 if moved else s.still_run + 1
        s.replay_runs = np.where((s.hashes == h) & valid, s.replay_runs + int(moved), 0)
        s.hashes = np.roll(s.hashes, 1)
        s.hashes[0] = h
        changed = None
        t = self.tables.get(key)
        if s.prev is not None:
            changed = _spatial_changed(x, s.prev, self.tile)
            if t is not None and changed.shape == t.p_changed.shape[1:]:
                row = -1 if action is None or not 0 <= action < t.p_changed.shape[0] - 1 else action
                s.cusum_freeze = np.maximum(
                    0.0, s.cusum_freeze + np.where(changed, t.freeze_changed[row], t.freeze_unchanged[row])
                )
                s.cusum_replay = np.maximum(
                    0.0, s.cusum_replay + np.where(changed, t.replay_changed[row], t.replay_unchanged[row])
                )
        s.prev = x.copy()
        s.seen += 1
        return _Stats(
            s.still_run,
            int(s.replay_runs.max()),
            float(np.max(s.cusum_freeze)),
            float(np.max(s.cusum_replay)),
            changed,
        )

    def update(self, obs: Any, action: int | None = None) -> bool:
        """Take the next reading (and the action sent before it); True if it looks replayed, held
        or frozen."""
        items = obs.items() if isinstance(obs, dict) else [(None, obs)]
        flag = False
        for key, x in items:
            st = self._step(key, np.asarray(x), action)
            flag |= (
                st.still >= (self.still_threshold or self.min_run)
                or st.replay >= (self.replay_threshold or self.min_run)
                or st.freeze_nats >= self.freeze_threshold
                or st.replay_nats >= self.replay_cusum_threshold
            )
        return bool(flag)

    # ------------------------------------------------------------------ calibration
    def _episodes(self, streams, actions):
        for episode, ep_acts in zip(streams, actions):
            self.reset()
            prev = None
            for obs, a in zip(episode, ep_acts):
                items = obs.items() if isinstance(obs, dict) else [(None, obs)]
                yield [(key, np.asarray(x), prev) for key, x in items]
                prev = a

    def fit(self, streams: list[list[Any]], actions: list[list[int]] | None = None) -> ReplayFreezeDetector:
        """Calibrate on clean episodes: ``streams[e][t]`` the reading at step t of episode e and
        ``actions[e][t]`` the action taken on it (reading t + 1 follows action t)."""
        acts = actions if actions is not None else [[None] * len(ep) for ep in streams]
        n_actions = 1 + max((int(a) for ep in acts for a in ep if a is not None), default=-1)
        self.tables = {}
        # pass 1: how often each block changes after each action (Laplace-smoothed)
        total: dict[Any, np.ndarray] = {}
        moved: dict[Any, np.ndarray] = {}
        for items in self._episodes(streams, acts):
            for key, x, prev in items:
                changed = self._step(key, x, None).changed
                if changed is None:
                    continue
                if key not in total:
                    total[key] = np.zeros((n_actions + 1, *changed.shape))
                    moved[key] = np.zeros((n_actions + 1, *changed.shape))
                for row in {-1, -1 if prev is None else int(prev)}:
                    total[key][row] += 1
                    moved[key][row] += changed
        for k in total:
            p = (moved[k] + 1) / (total[k] + 2)
            q = np.broadcast_to(p[-1], p.shape)  # the action-blind change rate
            self.tables[k] = _Tables(
                freeze_unchanged=np.log(FREEZE_STAYS / (1 - p)),
                freeze_changed=np.log((1 - FREEZE_STAYS) / p),
                replay_unchanged=np.log((1 - q) / (1 - p)),
                replay_changed=np.log(q / p),
                p_changed=p,
            )
        # pass 2: the largest statistics of clean operation
        big = _Stats(0, 0, 0.0, 0.0, None)
        for items in self._episodes(streams, acts):
            for key, x, prev in items:
                st = self._step(key, x, None if prev is None else int(prev))
                big = _Stats(
                    max(big.still, st.still),
                    max(big.replay, st.replay),
                    max(big.freeze_nats, st.freeze_nats),
                    max(big.replay_nats, st.replay_nats),
                    None,
                )
        self.reset()
        self.still_threshold = max(self.min_run, big.still + 1)
        self.replay_threshold = max(self.min_run, big.replay + 1)
        self.freeze_threshold = max(MIN_EVIDENCE, big.freeze_nats + EVIDENCE_MARGIN)
        self.replay_cusum_threshold = max(MIN_EVIDENCE, big.replay_nats + EVIDENCE_MARGIN)
        return self

    def summary(self) -> dict:
        return {
            "window": self.window,
            "tile": self.tile,
            "min_run": self.min_run,
            "still_threshold": self.still_threshold or self.min_run,
            "replay_threshold": self.replay_threshold or self.min_run,
            "freeze_cusum_threshold_nats": round(float(self.freeze_threshold), 3),
            "replay_cusum_threshold_nats": round(float(self.replay_cusum_threshold), 3),
            "p_block_changes": {
                str(k): {
                    ("any" if i == t.p_changed.shape[0] - 1 else str(i)): round(
                        float(t.p_changed[i].mean()), 4
                    )
                    for i in range(t.p_changed.shape[0])
                }
                for k, t in self.tables.items()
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
        self.policy, self.fallback = policy, fallback
        self.detectors = [copy.deepcopy(detector) for _ in range(n_envs)]
        self.last_trusted = np.full(n_envs, -1, dtype=np.int64)
        self.last_sent = np.full(n_envs, -1, dtype=np.int64)

    def reset(self, i: int) -> None:
        self.detectors[i].reset()
        self.last_trusted[i] = -1
        self.last_sent[i] = -1

    def flags(self, rows: list[int], readings: list[Any]) -> np.ndarray:
        """Feed each env's reading (with the action sent before it) to its detector."""
        out = []
        for i, r in zip(rows, readings):
            prev = int(self.last_sent[i])
            out.append(self.detectors[i].update(r, None if prev < 0 else prev))
        return np.array(out, dtype=bool)

    def sent(self, rows: list[int], actions: np.ndarray) -> None:
        """Record the actions sent to the envs (the detectors condition on them)."""
        self.last_sent[rows] = np.asarray(actions)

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
