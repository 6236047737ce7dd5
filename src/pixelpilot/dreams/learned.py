"""Dreams for any pixel world (issue 45): the ``dream:`` config section and the training hook that fits
a world model on the real replay and lets the DQN learn from rollouts inside it.

The wake/sleep schedule, in real env steps: from ``warmup_steps`` on, a dream phase every
``interval`` steps. A phase (re)fits the world model when it has none or ``refit_interval`` steps
have passed since its last fit (``first_fit_steps`` Adam steps the first time, ``fit_steps`` each
refit, batches of ``model_batch_size``), measures it on held-out real transitions, then rolls
``rollouts`` imagined rollouts of up to ``horizon`` steps from real states into the imagined replay
(dreams/imagine.py). Between phases each DQN update draws its real batch as a real-only run would and
``dream_ratio`` x as many imagined transitions besides (:class:`~pixelpilot.dreams.imagine.MixedReplay`).

What stays real: ``total_timesteps``, the env step counters, ``episodes.jsonl`` and the real replay
see no imagined transition; dream steps, model-fit and dreaming seconds are counted apart
(:meth:`WorldModelDreams.fields`, in every progress and evaluation row). On resume the counters
come back from the checkpoint and the world model from ``dream/world_model-NNNN.pt`` (the file of the
checkpoint's refit count; without it the next phase fits a new model); the imagined replay is not
saved: the next phase refills it, and until then updates draw real transitions only.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pixelpilot.agents.acting import resolve_device
from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.config import RunConfig, register_section
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write, atomic_write_json, atomic_write_text
from pixelpilot.dreams.accounting import continuation_image, k_step_errors, one_step_errors, open_loop, report_page
from pixelpilot.dreams.frames import frame_shape, model_batch, runs_from, split_slots
from pixelpilot.dreams.imagine import MixedReplay, imagine, starts_from
from pixelpilot.dreams.rules import Outcomes, world_rules
from pixelpilot.dreams.world_model import ModelSettings, ModelShape, WorldModel
from pixelpilot.envs import make_env
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.training.hooks import TrainHooks


class WorldDreamConfig(BaseModel):
    """``dream:``: learning in a world model's imagination (DQN). Not in any of the five papers: the
    values are sized for 2 CPU cores and 10-20k real steps (docs/dreams.md)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["conv", "diffusion"] = "conv"   # the frame model (dreams/world_model.py); conv by measurement
    context_frames: int = Field(2, ge=1, le=8)     # k: past frames the model sees (DIAMOND: 4)
    horizon: int = Field(5, ge=1, le=200)          # imagined steps per rollout (DIAMOND and IRIS: 15, Dreamer: 15;
                                                   # shorter here: dreamed frames go wrong within a few steps)
    dream_ratio: float = Field(1.0, gt=0.0, le=16.0)  # imagined transitions per real one in each update
    warmup_steps: int = Field(2000, ge=1)          # real steps before the first fit
    interval: int = Field(1000, ge=1)              # real steps between dream phases
    refit_interval: int = Field(2000, ge=1)        # real steps between refits of the model
    first_fit_steps: int = Field(1000, ge=1)       # Adam steps of the first fit
    fit_steps: int = Field(200, ge=0)              # Adam steps of each refit (continuing the weights)
    model_batch_size: int = Field(32, ge=2)
    learning_rate: float = Field(1e-3, gt=0.0, le=1.0)
    width: int = Field(32, ge=8)                   # channels of the model's first level (norm groups of 8)
    diffusion_steps: int = Field(3, ge=1, le=50)   # denoising steps per dreamed frame (DIAMOND: 3)
    moving_weight: float = Field(10.0, ge=0.0, le=1000.0)  # extra frame-loss weight of the pixels that change
                                                   # (0: plain MSE, under which a small moving object fades)
    heads_on: Literal["real", "predicted"] = "predicted"  # the next frame the reward/end heads train on: the
                                                   # model's own, as they read it in dreams
    outcomes: Literal["learned", "world"] = "learned"  # rewards and ends: the heads', or the world's rules
    rollouts: int = Field(64, ge=1)                # imagined rollouts per phase, each from a real state
    dream_capacity: int = Field(20_000, ge=100)    # imagined transitions kept (a ring, like the replay's)
    epsilon: float | None = Field(None, ge=0.0, le=1.0)  # exploration in dreams (None: the learner's own)
    eval_transitions: int = Field(256, ge=8)       # held-out real transitions each measurement uses
    eval_steps: int = Field(5, ge=2, le=100)       # the k of the k-step error (open loop, real actions)
    image_starts: int = Field(4, ge=0, le=16)      # rows of real vs dreamed continuations in the picture

    @model_validator(mode="after")
    def _check(self) -> WorldDreamConfig:
        if self.refit_interval < self.interval:
            raise ValueError(f"refit_interval={self.refit_interval} < interval={self.interval}: refits happen at "
                             "dream phases; make refit_interval >= interval")
        if self.dream_capacity < self.rollouts * (self.horizon + 1):
            raise ValueError(f"dream_capacity={self.dream_capacity} cannot hold one phase's {self.rollouts} rollouts "
                             f"of {self.horizon} steps; raise it to at least {self.rollouts * (self.horizon + 1)}")
        if self.kind == "diffusion" and self.width % 8:
            raise ValueError(f"width={self.width}: the diffusion UNet's norm groups are 8; use a multiple of 8")
        return self


register_section("dream", WorldDreamConfig)


def check_dream_run(cfg: RunConfig) -> tuple[int, int, int]:
    """What a run with ``dream:`` needs, as one-line errors before anything is written; the frame's
    (C, H, W)."""
    d = cfg.dream
    if cfg.agent.algo != "dqn":
        raise PixelpilotError("dream: learning in imagination trains a DQN (replay + target); PQN rollouts in "
                              "imagination are not built: set agent.algo=dqn or remove dream:")
    if cfg.agent.prioritized:
        raise PixelpilotError("dream: mixes imagined transitions into uniform batches; agent.prioritized has no "
                              "priorities for them: set agent.prioritized=false or remove dream:")
    if d.warmup_steps >= cfg.train.total_timesteps:
        raise PixelpilotError(f"dream.warmup_steps={d.warmup_steps:,} >= train.total_timesteps="
                              f"{cfg.train.total_timesteps:,}: the run would never dream; lower warmup_steps")
    if d.outcomes == "world":
        world_rules(cfg.env.id, cfg.env.kwargs)
    env = make_env(cfg.env)
    try:
        return frame_shape(env.observation_space, cfg.replay.frame_stack)
    finally:
        env.close()


def dream_hooks(cfg: RunConfig, run_dir: Path | None, hooks: TrainHooks) -> TrainHooks:
    """``hooks`` with the config's ``dream:`` section carried out (unchanged without one)."""
    if cfg.dream is None:
        return hooks
    check_dream_run(cfg)
    if hooks.sleep is not None:
        raise PixelpilotError("dream: this task has a sleep phase of its own (e.g. navigation --dream's layout "
                              "dreams); use one of the two")
    if run_dir is None:
        raise PixelpilotError("dream: the world model is saved in the run folder; train with a run folder")
    dreams = WorldModelDreams(cfg, Path(run_dir), str(resolve_device(cfg.train.device)))
    return replace(hooks, sleep=dreams, replay_view=dreams.mix, sections=hooks.sections | {"dream"})


class WorldModelDreams:
    """The ``sleep`` hook of a ``dream:`` run (and the ``replay_view`` its updates sample through)."""

    def __init__(self, cfg: RunConfig, run_dir: Path, device: str = "cpu"):
        self.run_cfg, self.cfg, self.device = cfg, cfg.dream, device
        self.dir = run_dir / "dream"
        self.model: WorldModel | None = None
        self.dreams: ReplayBuffer | None = None
        self.mixed: MixedReplay | None = None
        self.rng = np.random.default_rng([cfg.train.seed, 45])
        self.counts = {"dream_phases": 0, "world_model_refits": 0, "dream_steps": 0, "imagined_sampled": 0,
                       "last_fit_step": 0}
        if self.cfg.outcomes == "world":   # dreamed frames the world's rules found wrong (each ends its rollout)
            self.counts["dream_frames_wrong"] = 0
        self.rules = world_rules(cfg.env.id, cfg.env.kwargs) if self.cfg.outcomes == "world" else None
        self.seconds = {"model_fit_s": 0.0, "model_eval_s": 0.0, "dreaming_s": 0.0}
        self.errors: dict = {}
        self.refits: list[dict] = []        # each refit's step, fit and held-out errors: dream/report.md
        self._pending: dict | None = None   # a resumed run's model weights, loaded at its first phase

    # ------------------------------------------------------------------ schedule
    def due(self, env_steps: int) -> bool:
        c = self.cfg
        return env_steps >= c.warmup_steps + self.counts["dream_phases"] * c.interval

    def mix(self, real: ReplayBuffer) -> MixedReplay:
        self.mixed = MixedReplay(real, lambda: self.dreams, self.cfg.dream_ratio, self.run_cfg.agent.batch_size)
        self.mixed.imagined_sampled = self.counts["imagined_sampled"]
        return self.mixed

    # ------------------------------------------------------------------ a phase
    def run(self, learner: DQNLearner, real: ReplayBuffer, env_steps: int, epsilon: float) -> dict:
        c, n = self.cfg, self.counts
        n["dream_phases"] += 1
        if len(real) < max(2 * c.model_batch_size, c.rollouts):
            return {"dream_skipped": f"{len(real)} real transitions (a resumed run refills its replay)"}
        row = {}
        if self.model is None and self._pending is not None:
            self.model = self._new_model(real, learner.n_actions, split_slots(real)[0])
            self.model.load_state_dict(self._pending)
            self._pending = None
        if self.model is None or env_steps - n["last_fit_step"] >= c.refit_interval:
            row = self._refit(real, learner.n_actions, env_steps)
        t0 = time.perf_counter()
        eps = c.epsilon if c.epsilon is not None else epsilon
        with torch.no_grad():
            stored = imagine(self.model, lambda obs: learner.act(obs, eps, self.rng),
                             starts_from(real, c.rollouts, c.context_frames), c.horizon, self._dream_replay(learner),
                             None if self.rules is None else self._checked_rules)
        self.seconds["dreaming_s"] += time.perf_counter() - t0
        n["dream_steps"] += stored
        self._write_report()
        return {"dream_phase_steps": stored, **row}

    def _checked_rules(self, frames: np.ndarray, actions: np.ndarray, next_frames: np.ndarray) -> Outcomes:
        out = self.rules(frames, actions, next_frames)
        self.counts["dream_frames_wrong"] += int((~out.valid).sum())
        return out

    def _dream_replay(self, learner: DQNLearner) -> ReplayBuffer:
        if self.dreams is None:
            rc, ac = self.run_cfg.replay, self.run_cfg.agent
            settings = ReplaySettings(self.cfg.dream_capacity, self.cfg.rollouts, frame_stack=rc.frame_stack,
                                      n_step=ac.n_step, gamma=ac.gamma, seed=int(self.rng.integers(2**31)))
            self.dreams = ReplayBuffer(learner.observation_space, settings, verbose=False)
        return self.dreams

    def _new_model(self, real: ReplayBuffer, n_actions: int, train: np.ndarray) -> WorldModel:
        c = self.cfg
        ch, h, w = real.frames[next(iter(real.frames))].shape[2:]
        settings = ModelSettings(c.kind, c.width, c.learning_rate, c.diffusion_steps,
                                 moving_weight=c.moving_weight, heads_on=c.heads_on)
        with torch.random.fork_rng():  # the model's initialisation leaves the run's torch RNG as it was
            model = WorldModel(ModelShape(ch, h, w, c.context_frames, n_actions), settings, self.device,
                               seed=self.run_cfg.train.seed)
        spread = float(np.std(real.rewards[np.divmod(train, real.L)]))
        model.reward_spread = spread if spread > 1e-6 else 1.0
        return model

    def _refit(self, real: ReplayBuffer, n_actions: int, env_steps: int) -> dict:
        c, n = self.cfg, self.counts
        train, held = split_slots(real)
        first = self.model is None
        if first:
            self.model = self._new_model(real, n_actions, train)
        steps = c.first_fit_steps if first else c.fit_steps
        t0 = time.perf_counter()
        losses = [self.model.train_step(model_batch(real, self.rng.choice(train, c.model_batch_size), c.context_frames))
                  for _ in range(steps)]
        fit_s = time.perf_counter() - t0
        self.seconds["model_fit_s"] += fit_s
        n["world_model_refits"] += 1
        n["last_fit_step"] = env_steps
        t0 = time.perf_counter()
        self.errors = self._measure(real, held) if len(held) else {}
        self.seconds["model_eval_s"] += time.perf_counter() - t0
        last = {k: float(np.mean([x[k] for x in losses[-20:]])) for k in losses[0]} if losses else {}
        row = {"model_fit_steps": steps, "model_fit_phase_s": round(fit_s, 3),
               **{f"model_loss_{k}": v for k, v in last.items()}, **self.errors}
        self.refits.append({"step": env_steps, **row})
        self._save(env_steps)
        return row

    def _measure(self, real: ReplayBuffer, held: np.ndarray) -> dict:
        c = self.cfg
        pick = self.rng.choice(held, min(c.eval_transitions, len(held)), replace=False)
        errors = {**one_step_errors(self.model, real, pick, c.context_frames),
                  **k_step_errors(self.model, real, pick, c.context_frames, c.eval_steps)}
        starts = runs_from(real, pick, c.eval_steps)[: c.image_starts]
        if len(starts):
            real_frames, dreamt = open_loop(self.model, real, starts, c.context_frames, c.eval_steps)
            continuation_image(real_frames, dreamt, self.dir / "continuations.png")
        return errors

    def _model_path(self, refits: int) -> Path:
        return self.dir / f"world_model-{refits:04d}.pt"

    def _save(self, env_steps: int) -> None:
        refits = self.counts["world_model_refits"]
        atomic_write(self._model_path(refits), lambda tmp: torch.save(self.model.state_dict(), tmp))
        # the checkpoint being resumed may be one refit behind: keep that model too
        for old in self.dir.glob("world_model-*.pt"):
            if int(old.stem.split("-")[1]) < refits - 1:
                old.unlink(missing_ok=True)
        atomic_write_json(self.dir / "accounting.json", {"step": env_steps, **self.fields(), **self.errors})

    def _write_report(self) -> None:
        """``dream/report.md``, rewritten after every phase: the refits so far, the counters, the picture."""
        image = "continuations.png" if (self.dir / "continuations.png").is_file() else None
        atomic_write_text(self.dir / "report.md", report_page(self.refits, self.fields(), image))

    # ------------------------------------------------------------------ rows and state
    def fields(self) -> dict:
        """Added to the run's progress and evaluation rows: dream counts and seconds, apart from the real."""
        if self.mixed is not None:
            self.counts["imagined_sampled"] = self.mixed.imagined_sampled
        return {**{k: v for k, v in self.counts.items() if k != "last_fit_step"},
                **{k: round(v, 3) for k, v in self.seconds.items()}}

    def state_dict(self) -> dict:
        self.fields()
        return {"counts": dict(self.counts), "seconds": dict(self.seconds), "errors": self.errors,
                "refits": list(self.refits), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        if not state:
            return
        self.counts.update({k: int(v) for k, v in state["counts"].items()})
        self.seconds.update({k: float(v) for k, v in state["seconds"].items()})
        self.errors = dict(state.get("errors") or {})
        self.refits = list(state.get("refits") or [])
        self.rng.bit_generator.state = state["rng"]
        if self.mixed is not None:
            self.mixed.imagined_sampled = self.counts["imagined_sampled"]
        path = self._model_path(self.counts["world_model_refits"])
        if self.counts["world_model_refits"] and path.is_file():
            self._pending = torch.load(path, map_location=self.device, weights_only=True)
        else:
            self.counts["last_fit_step"] = 0  # no model of this refit: the next phase fits a new one


__all__ = ["WorldDreamConfig", "WorldModelDreams", "check_dream_run", "dream_hooks"]
