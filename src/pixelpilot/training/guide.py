"""Exploration guided by a world's scripted policy (the config's ``guide:`` section).

A world names the scripted policies it offers in its env metadata, ``metadata["pixelpilot.guides"] =
{name: "module:factory"}`` (string entry points, as gymnasium's registry: nothing is imported until a
run asks for one); ``factory(vector_env)`` returns a function that gives the guide's action for every
sub-env of that vector env in its current state (it may read the world's ground truth: the guide is
a teacher at training time, never part of the agent that is evaluated or exported).

Each env step, every sub-env follows the guide with probability :meth:`Guide.fraction`, a linear
anneal; the transitions go into the replay like any other, so an off-policy learner learns from the
guide's choices and from its own.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np
import torch

from pixelpilot.agents.schedules import linear_schedule
from pixelpilot.config import GuideConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import GUIDES_KEY


def _load(entry: str) -> Callable:
    module, _, attr = entry.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise PixelpilotError(f"guide entry point {entry!r} does not load ({exc}); fix the env's "
                              f"metadata[{GUIDES_KEY!r}]") from None


class Guide:
    def __init__(self, cfg: GuideConfig, envs, env_id: str = "the env"):
        self.cfg = cfg
        offered = dict((getattr(envs, "metadata", None) or {}).get(GUIDES_KEY) or {})
        if cfg.policy not in offered:
            names = ", ".join(sorted(offered)) or "none"
            raise PixelpilotError(f"guide.policy={cfg.policy!r}: {env_id} offers no such scripted policy "
                                  f"(it offers: {names}); pick one of those or remove the guide section")
        self.actions_fn = _load(offered[cfg.policy])(envs)
        self.num_envs = int(envs.num_envs)

    def fraction(self, env_steps: int) -> float:
        c = self.cfg
        return float(linear_schedule(c.initial_fraction, c.final_fraction, c.fraction_steps, env_steps))

    def apply(self, actions: np.ndarray, env_steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``actions`` with each sub-env's replaced by the guide's with probability fraction(env_steps);
        returns (actions, a bool mask of the replaced ones). The guide is only asked when one is drawn."""
        p = self.fraction(env_steps)
        if isinstance(actions, torch.Tensor):
            return self._apply_tensor(actions, p)
        take = np.zeros(self.num_envs, dtype=bool)
        if p <= 0.0:
            return actions, take
        take = rng.random(self.num_envs) < p
        if not take.any():
            return actions, take
        guided = np.asarray(self.actions_fn(), dtype=np.asarray(actions).dtype).reshape(self.num_envs)
        out = np.array(actions, copy=True)
        out[take] = guided[take]
        return out, take

    def _apply_tensor(self, actions: torch.Tensor, p: float) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`apply` for a device batch: the draw with torch's generator on the actions' device,
        the guide's actions (a tensor there) asked every step, so nothing waits on the host."""
        if p <= 0.0:
            return actions, torch.zeros(self.num_envs, dtype=torch.bool, device=actions.device)
        take = torch.rand(self.num_envs, device=actions.device) < p
        guided = torch.as_tensor(self.actions_fn(), device=actions.device).to(actions.dtype).view(self.num_envs)
        return torch.where(take, guided, actions), take


def apply_guide(guide: Guide | None, actions, env_steps: int, rng: np.random.Generator):
    """(actions, flags): :meth:`Guide.apply` where the run has a guide; the actions as they are and no
    flags where it has none."""
    return (actions, None) if guide is None else guide.apply(actions, env_steps, rng)


__all__ = ["Guide", "apply_guide"]
