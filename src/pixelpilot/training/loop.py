"""The training entry: ``train(cfg, run_dir, hooks=...) -> TrainResult``.

It checks what the config asks of the hooks, locks the run folder and decides where the run starts
(training/services.py), builds the training envs, and hands them to the loop that ``agent.algo``
names in :data:`LOOPS`: :func:`~pixelpilot.training.dqn.train_dqn` or
:func:`~pixelpilot.training.pqn.train_pqn`. Defenses, dreams and other plug-ins come in as
:class:`~pixelpilot.training.hooks.TrainHooks`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import torch

from pixelpilot.agents.dqn import resolve_device
from pixelpilot.config import SECTIONS, RunConfig, code_modules
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.trust import trust_modules
from pixelpilot.envs import make_vector_env
from pixelpilot.envs.make import torch_batch_entry
from pixelpilot.runs.start import auto_threads, seed_everything
from pixelpilot.training.dqn import train_dqn
from pixelpilot.training.hooks import NO_HOOKS, TrainHooks
from pixelpilot.training.pqn import train_pqn
from pixelpilot.training.services import RunServices, TrainResult, open_run

# agent.algo -> the loop that trains it
LOOPS: dict[str, Callable[[RunServices, gym.vector.VectorEnv], TrainResult]] = {"dqn": train_dqn, "pqn": train_pqn}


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
    with open_run(cfg, run_dir, resume, quiet, hooks, device) as run:
        trust_modules([m for _, m in code_modules(cfg)])  # the run this process trains is its own (core.trust)
        torch.set_num_threads(cfg.train.torch_threads or auto_threads())
        seed_everything(cfg.train.seed)
        envs = make_vector_env(cfg.env, device=device)
        try:
            if hooks.wrap_env is not None:
                envs = hooks.wrap_env(envs)  # training envs only: evaluations build their own
            return LOOPS[cfg.agent.algo](run, envs)
        finally:
            envs.close()


__all__ = ["LOOPS", "TrainResult", "check_device_batch", "train"]
