"""A trained run's greedy policy: its Q-network loaded from a checkpoint, with the run's config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pixelpilot.agents.dqn import DQNLearner, resolve_device
from pixelpilot.config import RunConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.symmetry import declared_action_table
from pixelpilot.envs import make_env
from pixelpilot.runs.checkpoints import Checkpointer, saved_config


@dataclass
class Policy:
    """A trained Q-network with the config it was trained with."""

    learner: DQNLearner
    config: RunConfig
    step: int

    @property
    def network(self) -> torch.nn.Module:
        """The network the actions come from (the Q-network, or its symmetry average)."""
        return self.learner.acting_q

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
        if cfg.agent.symmetry_average:
            learner.average_over_symmetries(declared_action_table(env, "agent.symmetry_average", cfg.env.id))
    finally:
        env.close()
    try:
        learner.load_tensors({k: v.to(learner.device) for k, v in model.items()})
    except RuntimeError as exc:
        raise PixelpilotError(f"the {checkpoint} checkpoint does not fit the network in {run_dir}/config.yaml "
                              f"({str(exc).splitlines()[0]}); the run folder is inconsistent") from None
    learner.q.eval()
    return Policy(learner, cfg, step)


__all__ = ["Policy", "load_policy"]
