"""What both training loops share: one run's lock, resume, counters, logs, periodic evaluation and
checkpoints, as one object the loop calls (composition: :func:`~pixelpilot.training.dqn.train_dqn`
and :func:`~pixelpilot.training.pqn.train_pqn` own their learning; this owns the run).

:func:`open_run` takes the run folder's lock and decides where the run starts (a new run, a resume
from the last checkpoint, or a start over in place of a run killed before its first checkpoint);
:meth:`RunServices.begin` then restores the checkpoint into the loop's learner (and replay) or
writes the new run's config, and opens the logs. Each vector step the loop hands over what it
collected and learned (:meth:`RunServices.count`) and asks for what is due: a progress row, a
periodic evaluation, a checkpoint.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pixelpilot.agents.schedules import linear_schedule
from pixelpilot.config import RunConfig, config_to_yaml
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.faults import fault
from pixelpilot.core.io import atomic_write_text
from pixelpilot.core.metrics import declared_metrics, declared_shield, higher_is_better
from pixelpilot.core.symmetry import declared_action_table
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.replay.buffer import ReplayBuffer
from pixelpilot.reporting.logger import RunLogger
from pixelpilot.runs.checkpoints import (
    Checkpointer,
    config_digest,
    config_identity,
    digest_matches,
    read_state,
    saved_config,
)
from pixelpilot.runs.folder import check_logs
from pixelpilot.runs.lock import RunLock
from pixelpilot.training.augment import Augment, symmetry_augment
from pixelpilot.training.collector import StepResult
from pixelpilot.training.guide import Guide
from pixelpilot.training.hooks import TrainHooks
from pixelpilot.training.progress import TrainProgress

# periodic evaluation figures left out of evaluations.jsonl (per-episode lists, the evaluation's own settings)
EVAL_SKIP = frozenset({"returns", "action_distribution", "episodes", "seed", "epsilon", "std_return", "min_return",
                       "max_return", "videos"})
PROGRESS_EVERY = 64  # env steps between progress bar refreshes


@dataclass
class TrainResult:
    learner: Any
    run_dir: Path
    env_steps: int
    wall_clock_s: float
    episode_returns: list[float] = field(default_factory=list)


@dataclass
class Counters:
    env_steps: int = 0        # real transitions collected (reset steps of next-step autoreset excluded)
    vector_steps: int = 0
    episodes: int = 0
    updates: int = 0
    target_syncs: int = 0
    best_eval_return: float | None = None   # the best eval.best_metric so far (the name is older than the option)
    resumes: int = 0
    wall_clock_s: float = 0.0
    eval_s: float = 0.0       # of wall_clock_s, spent in periodic evaluations
    shield_interventions: int = 0   # of env_steps, the ones the world's shield overrode (its AEB braked in)


def check_shield(envs, cfg: RunConfig) -> None:
    """A ``shield:`` section needs a world that declares a shield and the shield switched on in
    ``env.kwargs``: one line naming the fix otherwise, before any file is written."""
    info = declared_shield(envs)
    if info is None:
        raise PixelpilotError(f"shield: {cfg.env.id} declares no shield (metadata['pixelpilot.shield']); remove the "
                              "shield section")
    if cfg.env.kwargs.get(info.switch) is not True:
        raise PixelpilotError(f"shield: the shield is off in training; set env.kwargs.{info.switch}: true or remove "
                              "the shield section")


@dataclass(frozen=True)
class RunStart:
    """Where a run starts: its checkpoints, the one it resumes (None: from step 0) and whether it
    starts over in place (a run stopped before its first checkpoint)."""

    ckpt: Checkpointer
    resume_from: Path | None = None
    restart: bool = False


def _next_multiple(x: int, every: int) -> int:
    return (x // every + 1) * every


class _Window:
    """Episode returns/lengths and update statistics between two progress rows."""

    def __init__(self):
        self.returns: list[float] = []
        self.lengths: list[int] = []
        self.loss = self.q = None
        self.n = 0
        self.steps = self.interventions = 0   # env steps collected, and the shield's overrides among them

    def add_updates(self, infos) -> None:
        for info in infos:
            self.loss = info.loss if self.loss is None else self.loss + info.loss
            self.q = info.mean_q if self.q is None else self.q + info.mean_q
            self.n += 1

    def row(self) -> dict:
        return {"episode_return": float(np.mean(self.returns)) if self.returns else None,
                "episode_length": float(np.mean(self.lengths)) if self.lengths else None,
                "loss": float(self.loss / self.n) if self.n else None,
                "mean_q": float(self.q / self.n) if self.n else None}

    def shield_share(self) -> dict:
        return {"shield_share": self.interventions / self.steps if self.steps else None}


class RunServices:
    """One run's counters, action generator, logs, evaluations and checkpoints, for a loop to call."""

    def __init__(self, cfg: RunConfig, run_dir: Path, start: RunStart, quiet: bool, hooks: TrainHooks,
                 device: Any):
        self.cfg, self.run_dir, self.start, self.quiet, self.hooks, self.device = cfg, run_dir, start, quiet, hooks, device
        self.ckpt = start.ckpt
        self.cfg_dict = cfg.model_dump(mode="json")
        # actions, guide draws, augmentations and minibatches draw from it; checkpointed
        self.rng = np.random.default_rng(cfg.train.seed)
        self.counters = Counters()
        self.recent: deque[float] = deque(maxlen=100)
        self.learner: Any = None
        self.replay: ReplayBuffer | None = None   # saved with checkpoints where it fits train.save_replay
        self.guide: Guide | None = None
        self.best_higher = True

    # ------------------------------------------------------------------ before the loop
    def extras(self, envs, learner) -> tuple[Guide | None, Augment | None]:
        """The config's guide and symmetry augmentation for ``envs`` (each None where it has none),
        with the best metric checked and the learner averaging over symmetries where asked: one-line
        errors before any file is written."""
        cfg, ac = self.cfg, self.cfg.agent
        guide = self.guide = Guide(cfg.guide, envs, cfg.env.id) if cfg.guide is not None else None
        if cfg.shield is not None:
            check_shield(envs, cfg)
        try:
            self.best_higher = higher_is_better(cfg.eval.best_metric, declared_metrics(envs))
        except ValueError as exc:
            raise PixelpilotError(f"eval.best_metric: {exc}") from None
        augment = symmetry_augment(envs, self.rng, cfg.env.id) if ac.symmetry_augment else None
        if ac.symmetry_average:
            learner.average_over_symmetries(declared_action_table(envs, "agent.symmetry_average", cfg.env.id))
        return guide, augment

    @contextmanager
    def begin(self, learner, replay: ReplayBuffer | None = None) -> Iterator[RunServices]:
        """Resume the checkpoint into ``learner`` (and ``replay``, where one was saved) or start the
        run's folder; the logs are open inside the block and closed after it, whatever happens."""
        self.learner, tc = learner, self.cfg.train
        start = self.start
        if start.resume_from is not None:
            check_logs(self.run_dir)
            self._restore(start.resume_from, replay)
        elif start.restart:
            shutil.rmtree(self.ckpt.dir, ignore_errors=True)  # no step folder: only leftovers (best, temporaries)
        else:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.run_dir / "config.yaml", config_to_yaml(self.cfg))
        c = self.counters
        self.steps_at_start = c.env_steps
        # a restart (killed before its first checkpoint) keeps no rows: the run starts over at step 0
        resumed = start.resume_from is not None or start.restart
        self.logger = RunLogger(self.run_dir, resume_step=c.env_steps if resumed else None)
        self.replay = replay if replay is not None and (tc.save_replay == "always" or (
            tc.save_replay == "auto" and replay.nbytes <= tc.save_replay_max_mib * 2**20)) else None
        self.next_log, self.next_ckpt = (_next_multiple(c.env_steps, tc.log_interval),
                                         _next_multiple(c.env_steps, tc.checkpoint_interval))
        self.next_eval = _next_multiple(c.env_steps, self.cfg.eval.interval) if self.cfg.eval.interval else None
        self.t0 = self.t_log = time.perf_counter()
        self.steps_log, self.wall0, self.prev_steps = c.env_steps, c.wall_clock_s, c.env_steps
        self.window = _Window()
        self.progress = TrainProgress(tc.total_timesteps, start=c.env_steps, disable=self.quiet)
        try:
            yield self
        finally:
            self.progress.close()
            self.logger.close()

    @property
    def env_seed(self) -> int:
        """Envs cannot be checkpointed: a resumed run starts fresh episodes from a new seed."""
        return self.cfg.train.seed + 7919 * self.counters.resumes

    def _restore(self, ckpt_path: Path, replay: ReplayBuffer | None) -> None:
        learner = self.learner
        model, opt_state, state = Checkpointer.load(ckpt_path, learner.device)
        fix = "the checkpoint does not fit this run's config: resume from an earlier one or retrain"
        try:
            learner.load_tensors(model)
        except RuntimeError as exc:
            raise PixelpilotError(f"{ckpt_path}/model.safetensors: {str(exc).splitlines()[0][:120]}; {fix}") from None
        try:
            learner.optimizer.load_state_dict(opt_state)
            self.rng.bit_generator.state = state["rng"]["actions"]
            torch.set_rng_state(torch.tensor(state["rng"]["torch"], dtype=torch.uint8))
        except (RuntimeError, ValueError, TypeError, KeyError, IndexError) as exc:
            raise PixelpilotError(f"{ckpt_path}: optimizer or RNG state does not load ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0][:100] if str(exc) else ''}); {fix}") from None
        # in place: the loop holds this object from before the resume
        c, known = self.counters, set(Counters.__dataclass_fields__)
        for name, value in asdict(Counters(**{k: v for k, v in state["counters"].items() if k in known})).items():
            setattr(c, name, value)
        c.resumes += 1
        learner.num_updates = c.updates
        self.recent.extend(state.get("recent_returns", []))
        if self.hooks.sleep is not None:
            try:
                self.hooks.sleep.load_state_dict(state.get("sleep") or {})
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                raise PixelpilotError(f"{ckpt_path}/state.json: 'sleep' (the dream phase's state) does not load "
                                      f"({type(exc).__name__}); {fix}") from None
        if state.get("has_replay") and replay is not None:
            replay.load(ckpt_path / "replay", n_actions=learner.n_actions)
            replay.end_episodes()  # the envs restart: the interrupted episodes end here
        if not self.quiet:
            note = f" ({self.ckpt.note})" if self.ckpt.note else ""
            print(f"resuming {self.run_dir} from step {c.env_steps:,}{note}"
                  f"{'' if state.get('has_replay') else ' (replay not saved: refilling it)'}", flush=True)

    # ------------------------------------------------------------------ each step
    def epsilon_at(self, env_steps: int) -> float:
        ac = self.cfg.agent
        return linear_schedule(ac.exploration_initial_eps, ac.exploration_final_eps,
                               int(ac.exploration_fraction * self.cfg.train.total_timesteps), env_steps)

    def count(self, step: StepResult, updates: list) -> None:
        """What a vector step (or a device rollout) collected and the updates it made: the counters,
        a row per finished episode, and the statistics of the next progress row."""
        c = self.counters
        before = self.prev_steps = c.env_steps
        c.env_steps += step.n_real
        c.vector_steps += step.vector_steps
        c.shield_interventions += step.interventions
        self.window.add_updates(updates)
        self.window.steps += step.n_real
        self.window.interventions += step.interventions
        ends = step.finished_real or [step.n_real] * len(step.finished_returns)
        for ret, length, ok, upto in zip(step.finished_returns, step.finished_lengths, step.finished_success, ends):
            self.logger.log_episode({"step": before + upto, "return": ret, "length": length, "success": ok})
            self.window.returns.append(ret)
            self.window.lengths.append(length)
            self.recent.append(ret)
            c.episodes += 1

    def _hook_fields(self) -> dict:
        return self.hooks.sleep.fields() if self.hooks.sleep is not None else {}

    def sleep(self, replay: ReplayBuffer, epsilon: float) -> None:
        """A phase of the ``sleep`` hook (dreams): it trains the learner on its own, logged as a row."""
        c = self.counters
        info = self.hooks.sleep.run(self.learner, replay, c.env_steps, float(epsilon))
        self.logger.log({"step": c.env_steps, "phase": "sleep", "updates": self.learner.num_updates,
                         **self._hook_fields(), **info})

    def log_when_due(self, epsilon: float) -> None:
        """A progress row every ``train.log_interval`` env steps and at the end; the progress bar every
        few steps."""
        c, tc = self.counters, self.cfg.train
        if c.env_steps >= self.next_log or c.env_steps >= tc.total_timesteps:
            now = time.perf_counter()
            sps = (c.env_steps - self.steps_log) / max(now - self.t_log, 1e-9)
            row = {"step": c.env_steps, "episodes": c.episodes, "updates": self.learner.num_updates,
                   **self.window.row(), "return_recent_100": float(np.mean(self.recent)) if self.recent else None,
                   "epsilon": float(epsilon), "steps_per_s": float(sps), "time_s": float(self.wall0 + now - self.t0),
                   **({"guide_fraction": self.guide.fraction(c.env_steps)} if self.guide else {}),
                   **(self.window.shield_share() if self.cfg.shield is not None else {}),
                   **self._hook_fields()}
            self.logger.log(row)
            if self.hooks.on_row is not None:
                self.hooks.on_row("progress", row)
            self.window = _Window()
            self.t_log, self.steps_log, self.next_log = now, c.env_steps, _next_multiple(c.env_steps, tc.log_interval)
            fault("train.logged")
        if c.env_steps // PROGRESS_EVERY != self.prev_steps // PROGRESS_EVERY or c.env_steps >= tc.total_timesteps:
            self.progress.update(c.env_steps, np.mean(self.recent) if self.recent else None, epsilon)

    def evaluate_when_due(self, ready: bool = True) -> None:
        """A periodic evaluation every ``eval.interval`` env steps once ``ready`` (the loop's weights
        are the ones it trains with) or at the end; the best checkpoint follows ``eval.best_metric``."""
        c, ec = self.counters, self.cfg.eval
        if self.next_eval is None or c.env_steps < self.next_eval or not (
                ready or c.env_steps >= self.cfg.train.total_timesteps):
            return
        start = time.perf_counter()
        # training wall-clock so far, periodic evaluations excluded (time-to-solve benchmarks read it)
        train_s = self.wall0 + start - self.t0 - c.eval_s
        clip = ec.tensorboard_video and self.logger.tb is not None
        with tempfile.TemporaryDirectory(prefix="eval-video-") if clip else nullcontext("") as tmp:
            m = run_episodes(self.learner, self.cfg, ec.episodes, ec.seed, self.cfg.agent.eval_epsilon,
                             video=int(clip), video_dir=Path(tmp) if clip else None)
            if clip and m["videos"] and m["videos"][0]["gif"]:
                self.logger.log_gif("eval/episode", Path(tmp) / m["videos"][0]["gif"], c.env_steps)
        c.eval_s += time.perf_counter() - start
        row = {"step": c.env_steps, "train_s": round(train_s, 3),
               **{k: v for k, v in m.items() if k not in EVAL_SKIP}, **self._hook_fields()}
        self.logger.log_eval(row)
        if self.hooks.on_row is not None:
            self.hooks.on_row("eval", row)
        name = ec.best_metric
        value = float(m.get(name, np.nan))
        if np.isfinite(value) and (c.best_eval_return is None or (
                value > c.best_eval_return if self.best_higher else value < c.best_eval_return)):
            c.best_eval_return = value
            self.ckpt.save_best(c.env_steps, self.learner.tensors(), m["mean_return"], {name: value})
        self.next_eval = _next_multiple(c.env_steps, ec.interval)

    def checkpoint_when_due(self) -> None:
        c, tc = self.counters, self.cfg.train
        if c.env_steps >= self.next_ckpt and c.env_steps < tc.total_timesteps:
            self._checkpoint()
            self.next_ckpt = _next_multiple(c.env_steps, tc.checkpoint_interval)

    def _checkpoint(self) -> None:
        c = self.counters
        c.wall_clock_s = self.wall0 + time.perf_counter() - self.t0
        c.updates = self.learner.num_updates
        counters = asdict(c)
        if counters["best_eval_return"] is not None and not np.isfinite(counters["best_eval_return"]):
            counters["best_eval_return"] = None
        state = {"counters": counters, "config_digest": config_digest(config_identity(self.cfg_dict)),
                 "rng": {"actions": self.rng.bit_generator.state, "torch": torch.get_rng_state().tolist()},
                 "recent_returns": [float(r) for r in self.recent if np.isfinite(r)]}
        if self.hooks.sleep is not None:
            state["sleep"] = self.hooks.sleep.state_dict()
        self.ckpt.save(c.env_steps, self.learner.tensors(), self.learner.optimizer, state, self.replay)

    # ------------------------------------------------------------------ after the loop
    def finish(self) -> TrainResult:
        """The last checkpoint (a resumed run that was already finished has nothing new to save)."""
        c = self.counters
        if c.env_steps > self.steps_at_start:
            self._checkpoint()
        return TrainResult(self.learner, self.run_dir, c.env_steps, c.wall_clock_s, list(self.recent))


def _checkpoint_to_resume(cfg: RunConfig, run_dir: Path, ckpt: Checkpointer, resume: bool, quiet: bool) -> RunStart:
    if not resume:
        if (run_dir / "config.yaml").exists() or (run_dir / "checkpoints").exists():
            raise PixelpilotError(f"{run_dir} already holds a run; resume it with --resume {run_dir} "
                                  "or choose another --out")
        return RunStart(ckpt)
    saved = saved_config(run_dir).model_dump(mode="json")
    if config_identity(saved) != config_identity(cfg.model_dump(mode="json")):
        raise PixelpilotError(f"resume of {run_dir} with a different config; drop --config/--set to "
                              "resume as saved, or start a new run with --out")
    if ckpt.dir.exists() and not ckpt.dir.is_dir():
        raise PixelpilotError(f"{ckpt.dir} is a file, not the run's checkpoint folder; move it away and resume "
                              "again (the run then starts over), or retrain with --out")
    if not ckpt.has_any():
        if not quiet:
            print(f"{run_dir} has no checkpoint yet (it was stopped before its first one): starting it over "
                  "from step 0", flush=True)
        return RunStart(ckpt, restart=True)
    path = ckpt.latest()
    state = read_state(path)
    if not digest_matches(state.get("config_digest"), saved):
        raise PixelpilotError(f"{run_dir}/config.yaml was edited after {path.name} was saved (its config digest "
                              "differs); restore the file as it was, or start a new run from it with --out")
    return RunStart(ckpt, path)


@contextmanager
def open_run(cfg: RunConfig, run_dir: Path, resume: bool, quiet: bool, hooks: TrainHooks,
             device: Any) -> Iterator[RunServices]:
    """The run folder locked for this process (``run_dir/.lock``: one writer per run) and where the
    run starts: ``resume`` continues its last checkpoint, or starts over in place if it was stopped
    before its first one; otherwise the folder must hold no run."""
    with RunLock(run_dir, "--resume" if resume else "--out"):
        ckpt = Checkpointer(run_dir, keep=cfg.train.keep_checkpoints)
        yield RunServices(cfg, run_dir, _checkpoint_to_resume(cfg, run_dir, ckpt, resume, quiet), quiet, hooks, device)


__all__ = ["Counters", "RunServices", "RunStart", "TrainResult", "open_run"]
