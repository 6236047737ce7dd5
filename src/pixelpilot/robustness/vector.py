"""An attack on every sub-env of a vector env (native batches, Sync or Async), e.g. for training
with attack augmentation.

``AttackedVectorEnv(envs, spec)`` keeps one attack state per sub-env (the same classes as the
single-env wrappers, so the same spec means the same thing) and follows the vector env's autoreset
mode: with NEXT_STEP the step after an episode ends returns the new episode's first reading (and
ignores its action); with SAME_STEP the finished episode's true last reading in
``info["final_obs"]`` is attacked with the old episode's state before the new one begins. Sub-env i
of ``reset(seed=s)`` is seeded ``s + i``, as gymnasium seeds the sub-envs, so sub-env i sees the
attack that a single env reset with ``s + i`` sees. ``info["attack_active"]`` is a bool array.
Adversarial specs perturb all attacked rows of a step in one batched gradient pass.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.core import batch as B
from pixelpilot.core.seeding import vector_seeds
from pixelpilot.robustness.spec import AttackSpec, parse_attack
from pixelpilot.robustness.wrappers import make_attacked_env
from pixelpilot.envs.make import autoreset_mode
from pixelpilot.robustness.adversarial import make_attacker


class _Spaces(gym.Env):
    """An env that only has spaces: the carrier of one sub-env's attack state."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):  # pragma: no cover - never stepped
        raise NotImplementedError

    def step(self, action):  # pragma: no cover
        raise NotImplementedError


_row, _set_row = B.row, B.put


def _copy(batch: Any) -> Any:
    return B.map_obs(lambda v: np.array(v, copy=True), batch)


_seeds = vector_seeds


class AttackedVectorEnv(gym.vector.VectorWrapper):
    def __init__(self, envs: gym.vector.VectorEnv, spec: AttackSpec | str, policy=None, attacker=None):
        super().__init__(envs)
        self.attack = parse_attack(spec)
        single_obs, single_act = envs.single_observation_space, envs.single_action_space
        if self.attack.adversarial and attacker is None:
            attacker = make_attacker(self.attack, policy, single_obs)
        self.attacker = attacker
        self.states = [
            make_attacked_env(_Spaces(single_obs, single_act), self.attack, attacker=attacker, defer=True)
            for _ in range(self.num_envs)
        ]
        self.mode = autoreset_mode(envs)
        self._done = np.zeros(self.num_envs, dtype=bool)

    @property
    def on_actions(self) -> bool:
        return self.attack.channel == "action"

    def _attack_rows(self, obs: Any, rows) -> tuple[Any, np.ndarray]:
        """Attack the readings of ``rows`` (each with its sub-env's state); other rows untouched."""
        out = _copy(obs)
        active = np.zeros(self.num_envs, dtype=bool)
        if self.on_actions:
            return out, active
        for i in rows:
            _set_row(out, i, self.states[i].attack_reading(_row(obs, i)))
            active[i] = self.states[i].active
        if self.attacker is not None and active.any():
            idx = np.flatnonzero(active)
            adv = self.attacker(B.take(out, idx))
            B.put(out, idx, adv)
        return out, active

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        for st, s in zip(self.states, _seeds(seed, self.num_envs)):
            st.begin(s)
        obs, active = self._attack_rows(obs, range(self.num_envs))
        self._done[:] = False
        info["attack_active"] = active
        return obs, info

    def step(self, actions):
        actions = np.asarray(actions)
        hit = np.zeros(self.num_envs, dtype=bool)
        resetting = self._done if self.mode == "next_step" else np.zeros(self.num_envs, dtype=bool)
        if self.on_actions:
            applied = actions.copy()
            for i, st in enumerate(self.states):
                if resetting[i]:
                    continue  # this step resets sub-env i and ignores its action
                applied[i], hit[i] = st.transmit(int(actions[i]))
            actions = applied
        obs, reward, terminated, truncated, info = self.env.step(actions)
        done = np.asarray(terminated) | np.asarray(truncated)
        for i in np.flatnonzero(resetting):
            self.states[i].begin(None)
        if self.mode == "same_step" and done.any() and not self.on_actions and "final_obs" in info:
            final = info["final_obs"]
            has = info.get("_final_obs", done)
            for i in np.flatnonzero(has):
                info["final_obs"][i] = self.states[i].attack_reading(final[i])
                if self.attacker is not None and self.states[i].active:
                    info["final_obs"][i] = B.row(self.attacker(B.expand(info["final_obs"][i])), 0)
        if self.mode == "same_step":
            for i in np.flatnonzero(done):
                self.states[i].begin(None)
        obs, active = self._attack_rows(obs, range(self.num_envs))
        self._done = done
        info["attack_active"] = active | hit
        if self.on_actions:
            info["applied_action"] = actions
        return obs, reward, terminated, truncated, info


def make_attacked_vector_env(
    envs: gym.vector.VectorEnv, spec: AttackSpec | str, policy=None, attacker=None
) -> AttackedVectorEnv:
    """``envs`` with the attack ``spec`` on every sub-env (see the module docstring)."""
    return AttackedVectorEnv(envs, spec, policy=policy, attacker=attacker)


__all__ = ["AttackedVectorEnv", "make_attacked_vector_env"]
