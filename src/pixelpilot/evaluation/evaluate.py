"""Evaluation: load a trained run's policy and measure it on unseen episodes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pixelpilot.agents.dqn import DQNLearner, resolve_device
from pixelpilot.config import RunConfig
from pixelpilot.errors import PixelpilotError
from pixelpilot.io import atomic_write_json
from pixelpilot.training.checkpoints import Checkpointer, saved_config
from pixelpilot.training.envs import make_env


@dataclass
class Policy:
    """A trained Q-network with the config it was trained with."""

    learner: DQNLearner
    config: RunConfig
    step: int

    @property
    def network(self) -> torch.nn.Module:
        return self.learner.q

    def q_values(self, obs: Any) -> np.ndarray:
        return self.learner.q_values(obs).cpu().numpy()

    def act(self, obs: Any, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        if epsilon <= 0.0:
            return self.learner.greedy(obs)
        return self.learner.act(obs, epsilon, rng or np.random.default_rng())

    __call__ = act


def load_policy(run_dir: str | Path, device: str = "cpu", checkpoint: str = "latest") -> Policy:
    """The run's latest checkpoint, or ``checkpoint="best"``: the best periodic evaluation."""
    run_dir = Path(run_dir)
    cfg = saved_config(run_dir)
    if checkpoint == "best":
        model, step = Checkpointer(run_dir).load_best()
    else:
        model, _, state = Checkpointer.load(Checkpointer(run_dir).latest(), "cpu")
        step = int(state["counters"]["env_steps"])
    env = make_env(cfg.env, evaluation=True)
    try:
        learner = DQNLearner(env.observation_space, env.action_space, cfg.agent, cfg.network,
                             resolve_device(device))
    finally:
        env.close()
    try:
        learner.load_tensors({k: v.to(learner.device) for k, v in model.items()})
    except RuntimeError as exc:
        raise PixelpilotError(f"the {checkpoint} checkpoint does not fit the network in {run_dir}/config.yaml "
                              f"({str(exc).splitlines()[0]}); the run folder is inconsistent") from None
    learner.q.eval()
    return Policy(learner, cfg, step)


def bootstrap_ci(values: np.ndarray, level: float = 0.95, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan"), float("nan")
    if values.size == 1:
        return float(values[0]), float(values[0])
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(n, values.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def run_episodes(policy, cfg: RunConfig, episodes: int, seed: int, epsilon: float = 0.0) -> dict:
    """Play ``episodes`` episodes on the evaluation env, episode i seeded with ``seed + i``."""
    env = make_env(cfg.env, evaluation=True)
    rng = np.random.default_rng(seed)
    returns, lengths, actions, outcomes = [], [], [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            total, n, done, info = 0.0, 0, False, {}
            while not done:
                batch = ({k: v[None] for k, v in obs.items()} if isinstance(obs, dict) else obs[None])
                a = int(policy.act(batch, epsilon, rng)[0])
                actions.append(a)
                obs, r, term, trunc, info = env.step(a)
                total += float(r)
                n += 1
                done = term or trunc
            returns.append(total)
            lengths.append(n)
            outcomes.append(info)
    finally:
        env.close()
    r = np.array(returns)
    lo, hi = bootstrap_ci(r)
    n_actions = int(env.action_space.n)
    return {
        "episodes": episodes, "seed": seed, "epsilon": epsilon,
        "mean_return": float(r.mean()), "std_return": float(r.std()),
        "return_ci95": [lo, hi], "min_return": float(r.min()), "max_return": float(r.max()),
        "mean_length": float(np.mean(lengths)),
        "action_distribution": (np.bincount(actions, minlength=n_actions) / max(len(actions), 1)).tolist(),
        "returns": [float(x) for x in r],
        **outcome_rates(outcomes),
    }


def outcome_rates(final_infos: list[dict]) -> dict:
    """success_rate / collision_rate from the envs' final-step infos, where the env reports them."""
    out = {}
    for key, name in (("is_success", "success_rate"), ("collision", "collision_rate")):
        flags = [bool(info[key]) for info in final_infos if key in info]
        if flags and len(flags) == len(final_infos):
            out[name] = float(np.mean(flags))
    return out


def evaluate_run(run_dir: str | Path, episodes: int | None = None, seed: int | None = None,
                 epsilon: float | None = None, device: str = "cpu", write: bool = True,
                 checkpoint: str = "latest") -> dict:
    policy = load_policy(run_dir, device, checkpoint)
    cfg = policy.config
    metrics = run_episodes(policy, cfg, episodes or cfg.eval.episodes,
                           cfg.eval.seed if seed is None else seed,
                           cfg.agent.eval_epsilon if epsilon is None else epsilon)
    metrics.update(env_id=cfg.env.id, checkpoint_step=policy.step, checkpoint=checkpoint)
    if write:
        atomic_write_json(Path(run_dir) / "metrics.json", metrics)
    return metrics
