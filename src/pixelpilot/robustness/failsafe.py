"""A fail-safe taught in training: when an augmentation has blanked every sensor, the rig rests.

Paper 004's finding (a) is that its agent stops when a DoS attack leaves it no data. Nothing in a
DQN's reward makes that so: a road that was free a moment ago is usually still free, so a policy
that has seen blank readings while driving on learns to drive on (issue 43 measured ours doing so at
32 km/h under 100 % DoS). What a careful engineer builds into a controller is a rule: no data, no
motion. This module makes the rule part of what the agent learns, the way the car's AEB is
(``shield:``): on a training step whose reading a whole-state DoS augmentation blanked
(``defense.augment``), :class:`FailSafeVectorEnv` executes ``defense.fail_safe_action`` (the
rig's rest: the car's brake) instead of the agent's action, and reports the step as an override on
the world's shield keys (``metadata["pixelpilot.shield"]``), so the collector stores the executed
action and, with ``shield.margin``, counts it as a demonstration for the margin loss: Q(brake) is
pushed above the agent's other actions on blank readings. Only training envs are wrapped; no
evaluation or attack ever sees the rule, so what is measured under attack is what the network learnt.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import ShieldInfo, declared_shield
from pixelpilot.envs.make import autoreset_mode
from pixelpilot.robustness.vector import AttackedVectorEnv

FAIL_SAFE_KEY = "fail_safe"   # info: this step's action was the fail-safe's


def blanking_layers(envs: gym.vector.VectorEnv) -> list[AttackedVectorEnv]:
    """The attack layers around ``envs`` (outermost first) that blank the whole state: DoS without ``sensor=``."""
    found, env = [], envs
    while isinstance(env, gym.vector.VectorWrapper):
        if isinstance(env, AttackedVectorEnv) and env.attack.kind == "dos" and env.attack.sensor is None:
            found.append(env)
        env = env.env
    return found


class FailSafeVectorEnv(gym.vector.VectorWrapper):
    """``envs`` (attack-augmented) whose sub-envs execute ``action`` on every step whose reading a
    whole-state DoS layer blanked, reported on the world's shield keys (see the module docstring)."""

    def __init__(self, envs: gym.vector.VectorEnv, action: int):
        super().__init__(envs)
        self.layers = blanking_layers(envs)
        if not self.layers:
            raise PixelpilotError("defense.fail_safe_action: no augmentation blanks the whole state; add a DoS "
                                  "without sensor= to defense.augment (e.g. defend --defense augment:dos)")
        n = getattr(envs.single_action_space, "n", None)
        if n is None or not 0 <= int(action) < int(n):
            raise PixelpilotError(f"defense.fail_safe_action={action}: the env has actions 0-{int(n or 1) - 1}; "
                                  "give the index of the action that holds the rig still (the car's brake: 0)")
        keys = declared_shield(envs)
        if keys is None:
            raise PixelpilotError("defense.fail_safe_action: the world declares no shield keys to report the "
                                  "override on (metadata['pixelpilot.shield']); remove fail_safe_action")
        self.action, self.keys = int(action), keys
        self.mode = autoreset_mode(envs)
        self.blind = np.zeros(self.num_envs, bool)      # the reading last returned was blanked
        self.resetting = np.zeros(self.num_envs, bool)  # NEXT_STEP: the next step only resets these

    def _blinded(self) -> np.ndarray:
        return np.array([any(layer.states[i].active for layer in self.layers) for i in range(self.num_envs)])

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.blind, self.resetting[:] = self._blinded(), False
        return obs, info

    def step(self, actions):
        agent = np.asarray(actions)
        over = self.blind & ~self.resetting
        executed = np.where(over, self.action, agent).astype(agent.dtype)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        report(info, self.keys, over, agent, executed)
        done = np.asarray(terminated) | np.asarray(truncated)
        self.resetting = done if self.mode == "next_step" else np.zeros(self.num_envs, bool)
        self.blind = self._blinded()
        return obs, reward, terminated, truncated, info


def _values(info: dict, key: str, default: Any, n: int) -> np.ndarray:
    if key not in info:
        return np.full(n, default)
    has = np.asarray(info.get(f"_{key}", np.ones(n, bool)), bool)
    return np.where(has, np.asarray(info[key]), default)


def report(info: dict, keys: ShieldInfo, over: np.ndarray, agent: np.ndarray, sent: np.ndarray) -> None:
    """Mark the fail-safe's overrides in a vector step's ``info``: intervened, the agent's own action (what
    it chose on the blank reading), and the executed one (the world's report where it gives one: the
    action ``sent`` to it, or its own shield's where that overrode it too)."""
    n = len(sent)
    executed = _values(info, keys.executed_action, -1, n)
    executed = np.where(executed >= 0, executed, sent)
    fields = {keys.intervened: _values(info, keys.intervened, False, n).astype(bool) | over,
              keys.agent_action: np.where(over, agent, _values(info, keys.agent_action, -1, n)),
              keys.executed_action: executed, FAIL_SAFE_KEY: over}
    for key, value in fields.items():
        info[key], info[f"_{key}"] = value, np.ones(n, bool)


__all__ = ["FAIL_SAFE_KEY", "FailSafeVectorEnv", "blanking_layers", "report"]
