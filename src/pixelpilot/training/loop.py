"""The training loop: ``train(cfg, run_dir, hooks=...) -> TrainResult``.

Collects experience from a vector of envs (one forward pass picks every env's action), stores true
transitions (gymnasium 1.x autoreset handled in both modes), trains every ``train_freq`` vector
steps, logs, evaluates periodically, checkpoints, and resumes a killed run from its last checkpoint.
Defenses, dreams and other plug-ins come in as :class:`~pixelpilot.training.hooks.TrainHooks`.
"""

from __future__ import annotations

import shutil
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from pixelpilot.agents.dqn import DQNLearner, resolve_device
from pixelpilot.agents.schedules import linear_schedule
from pixelpilot.config import SECTIONS, RunConfig, code_modules, config_to_yaml
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.faults import fault
from pixelpilot.core.io import atomic_write_text
from pixelpilot.core.metrics import declared_metrics, higher_is_better
from pixelpilot.core.trust import trust_modules
from pixelpilot.core.symmetry import declared_action_table
from pixelpilot.envs import make_vector_env
from pixelpilot.envs.make import torch_batch_entry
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
from pixelpilot.runs.start import auto_threads, seed_everything
from pixelpilot.training.collector import Collector
from pixelpilot.training.augment import symmetry_augment
from pixelpilot.training.guide import Guide
from pixelpilot.training.hooks import NO_HOOKS, TrainHooks
from pixelpilot.training.progress import TrainProgress
from pixelpilot.training.step import UpdateClock, collect_and_learn, training_round


@dataclass
class TrainResult:
    learner: DQNLearner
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


def _next_multiple(x: int, every: int) -> int:
    return (x // every + 1) * every


class _Window:
    """Episode returns/lengths and update statistics between two progress rows."""

    def __init__(self):
        self.returns: list[float] = []
        self.lengths: list[int] = []
        self.loss = self.q = None
        self.n = 0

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


class Trainer:
    """One run's learner, replay, counters and logs; ``run()`` trains to ``total_timesteps``."""

    def __init__(self, cfg: RunConfig, run_dir: Path, envs, device, ckpt: Checkpointer, ckpt_path: Path | None,
                 quiet: bool, hooks: TrainHooks, restart: bool = False):
        self.cfg, self.run_dir, self.envs, self.ckpt, self.quiet, self.hooks = cfg, run_dir, envs, ckpt, quiet, hooks
        self.cfg_dict = cfg.model_dump(mode="json")
        tc, ac = cfg.train, cfg.agent
        self.learner = self._make_learner(device)
        self.replay = self._make_replay(quiet)
        # before any output: a guide the env does not offer is a one-line error
        self.guide = Guide(cfg.guide, envs, cfg.env.id) if cfg.guide is not None else None
        try:
            self.best_higher = higher_is_better(cfg.eval.best_metric, declared_metrics(envs))
        except ValueError as exc:
            raise PixelpilotError(f"eval.best_metric: {exc}") from None
        self.rng = np.random.default_rng(tc.seed)
        self.augment = symmetry_augment(envs, self.rng, cfg.env.id) if ac.symmetry_augment else None
        if ac.symmetry_average:
            self.learner.average_over_symmetries(declared_action_table(envs, "agent.symmetry_average", cfg.env.id))
        self.c = Counters()
        self.learned = False  # whether the last step updated the network (evaluation_ready)
        self.recent: deque[float] = deque(maxlen=100)
        if ckpt_path is not None:
            check_logs(run_dir)
            self._restore(ckpt_path)
        elif restart:
            shutil.rmtree(ckpt.dir, ignore_errors=True)  # no step folder: only leftovers (best, temporaries)
        else:
            run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(run_dir / "config.yaml", config_to_yaml(cfg))
        self.steps_at_start = self.c.env_steps
        self.clock = UpdateClock(ac, ac.learning_starts, self.c.target_syncs)
        # a restart (killed before its first checkpoint) keeps no rows: the run starts over at step 0
        self.logger = RunLogger(run_dir, resume_step=self.c.env_steps if ckpt_path is not None or restart else None)
        self.save_replay = isinstance(self.replay, ReplayBuffer) and (tc.save_replay == "always" or (
            tc.save_replay == "auto" and self.replay.nbytes <= tc.save_replay_max_mib * 2**20))

    def _make_learner(self, device) -> DQNLearner:
        envs, cfg = self.envs, self.cfg
        return DQNLearner(envs.single_observation_space, envs.single_action_space, cfg.agent, cfg.network, device)

    def _make_replay(self, quiet: bool) -> ReplayBuffer:
        envs, tc, ac, rc = self.envs, self.cfg.train, self.cfg.agent, self.cfg.replay
        return ReplayBuffer(envs.single_observation_space, rc.capacity, envs.num_envs,
                            frame_stack=rc.frame_stack, n_step=ac.n_step, gamma=ac.gamma,
                            prioritized=ac.prioritized, alpha=rc.alpha, priority_eps=rc.priority_eps,
                            seed=tc.seed + 1, max_memory_fraction=rc.max_memory_fraction, verbose=not quiet)

    def _restore(self, ckpt_path: Path) -> None:
        model, opt_state, state = Checkpointer.load(ckpt_path, self.learner.device)
        fix = "the checkpoint does not fit this run's config: resume from an earlier one or retrain"
        try:
            self.learner.load_tensors(model)
        except RuntimeError as exc:
            raise PixelpilotError(f"{ckpt_path}/model.safetensors: {str(exc).splitlines()[0][:120]}; {fix}") from None
        try:
            self.learner.optimizer.load_state_dict(opt_state)
            self.rng.bit_generator.state = state["rng"]["actions"]
            torch.set_rng_state(torch.tensor(state["rng"]["torch"], dtype=torch.uint8))
        except (RuntimeError, ValueError, TypeError, KeyError, IndexError) as exc:
            raise PixelpilotError(f"{ckpt_path}: optimizer or RNG state does not load ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0][:100] if str(exc) else ''}); {fix}") from None
        known = set(Counters.__dataclass_fields__)
        self.c = Counters(**{k: v for k, v in state["counters"].items() if k in known})
        self.c.resumes += 1
        self.learner.num_updates = self.c.updates
        self.recent.extend(state.get("recent_returns", []))
        if self.hooks.sleep is not None:
            try:
                self.hooks.sleep.load_state_dict(state.get("sleep") or {})
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                raise PixelpilotError(f"{ckpt_path}/state.json: 'sleep' (the dream phase's state) does not load "
                                      f"({type(exc).__name__}); {fix}") from None
        if state.get("has_replay"):
            n_actions = int(getattr(self.envs.single_action_space, "n", 0)) or None
            self.replay.load(ckpt_path / "replay", n_actions=n_actions)
            self.replay.end_episodes()  # the envs restart: the interrupted episodes end here
        if not self.quiet:
            note = f" ({self.ckpt.note})" if self.ckpt.note else ""
            print(f"resuming {self.run_dir} from step {self.c.env_steps:,}{note}"
                  f"{'' if state.get('has_replay') else ' (replay not saved: refilling it)'}", flush=True)

    # ------------------------------------------------------------------ saving and evaluating
    def checkpoint(self) -> None:
        c = self.c
        c.updates, c.target_syncs = self.learner.num_updates, self.clock.target_syncs
        counters = asdict(c)
        if counters["best_eval_return"] is not None and not np.isfinite(counters["best_eval_return"]):
            counters["best_eval_return"] = None
        state = {"counters": counters, "config_digest": config_digest(config_identity(self.cfg_dict)),
                 "rng": {"actions": self.rng.bit_generator.state, "torch": torch.get_rng_state().tolist()},
                 "recent_returns": [float(r) for r in self.recent if np.isfinite(r)]}
        if self.hooks.sleep is not None:
            state["sleep"] = self.hooks.sleep.state_dict()
        self.ckpt.save(c.env_steps, self.learner.tensors(), self.learner.optimizer, state,
                       self.replay if self.save_replay else None)

    def _hook_fields(self) -> dict:
        return self.hooks.sleep.fields() if self.hooks.sleep is not None else {}

    def evaluation_ready(self) -> bool:
        """Whether a due periodic evaluation runs after this step (DQN: always; PQN waits for the end of
        the rollout in progress, when its weights change, so an evaluation never scores stale ones)."""
        return True

    def periodic_eval(self) -> None:
        ec, c = self.cfg.eval, self.c
        start = time.perf_counter()
        # training wall-clock so far, periodic evaluations excluded (time-to-solve benchmarks read it)
        train_s = self._wall0 + start - self._t0 - c.eval_s
        m = run_episodes(self.learner, self.cfg, ec.episodes, ec.seed, self.cfg.agent.eval_epsilon)
        c.eval_s += time.perf_counter() - start
        skip = {"returns", "action_distribution", "episodes", "seed", "epsilon", "std_return", "min_return",
                "max_return"}
        row = {"step": c.env_steps, "train_s": round(train_s, 3),
               **{k: v for k, v in m.items() if k not in skip}, **self._hook_fields()}
        self.logger.log_eval(row)
        if self.hooks.on_row is not None:
            self.hooks.on_row("eval", row)
        name = self.cfg.eval.best_metric
        value = float(m.get(name, np.nan))
        if np.isfinite(value) and (c.best_eval_return is None or (
                value > c.best_eval_return if self.best_higher else value < c.best_eval_return)):
            c.best_eval_return = value
            self.ckpt.save_best(c.env_steps, self.learner.tensors(), m["mean_return"], {name: value})

    def _sleep(self, epsilon: float) -> None:
        sleep = self.hooks.sleep
        info = sleep.run(self.learner, self.replay, self.c.env_steps, float(epsilon))
        self.logger.log({"step": self.c.env_steps, "phase": "sleep", "updates": self.learner.num_updates,
                         **self._hook_fields(), **info})

    # ------------------------------------------------------------------ the loop
    def _advance(self, epsilon: float):
        """One vector step and the training round that is due: (StepResult, update infos)."""
        c, ac, rc, total = self.c, self.cfg.agent, self.cfg.replay, self.cfg.train.total_timesteps
        beta = rc.beta0 + (1.0 - rc.beta0) * min(1.0, c.env_steps / total)
        out = collect_and_learn(self.learner, self.collector, self.replay, self.clock, c.env_steps, c.vector_steps,
                                epsilon, self.rng, beta, self.hooks.transform_at(c.env_steps),
                                explore_only=c.env_steps < ac.learning_starts, guide=self.guide,
                                augment=self.augment)
        return out.step, out.updates

    def epsilon_at(self, env_steps: int) -> float:
        ac = self.cfg.agent
        return linear_schedule(ac.exploration_initial_eps, ac.exploration_final_eps,
                               int(ac.exploration_fraction * self.cfg.train.total_timesteps), env_steps)

    def _make_collector(self):
        return Collector(self.envs, self.replay)

    def _step(self, epsilon: float, window: _Window) -> None:
        c = self.c
        step, updates = self._advance(epsilon)
        before = c.env_steps
        c.env_steps += step.n_real
        c.vector_steps += step.vector_steps
        window.add_updates(updates)
        self.learned = bool(updates)
        ends = step.finished_real or [step.n_real] * len(step.finished_returns)
        for ret, length, ok, upto in zip(step.finished_returns, step.finished_lengths, step.finished_success, ends):
            self.logger.log_episode({"step": before + upto, "return": ret, "length": length, "success": ok})
            window.returns.append(ret)
            window.lengths.append(length)
            self.recent.append(ret)
            c.episodes += 1

    def _log(self, epsilon: float, window: _Window, sps: float, time_s: float) -> None:
        c = self.c
        row = {"step": c.env_steps, "episodes": c.episodes, "updates": self.learner.num_updates,
               **window.row(), "return_recent_100": float(np.mean(self.recent)) if self.recent else None,
               "epsilon": float(epsilon), "steps_per_s": float(sps), "time_s": float(time_s),
               **({"guide_fraction": self.guide.fraction(c.env_steps)} if self.guide else {}), **self._hook_fields()}
        self.logger.log(row)
        if self.hooks.on_row is not None:
            self.hooks.on_row("progress", row)

    def run(self) -> TrainResult:
        c, tc, ec = self.c, self.cfg.train, self.cfg.eval
        total = tc.total_timesteps
        # Envs cannot be checkpointed; a resumed run starts fresh episodes from a new seed.
        self.collector = self._make_collector()
        self.collector.reset(seed=tc.seed + 7919 * c.resumes)
        next_log, next_ckpt = _next_multiple(c.env_steps, tc.log_interval), _next_multiple(c.env_steps,
                                                                                           tc.checkpoint_interval)
        next_eval = _next_multiple(c.env_steps, ec.interval) if ec.interval else None
        t0 = time.perf_counter()
        t_log, steps_log, wall0 = t0, c.env_steps, c.wall_clock_s
        self._t0, self._wall0 = t0, wall0
        window = _Window()
        progress = TrainProgress(total, start=c.env_steps, disable=self.quiet)
        try:
            while c.env_steps < total:
                epsilon = self.epsilon_at(c.env_steps)
                prev_steps = c.env_steps
                self._step(epsilon, window)
                sleep = self.hooks.sleep
                if sleep is not None and c.env_steps < total and sleep.due(c.env_steps):
                    self._sleep(epsilon)
                if c.env_steps >= next_log or c.env_steps >= total:
                    now = time.perf_counter()
                    self._log(epsilon, window, (c.env_steps - steps_log) / max(now - t_log, 1e-9), wall0 + now - t0)
                    window = _Window()
                    t_log, steps_log, next_log = now, c.env_steps, _next_multiple(c.env_steps, tc.log_interval)
                    fault("train.logged")
                if next_eval is not None and c.env_steps >= next_eval and (self.evaluation_ready()
                                                                           or c.env_steps >= total):
                    self.periodic_eval()
                    next_eval = _next_multiple(c.env_steps, ec.interval)
                if c.env_steps >= next_ckpt and c.env_steps < total:
                    c.wall_clock_s = wall0 + time.perf_counter() - t0
                    self.checkpoint()
                    next_ckpt = _next_multiple(c.env_steps, tc.checkpoint_interval)
                if c.env_steps // 64 != prev_steps // 64 or c.env_steps >= total:
                    progress.update(c.env_steps, np.mean(self.recent) if self.recent else None, epsilon)
            if c.env_steps > self.steps_at_start:  # a resumed finished run has nothing new to save
                c.wall_clock_s = wall0 + time.perf_counter() - t0
                self.checkpoint()
        finally:
            progress.close()
            self.logger.close()
        return TrainResult(self.learner, self.run_dir, c.env_steps, c.wall_clock_s, list(self.recent))


def _same_run(saved: dict, cfg: dict) -> bool:
    return config_identity(saved) == config_identity(cfg)


# agent.algo -> its trainer; PQN's (training/pqn.py) registers itself
TRAINERS: dict[str, type[Trainer]] = {"dqn": Trainer}


def _checkpoint_to_resume(cfg: RunConfig, run_dir: Path, ckpt: Checkpointer, resume: bool,
                          quiet: bool) -> tuple[Path | None, bool]:
    """(the checkpoint to resume, or None; whether the run restarts in place from step 0)."""
    if not resume:
        if (run_dir / "config.yaml").exists() or (run_dir / "checkpoints").exists():
            raise PixelpilotError(f"{run_dir} already holds a run; resume it with --resume {run_dir} "
                                  "or choose another --out")
        return None, False
    saved = saved_config(run_dir).model_dump(mode="json")
    if not _same_run(saved, cfg.model_dump(mode="json")):
        raise PixelpilotError(f"resume of {run_dir} with a different config; drop --config/--set to "
                              "resume as saved, or start a new run with --out")
    if ckpt.dir.exists() and not ckpt.dir.is_dir():
        raise PixelpilotError(f"{ckpt.dir} is a file, not the run's checkpoint folder; move it away and resume "
                              "again (the run then starts over), or retrain with --out")
    if not ckpt.has_any():
        if not quiet:
            print(f"{run_dir} has no checkpoint yet (it was stopped before its first one): starting it over "
                  "from step 0", flush=True)
        return None, True
    path = ckpt.latest()
    state = read_state(path)
    if not digest_matches(state.get("config_digest"), saved):
        raise PixelpilotError(f"{run_dir}/config.yaml was edited after {path.name} was saved (its config digest "
                              "differs); restore the file as it was, or start a new run from it with --out")
    return path, False


def check_device_batch(cfg: RunConfig, hooks: TrainHooks) -> None:
    """``env.vectorization: torch``: a world with a torch batch, PQN's device rollout, and no hook that
    reads numpy batches; otherwise one line that names the fix."""
    torch_batch_entry(cfg.env.id)
    if cfg.agent.algo != "pqn":
        raise PixelpilotError(f"env.vectorization=torch is stepped by PQN's device rollout; agent.algo={cfg.agent.algo} "
                              "keeps a numpy replay: set agent.algo=pqn or env.vectorization=native")
    if hooks.wrap_env is not None or hooks.batch_transform is not None:
        raise PixelpilotError("env.vectorization=torch: this run's env wrapper or batch transform (an attack, a "
                              "defense) reads numpy batches; use env.vectorization=native")


def train(cfg: RunConfig, run_dir: str | Path, resume: bool = False, quiet: bool = False,
          hooks: TrainHooks | None = None) -> TrainResult:
    """Train from ``cfg`` into ``run_dir`` (``resume``: continue its last checkpoint, or start over in
    place if it was stopped before its first one). One writer per run: ``run_dir/.lock``."""
    run_dir = Path(run_dir)
    hooks = hooks or NO_HOOKS
    if cfg.env.vectorization == "torch":  # before the run folder is touched
        check_device_batch(cfg, hooks)
    for name in SECTIONS:
        if getattr(cfg, name, None) is not None and name not in hooks.sections:
            raise PixelpilotError(f"the config's {name}: section needs the hooks that carry it out; train it "
                                  "with pixelpilot train (pixelpilot.tasks.common.train_config)")
    device = resolve_device(cfg.train.device)  # a run-time choice: not part of the run's identity
    with RunLock(run_dir, "--resume" if resume else "--out"):
        ckpt = Checkpointer(run_dir, keep=cfg.train.keep_checkpoints)
        ckpt_path, restart = _checkpoint_to_resume(cfg, run_dir, ckpt, resume, quiet)
        trust_modules([m for _, m in code_modules(cfg)])  # the run this process trains is its own (core.trust)
        torch.set_num_threads(cfg.train.torch_threads or auto_threads())
        seed_everything(cfg.train.seed)
        envs = make_vector_env(cfg.env, device=device)
        try:
            if hooks.wrap_env is not None:
                envs = hooks.wrap_env(envs)  # training envs only: evaluations build their own
            return TRAINERS[cfg.agent.algo](cfg, run_dir, envs, device, ckpt, ckpt_path, quiet, hooks, restart).run()
        finally:
            envs.close()


__all__ = ["TrainResult", "Trainer", "saved_config", "train", "training_round"]
