"""Wake/sleep training: real "wake" phases alternate with "dream" sleep phases (paper 001).

After every ``wake_steps`` real env steps (from ``start_steps`` on) the real collection pauses for a
sleep phase:

1. every ``refresh_every`` phases the dream model is (re)fitted on ``frames`` real frames drawn
   from the real replay buffer (continuing from its weights: the first fit takes ``fit_steps``, each
   refresh ``refresh_steps``), and ``pool_size`` dream frames are sampled and parsed into layouts;
   unusable samples are counted by reason and dropped;
2. the agent then plays ``sleep_ratio * wake_steps`` steps in the dream worlds (the same dynamics
   and rewards on the parsed layouts), stored in a replay buffer of their own, training the same
   learner with the agent's train_freq / gradient_steps and its own target syncs.

Real env steps are all that ``total_timesteps`` counts; dream steps are counted apart
(``dream_env_steps``), so a dream run and a real-only run with the same budget saw the same number
of real interactions. The model is saved into ``run_dir/dream/model`` after each fit (resume
reloads it); the dream replay is not saved (a resumed sleep phase refills it).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.config import RunConfig
from pixelpilot.dreams.diffusion import DiffusionConfig, DreamModel
from pixelpilot.dreams.parse import count_reasons, parse_frames
from pixelpilot.worlds.navigation.env import NavigationVectorEnv, make_spec
from pixelpilot.core.io import atomic_write, atomic_write_json
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.training.augment import symmetry_augment
from pixelpilot.training.collector import Collector
from pixelpilot.training.step import Learning, StepAt, UpdateClock, collect_and_learn


class DreamConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    wake_steps: int = Field(10_000, ge=1)        # real env steps per wake phase
    sleep_ratio: float = Field(1.0, gt=0.0)      # dream env steps per real step of a wake phase
    start_steps: int = Field(10_000, ge=0)       # real steps before the first sleep
    refresh_every: int = Field(1, ge=1)          # refit the dream model every k sleep phases
    fit_steps: int = Field(600, ge=1)            # optimizer steps of the first fit
    refresh_steps: int = Field(200, ge=0)        # optimizer steps of each later fit
    frames: int = Field(4000, ge=16)             # real frames drawn from the replay per fit
    pool_size: int = Field(256, ge=1)            # dream samples per refresh (parsed into layouts)
    min_layouts: int = Field(4, ge=1)            # fewer valid dream layouts: skip the phase (and say so)
    num_envs: int = Field(8, ge=1)               # dream worlds stepped together
    replay_capacity: int = Field(50_000, ge=1000)
    learning_starts: int = Field(1000, ge=1)     # dream transitions stored before sleep updates begin
    epsilon: float | None = Field(None, ge=0.0, le=1.0)  # exploration in dreams (None: the wake epsilon)
    block_fraction: float = Field(0.0, ge=0.0, lt=1.0)   # parser: red share that blocks a cell
    diffusion: DiffusionConfig = Field(default_factory=DiffusionConfig)


class DreamSchedule:
    """The ``sleep`` hook of :func:`pixelpilot.training.loop.train`."""

    def __init__(self, cfg: RunConfig, dream: DreamConfig, run_dir: str | Path, device: str = "cpu",
                 say=print):
        self.run_cfg, self.cfg = cfg, dream
        self.dir = Path(run_dir) / "dream"
        self.device = device
        self.say = say
        kw = {k: v for k, v in cfg.env.kwargs.items() if k not in ("layout_split", "num_layouts", "layouts")}
        self.env_kwargs = kw
        self.spec = make_spec(kw.get("size", 84), kw.get("grid", 12), kw.get("obstacles", (3, 6)),
                              kw.get("obstacle_cells", (1, 3)), kw.get("min_goal_distance", 3), kw.get("margin"))
        self.model: DreamModel | None = None
        self.phases = 0
        self.counts: dict[str, int] = {}
        self.sampled = 0
        self.fits: list[dict] = []
        self.layouts: list = []
        self.envs: NavigationVectorEnv | None = None
        self.augment = None
        self.replay: ReplayBuffer | None = None
        self.collector: Collector | None = None
        self.dream_steps = 0
        self.rng = np.random.default_rng(cfg.train.seed + 4242)

    # ------------------------------------------------------------------ schedule
    def due(self, env_steps: int) -> bool:
        c = self.cfg
        if env_steps < c.start_steps:
            return False
        return (env_steps - c.start_steps) // c.wake_steps >= self.phases

    @property
    def valid_fraction(self) -> float | None:
        return self.counts.get("ok", 0) / self.sampled if self.sampled else None

    # ------------------------------------------------------------------ dreams
    def _fit(self, real: ReplayBuffer) -> dict:
        c = self.cfg
        frames = real.sample(min(c.frames, len(real))).obs
        if self.model is None:
            self.model = DreamModel(c.diffusion, world_size=self.spec.size, device=self.device)
            steps = c.fit_steps
        else:
            steps = c.refresh_steps
        t0 = time.perf_counter()
        losses = self.model.fit(frames, steps=steps) if steps else []
        fit_s = time.perf_counter() - t0
        self.model.save(self.dir / "model")
        t0 = time.perf_counter()
        samples = self.model.sample(c.pool_size, seed=int(self.rng.integers(2**31)))
        sample_s = time.perf_counter() - t0
        results = parse_frames(samples, self.spec, block_fraction=c.block_fraction,
                               min_distance=self.spec.min_goal_distance)
        counts = count_reasons(results)
        for k, v in counts.items():
            self.counts[k] = self.counts.get(k, 0) + v
        self.sampled += len(results)
        self.layouts = [r.layout for r in results if r.ok]
        reasons = np.array([r.reason for r in results])
        real_show = frames[: min(32, len(frames))]
        def write_npz(path: Path) -> None:
            with open(path, "wb") as fh:  # a file object: numpy would append .npz to a path
                np.savez_compressed(fh, dreams=samples, reasons=reasons, real=real_show)

        atomic_write(self.dir / "samples.npz", write_npz)
        row = {"fit_steps": steps, "fit_s": round(fit_s, 2), "sample_s": round(sample_s, 2),
               "samples_per_s": round(len(samples) / max(sample_s, 1e-9), 1), "frames": int(len(frames)),
               "loss_first": float(np.mean(losses[:20])) if losses else None,
               "loss_last": float(np.mean(losses[-20:])) if losses else None,
               "valid": len(self.layouts), "sampled": len(results), "counts": counts}
        self.fits.append(row)
        atomic_write_json(self.dir / "fits.json", self.fits)
        self.say(f"dream model fitted ({steps} steps, {fit_s:.1f} s) on {len(frames)} real frames; "
                 f"{len(self.layouts)}/{len(results)} samples parse into layouts")
        return row

    def _envs(self) -> None:
        if self.envs is None:
            self.envs = NavigationVectorEnv(num_envs=self.cfg.num_envs, layouts=self.layouts, **self.env_kwargs)
            ac = self.run_cfg.agent
            settings = ReplaySettings(self.cfg.replay_capacity, self.cfg.num_envs, n_step=ac.n_step, gamma=ac.gamma,
                                      seed=int(self.rng.integers(2**31)))
            self.replay = ReplayBuffer(self.envs.single_observation_space, settings, verbose=False)
            self.collector = Collector(self.envs, self.replay)
            # the learner turns dream samples as it turns real ones (agent.symmetry_augment)
            self.augment = symmetry_augment(self.envs, self.rng, "the dream env") if ac.symmetry_augment else None
        else:
            self.envs.set_layouts(self.layouts)
        self.collector.reset(seed=int(self.rng.integers(2**31)))

    def run(self, learner: DQNLearner, real: ReplayBuffer, env_steps: int, epsilon: float) -> dict:
        c, ac = self.cfg, self.run_cfg.agent
        t0 = time.perf_counter()
        fit = self._fit(real) if (self.phases % c.refresh_every == 0 or self.model is None) else None
        self.phases += 1
        if len(self.layouts) < c.min_layouts:
            self.say(f"sleep phase skipped: {len(self.layouts)} valid dream layouts (< min_layouts {c.min_layouts})")
            return {"dream_env_steps": 0, "dream_layouts": len(self.layouts), "skipped": True, **self._fit_row(fit)}
        self._envs()
        eps = c.epsilon if c.epsilon is not None else epsilon
        n_target = int(round(c.sleep_ratio * c.wake_steps))
        # dream transitions stored before sleep updates begin count across phases (the replay persists)
        clock = UpdateClock(ac, max(ac.batch_size, c.learning_starts), self.dream_steps // ac.target_update_interval)
        parts = Learning(learner, self.collector, self.replay, clock, self.rng, augment=self.augment)
        steps = vector_steps = 0
        returns, successes = [], []
        while steps < n_target:
            out = collect_and_learn(parts, StepAt(self.dream_steps + steps, vector_steps, eps))
            steps += out.step.n_real
            vector_steps += 1
            returns += out.step.finished_returns
            successes += [s for s in out.step.finished_success if s is not None]
        learner.update_target()  # wake resumes from a target that has seen the dream updates
        self.dream_steps += steps
        return {"dream_env_steps": steps, "dream_layouts": len(self.layouts),
                "dream_episodes": len(returns),
                "dream_return": float(np.mean(returns)) if returns else None,
                "dream_success": float(np.mean(successes)) if successes else None,
                "sleep_s": round(time.perf_counter() - t0, 2), **self._fit_row(fit)}

    @staticmethod
    def _fit_row(fit: dict | None) -> dict:
        if fit is None:
            return {}
        return {"dream_fit_s": fit["fit_s"], "dream_valid": fit["valid"], "dream_sampled": fit["sampled"],
                "dream_loss": fit["loss_last"]}

    def fields(self) -> dict:
        """Added to the run's progress and evaluation rows."""
        return {"dream_env_steps": self.dream_steps, "sleep_phases": self.phases}

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {"phases": self.phases, "counts": self.counts, "sampled": self.sampled,
                "dream_steps": self.dream_steps, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        if not state:
            return
        self.phases = int(state.get("phases", 0))
        self.counts = dict(state.get("counts", {}))
        self.sampled = int(state.get("sampled", 0))
        self.dream_steps = int(state.get("dream_steps", 0))
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]
        if (self.dir / "model" / "dream.json").is_file():
            self.model = DreamModel.load(self.dir / "model", device=self.device)
        if (self.dir / "fits.json").is_file():
            self.fits = json.loads((self.dir / "fits.json").read_text())
        if self.phases and self.model is not None:
            # the pool is not saved: resample it from the reloaded model
            samples = self.model.sample(self.cfg.pool_size, seed=int(self.rng.integers(2**31)))
            results = parse_frames(samples, self.spec, block_fraction=self.cfg.block_fraction,
                                   min_distance=self.spec.min_goal_distance)
            self.layouts = [r.layout for r in results if r.ok]


__all__ = ["DreamConfig", "DreamSchedule"]
