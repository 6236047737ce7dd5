"""The training loop: ``train(cfg, run_dir) -> TrainResult``.

Collects experience from a vector of envs (one forward pass picks every env's action), stores true
transitions (gymnasium 1.x autoreset handled in both modes), trains every ``train_freq`` vector
steps, logs, checkpoints, and resumes a killed run from its last checkpoint.
"""

from __future__ import annotations

import json
import os
import random
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pixelpilot.agents.dqn import DQNLearner, resolve_device
from pixelpilot.agents.schedules import linear_schedule
from pixelpilot.config import RunConfig, config_to_yaml
from pixelpilot.errors import PixelpilotError
from pixelpilot.io import atomic_write_text
from pixelpilot.replay.buffer import ReplayBuffer
from pixelpilot.reporting.logger import RunLogger
from pixelpilot.training.checkpoints import Checkpointer, config_digest, saved_config
from pixelpilot.training.collector import Collector
from pixelpilot.training.envs import make_vector_env
from pixelpilot.training.evaluate import run_episodes
from pixelpilot.training.progress import TrainProgress


@dataclass
class TrainResult:
    learner: DQNLearner
    run_dir: Path
    env_steps: int
    wall_clock_s: float
    episode_returns: list[float] = field(default_factory=list)
    dream_env_steps: int = 0


@dataclass
class Counters:
    env_steps: int = 0        # real transitions collected (reset steps of next-step autoreset excluded)
    vector_steps: int = 0
    episodes: int = 0
    updates: int = 0
    target_syncs: int = 0
    best_eval_return: float | None = None
    resumes: int = 0
    wall_clock_s: float = 0.0
    dream_env_steps: int = 0  # transitions collected in dream worlds (sleep phases), not real steps
    sleep_phases: int = 0


def auto_threads() -> int:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return max(1, cores // 2)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


ROUND_BYTES = 64 * 2**20  # observations sampled at once for one training round


def training_round(learner: DQNLearner, replay: ReplayBuffer, gradient_steps: int, batch_size: int,
                   beta: float, adversarial: bool = False):
    """``gradient_steps`` updates. With uniform replay the round's batches are drawn at once (i.i.d.
    draws either way) and the fixed target net is evaluated on all of them in one forward pass;
    prioritized replay samples each batch after the previous priorities were updated."""
    if learner.cfg.prioritized or gradient_steps == 1:
        for _ in range(gradient_steps):
            batch = replay.sample(batch_size, beta=beta)
            info = learner.update(batch, adversarial=adversarial)
            replay.update_priorities(batch.indices, info.td_errors)
            yield info
        return
    probe = replay.sample(1)
    per_step = max(probe.nbytes, 1) * batch_size
    chunk = max(1, min(gradient_steps, ROUND_BYTES // per_step))
    done = 0
    while done < gradient_steps:
        n = min(chunk, gradient_steps - done)
        big = replay.sample(batch_size * n)
        next_q = learner.target_values(big.next_obs)
        for i in range(n):
            sl = slice(i * batch_size, (i + 1) * batch_size)
            yield learner.update(big.slice(sl), next_q_target=next_q[sl], adversarial=adversarial)
        done += n


def train(cfg: RunConfig, run_dir: str | Path, resume: bool = False, quiet: bool = False,
          sleep=None) -> TrainResult:
    """Train from ``cfg`` into ``run_dir`` (``resume``: continue its last checkpoint).

    ``sleep``: an optional phase scheduler (e.g. :class:`pixelpilot.dreams.schedule.DreamSchedule`)
    with ``due(env_steps)``, ``run(learner, replay, env_steps, epsilon) -> dict``, ``state_dict()``
    and ``load_state_dict(d)``. Whenever it is due, the real ("wake") collection pauses and it runs
    a phase of its own with the same learner; its rows go to progress.jsonl with ``phase: sleep``.
    """
    run_dir = Path(run_dir)
    cfg_dict = cfg.model_dump(mode="json")
    ckpt = Checkpointer(run_dir, keep=cfg.train.keep_checkpoints)
    if resume:
        saved = saved_config(run_dir)
        if saved.model_dump(mode="json") != cfg_dict:
            raise PixelpilotError(f"resume of {run_dir} with a different config; drop --config/--set to "
                                  "resume as saved, or start a new run with --out")
        ckpt_path = ckpt.latest()
    else:
        if (run_dir / "config.yaml").exists() or (run_dir / "checkpoints").exists():
            raise PixelpilotError(f"{run_dir} already holds a run; resume it with --resume {run_dir} "
                                  "or choose another --out")
        ckpt_path = None

    tc = cfg.train
    torch.set_num_threads(tc.torch_threads or auto_threads())
    device = resolve_device(tc.device)
    seed_everything(tc.seed)
    envs = make_vector_env(cfg.env)
    try:
        if cfg.defense is not None and cfg.defense.augment:
            from pixelpilot.attacks.defenses import augment_training_env

            # training envs only: periodic and final evaluations build their own, unattacked envs
            envs = augment_training_env(envs, cfg.defense.augment)
    except BaseException:
        envs.close()
        raise
    try:
        return _train(cfg, cfg_dict, run_dir, envs, device, ckpt, ckpt_path, quiet, sleep)
    finally:
        envs.close()


def _train(cfg, cfg_dict, run_dir, envs, device, ckpt, ckpt_path, quiet, sleep) -> TrainResult:
    tc, ac, rc = cfg.train, cfg.agent, cfg.replay
    n_envs = envs.num_envs
    adv = cfg.defense.adversarial if cfg.defense is not None else None
    learner = DQNLearner(envs.single_observation_space, envs.single_action_space, ac, cfg.network, device,
                         adversarial=adv, seed=tc.seed)
    replay = ReplayBuffer(envs.single_observation_space, rc.capacity, n_envs, frame_stack=rc.frame_stack,
                          n_step=ac.n_step, gamma=ac.gamma, prioritized=ac.prioritized, alpha=rc.alpha,
                          priority_eps=rc.priority_eps, seed=tc.seed + 1, max_memory_fraction=rc.max_memory_fraction,
                          verbose=not quiet)
    rng = np.random.default_rng(tc.seed)
    c = Counters()
    recent: deque[float] = deque(maxlen=100)
    if ckpt_path is not None:
        model, opt_state, state = Checkpointer.load(ckpt_path, device)
        learner.load_tensors(model)
        learner.optimizer.load_state_dict(opt_state)
        c = Counters(**state["counters"])
        c.resumes += 1
        learner.num_updates = c.updates
        rng.bit_generator.state = state["rng"]["actions"]
        torch.set_rng_state(torch.tensor(state["rng"]["torch"], dtype=torch.uint8))
        recent.extend(state.get("recent_returns", []))
        if sleep is not None:
            sleep.load_state_dict(state.get("sleep") or {})
        if state.get("has_replay"):
            replay.load(ckpt_path / "replay")
            replay.end_episodes()  # the envs restart below: the interrupted episodes end here
        if not quiet:
            print(f"resuming {run_dir} from step {c.env_steps:,}"
                  f"{'' if state.get('has_replay') else ' (replay not saved: refilling it)'}", flush=True)
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / "config.yaml", config_to_yaml(cfg))
    logger = RunLogger(run_dir, resume_step=c.env_steps if ckpt_path is not None else None)

    save_replay = tc.save_replay == "always" or (
        tc.save_replay == "auto" and replay.nbytes <= tc.save_replay_max_mib * 2**20)

    def checkpoint() -> None:
        c.updates = learner.num_updates
        state = {"counters": c.__dict__, "config_digest": config_digest(cfg_dict),
                 "rng": {"actions": rng.bit_generator.state, "torch": torch.get_rng_state().tolist()},
                 "recent_returns": list(recent)}
        if sleep is not None:
            state["sleep"] = sleep.state_dict()
        ckpt.save(c.env_steps, learner.tensors(), learner.optimizer, state, replay if save_replay else None)

    # Envs cannot be checkpointed; a resumed run starts fresh episodes from a new seed.
    collector = Collector(envs, replay)
    obs = collector.reset(seed=tc.seed + 7919 * c.resumes)
    window_returns: list[float] = []
    window_lengths: list[int] = []
    loss_sum = q_sum = None
    loss_n = 0
    total = tc.total_timesteps
    explore_steps = int(ac.exploration_fraction * total)
    next_log = (c.env_steps // tc.log_interval + 1) * tc.log_interval
    next_ckpt = (c.env_steps // tc.checkpoint_interval + 1) * tc.checkpoint_interval
    ec = cfg.eval
    next_eval = (c.env_steps // ec.interval + 1) * ec.interval if ec.interval else None

    def periodic_eval() -> None:
        m = run_episodes(learner, cfg, ec.episodes, ec.seed, ac.eval_epsilon)
        row = {"step": c.env_steps, "mean_return": m["mean_return"], "return_ci95": m["return_ci95"],
               "mean_length": m["mean_length"], "dream_env_steps": c.dream_env_steps,
               **{k: m[k] for k in ("success_rate", "collision_rate") if k in m}}
        logger.log_eval(row)
        if c.best_eval_return is None or m["mean_return"] > c.best_eval_return:
            c.best_eval_return = m["mean_return"]
            ckpt.save_best(c.env_steps, learner.tensors(), m["mean_return"])

    t0 = time.perf_counter()
    t_log, steps_log = t0, c.env_steps
    wall0 = c.wall_clock_s

    progress = TrainProgress(total, start=c.env_steps, disable=quiet)
    try:
        while c.env_steps < total:
            epsilon = linear_schedule(ac.exploration_initial_eps, ac.exploration_final_eps, explore_steps,
                                      c.env_steps)
            if c.env_steps < ac.learning_starts:
                actions = rng.integers(0, learner.n_actions, size=n_envs)
            else:
                actions = learner.act(obs, epsilon, rng)
            step = collector.step(actions)
            obs = collector.obs
            prev_steps = c.env_steps
            c.env_steps += step.n_real
            c.vector_steps += 1
            for ret, length, ok in zip(step.finished_returns, step.finished_lengths, step.finished_success):
                logger.log_episode({"step": c.env_steps, "return": ret, "length": length, "success": ok})
                window_returns.append(ret)
                window_lengths.append(length)
                recent.append(ret)
                c.episodes += 1

            # Target sync every target_update_interval env steps (SB3 semantics).
            syncs = c.env_steps // ac.target_update_interval
            if syncs > c.target_syncs:
                learner.update_target()
                c.target_syncs = syncs

            if (c.env_steps >= ac.learning_starts and len(replay) >= ac.batch_size
                    and c.vector_steps % ac.train_freq == 0):
                beta = rc.beta0 + (1.0 - rc.beta0) * min(1.0, c.env_steps / total)
                adv_on = adv is not None and c.env_steps >= adv.start_step
                for info in training_round(learner, replay, ac.gradient_steps, ac.batch_size, beta, adv_on):
                    loss_sum = info.loss if loss_sum is None else loss_sum + info.loss
                    q_sum = info.mean_q if q_sum is None else q_sum + info.mean_q
                    loss_n += 1

            if sleep is not None and c.env_steps < total and sleep.due(c.env_steps):
                info = sleep.run(learner, replay, c.env_steps, float(epsilon))
                c.dream_env_steps += int(info.get("dream_env_steps", 0))
                c.sleep_phases += 1
                logger.log({"step": c.env_steps, "phase": "sleep", "updates": learner.num_updates,
                            "dream_env_steps_total": c.dream_env_steps, **info})

            if c.env_steps >= next_log or c.env_steps >= total:
                now = time.perf_counter()
                sps = (c.env_steps - steps_log) / max(now - t_log, 1e-9)
                row = {
                    "step": c.env_steps, "episodes": c.episodes, "updates": learner.num_updates,
                    "episode_return": float(np.mean(window_returns)) if window_returns else None,
                    "episode_length": float(np.mean(window_lengths)) if window_lengths else None,
                    "return_recent_100": float(np.mean(recent)) if recent else None,
                    "loss": float(loss_sum / loss_n) if loss_n else None,
                    "mean_q": float(q_sum / loss_n) if loss_n else None,
                    "epsilon": float(epsilon), "steps_per_s": float(sps),
                    "time_s": float(wall0 + now - t0),
                }
                logger.log(row)
                window_returns, window_lengths = [], []
                loss_sum = q_sum = None
                loss_n = 0
                t_log, steps_log = now, c.env_steps
                next_log = (c.env_steps // tc.log_interval + 1) * tc.log_interval
            if next_eval is not None and c.env_steps >= next_eval:
                periodic_eval()
                next_eval = (c.env_steps // ec.interval + 1) * ec.interval
            if c.env_steps >= next_ckpt:
                c.wall_clock_s = wall0 + time.perf_counter() - t0
                checkpoint()
                next_ckpt = (c.env_steps // tc.checkpoint_interval + 1) * tc.checkpoint_interval
            if c.env_steps // 64 != prev_steps // 64 or c.env_steps >= total:
                progress.update(c.env_steps, np.mean(recent) if recent else None, epsilon)
        c.wall_clock_s = wall0 + time.perf_counter() - t0
        checkpoint()
    finally:
        progress.close()
        logger.close()
    return TrainResult(learner, run_dir, c.env_steps, c.wall_clock_s, list(recent), c.dream_env_steps)


def load_counters(run_dir: Path) -> dict:
    path = Checkpointer(run_dir).latest() / "state.json"
    return json.loads(path.read_text())["counters"]


__all__ = ["TrainResult", "load_counters", "saved_config", "seed_everything", "train", "training_round"]
