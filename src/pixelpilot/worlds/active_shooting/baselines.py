"""Baselines for the active-shooting world that read the env's ground truth (no learner code).

* :func:`stay_policy`: always "stay", paper Table 2's baseline (its error is the start error).
* :class:`ScriptedController`: knows the face pose (an upper bound for an agent that sees pixels).
  Each step it tries the 9 actions on the paper's kinematics and takes the one whose next pose has the
  lowest ``d + angle_weight * theta`` (eq. 2-3), choosing "stay" once inside d1 and theta1 so that it
  collects r_s as the paper's trained agent does. Moves that would end the episode are never taken.
* :func:`run_episode` plays one episode of a policy ``f(ground_truth) -> action`` on a single env.
* :func:`scripted_guide`: the scripted controller as a training guide (env metadata
  ``pixelpilot.guides``, the config's ``guide: {policy: scripted}``), for every sub-env of a vector env.
* :class:`GroundTruthPolicy` wraps such a policy as ``obs -> actions`` for rollout code that only
  passes observations: it reads the ground truth from the env it was given (a single env, the
  native batch, or gymnasium's SyncVectorEnv of single envs).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.active_shooting.kinematics import STAY, apply_action, errors, face_in_frame
from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig
from pixelpilot.worlds.active_shooting.world import GroundTruth


def stay_policy(truth: GroundTruth) -> int:
    return STAY


class ScriptedController:
    """Greedy one-step geometric controller over the 9 actions (see the module docstring)."""

    def __init__(self, settings: ActiveShootingConfig, angle_weight: float = 0.5, margin: float = 0.8):
        self.s = settings
        self.angle_weight = float(angle_weight)
        # Aim inside the zone, not at its edge: a pose with d just under d1 may leave it on a
        # later rounding; ``margin`` < 1 scales d1 and theta1 for the decision to stay.
        self.margin = float(margin)

    def __call__(self, truth: GroundTruth) -> int:
        s = self.s
        d, theta = errors(truth.position, truth.yaw, truth.face, truth.target)
        if d < s.d1 * self.margin and theta < s.theta1 * self.margin:
            return STAY
        best, best_cost = STAY, np.inf
        for a in range(9):
            if a == STAY:
                continue
            pos, yaw = apply_action(truth.position, truth.yaw, a, s)
            d2, th2 = errors(pos, yaw, truth.face, truth.target)
            if d2 > s.d2 or th2 > s.theta2 or not face_in_frame(pos, yaw, truth.face, s.fovy):
                continue
            cost = d2 + self.angle_weight * th2
            if cost < best_cost - 1e-12:
                best, best_cost = a, cost
        if best_cost >= d + self.angle_weight * theta and d < s.d1 and theta < s.theta1:
            return STAY  # inside the zone and no move improves: hold the shot
        return best


def ground_truths(env) -> list[GroundTruth]:
    """The ground truth of every sub-env of ``env`` (one entry for a single env)."""
    if hasattr(env, "num_envs") and hasattr(env, "envs"):            # SyncVectorEnv of single envs
        return [e.unwrapped.ground_truth() for e in env.envs]
    base = getattr(env, "unwrapped", env)
    if hasattr(base, "num_envs") and hasattr(base, "world"):          # ActiveShootingVectorEnv
        return [base.ground_truth(i) for i in range(base.num_envs)]
    return [base.ground_truth()]


class GroundTruthPolicy:
    """``obs -> action(s)`` from a ground-truth policy and the env it acts in (observations unused)."""

    def __init__(self, env, policy: Callable[[GroundTruth], int]):
        self.env, self.policy = env, policy
        self.batched = hasattr(env, "num_envs")

    def __call__(self, obs=None, *args, **kwargs):
        actions = [self.policy(t) for t in ground_truths(self.env)]
        return np.asarray(actions, dtype=np.int64) if self.batched else actions[0]


def scripted_guide(envs) -> Callable[[], np.ndarray]:
    """Guide factory (pixelpilot.training.guide): the scripted controller's action for every sub-env of
    ``envs`` (the native batch or a SyncVectorEnv of single envs), read from their ground truth."""
    base = getattr(envs, "unwrapped", envs)
    if hasattr(base, "settings"):
        settings = base.settings
    elif hasattr(base, "envs"):
        settings = base.envs[0].unwrapped.settings
    else:
        raise PixelpilotError("the scripted guide reads each sub-env's ground truth; use env.vectorization "
                              "native or sync")
    policy = GroundTruthPolicy(base, ScriptedController(settings))
    return lambda: np.asarray(policy(), dtype=np.int64).reshape(-1)


def run_episode(env, policy: Callable[[GroundTruth], int], seed: int | None = None,
                options: dict | None = None) -> dict:
    """One episode of ``policy`` on a single ``ActiveShootingEnv``; returns its return, length and
    final infos (distance_error, angle_error, is_success, collision, person)."""
    base = env.unwrapped
    _, info = env.reset(seed=seed, options=options)
    total, steps, any_collision = 0.0, 0, False
    while True:
        _, r, terminated, truncated, info = env.step(policy(base.ground_truth()))
        total += float(r)
        steps += 1
        any_collision |= bool(info["collision"])
        if terminated or truncated:
            break
    return {"return": total, "length": steps, "terminated": bool(terminated),
            "distance_error": info["distance_error"], "angle_error": info["angle_error"],
            "is_success": bool(info["is_success"]), "collision": any_collision, "person": info["person"]}


__all__ = ["GroundTruthPolicy", "ScriptedController", "ground_truths", "run_episode", "scripted_guide", "stay_policy"]
