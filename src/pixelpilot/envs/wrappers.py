"""``env.wrappers``: gymnasium wrappers named in the config, applied in order to every env a run makes.

Each entry is a ``module:Class`` path with keyword arguments. After the list, ``replay.frame_stack``
stacks the frames (gymnasium's FrameStackObservation on axis 0; the replay stores each frame once),
so a list that stacks frames itself is refused. Entries marked ``train_only`` (reward clipping, a
lost life ending an "episode") are left out of evaluation envs, which play whole games with the
game's own rewards; a wrapper that ends episodes at a lost life must be marked so.

Every problem is one line naming the entry and the fix: a path that does not import, a class that is
not a gymnasium wrapper, kwargs it rejects, or an observation the networks cannot take.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.config import EnvConfig, WrapperConfig
from pixelpilot.core.errors import PixelpilotError

# Wrapper classes that stack frames: replay.frame_stack does that once, storing each frame once.
_STACKERS = (gym.wrappers.FrameStackObservation,)
# kwargs that make a wrapper end an episode at a lost life (gymnasium's AtariPreprocessing)
_LIFE_LOSS_KWARGS = ("terminal_on_life_loss",)


def _where(i: int, spec: WrapperConfig) -> str:
    return f"env.wrappers[{i}] ({spec.name})"


def wrapper_class(i: int, spec: WrapperConfig) -> type[gym.Wrapper]:
    """The class ``spec.name`` names, or one line saying why it cannot wrap an env."""
    module, _, attr = spec.name.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise PixelpilotError(f"{_where(i, spec)}: cannot import {module!r} ({exc}); give an importable "
                              "'module:Class', e.g. gymnasium.wrappers:AtariPreprocessing") from None
    except AttributeError:
        raise PixelpilotError(f"{_where(i, spec)}: {module!r} has no {attr!r}; check the class name") from None
    if not (isinstance(cls, type) and issubclass(cls, gym.Wrapper)):
        raise PixelpilotError(f"{_where(i, spec)}: {attr!r} is not a gymnasium.Wrapper subclass; name a wrapper class")
    if issubclass(cls, _STACKERS) or "framestack" in attr.lower():
        raise PixelpilotError(f"{_where(i, spec)} stacks frames, and replay.frame_stack stacks them as well (storing "
                              "each frame once); remove it and set replay.frame_stack to the stack size")
    life_loss = getattr(cls, "ends_episode_at_life_loss", False) or any(
        spec.kwargs.get(k) for k in _LIFE_LOSS_KWARGS)
    if life_loss and not spec.train_only:
        raise PixelpilotError(f"{_where(i, spec)} ends an episode at each lost life; mark it train_only: true so "
                              "evaluations and reported returns are whole games")
    return cls


def check_wrappers(cfg: EnvConfig) -> None:
    """Import every entry of ``env.wrappers`` (one line on the first bad one), before any env is made."""
    for i, spec in enumerate(cfg.wrappers):
        wrapper_class(i, spec)


def _check_box(name: str, space: gym.Space) -> None:
    where = f"env.wrappers: the observation{f' {name!r}' if name else ''}"
    if not isinstance(space, gym.spaces.Box):
        raise PixelpilotError(f"{where} is {space}, which the networks cannot take; end the list with a wrapper "
                              "that gives a Box (uint8 CHW images or float vectors)")
    shape = tuple(space.shape)
    if len(shape) >= 2 and space.dtype != np.uint8:
        raise PixelpilotError(f"{where} is a {space.dtype} image {shape}; pixels stay uint8 until the network "
                              "(which divides by 255): drop the scaling (e.g. AtariPreprocessing scale_obs: false)")
    if space.dtype == np.uint8 and len(shape) == 2:
        raise PixelpilotError(f"{where} is a {shape} image without a channel axis; set replay.frame_stack (it "
                              "stacks frames on axis 0, e.g. 4) or keep a channel axis first")
    if space.dtype == np.uint8 and len(shape) == 3 and shape[-1] in (1, 3, 4) and shape[0] > 4:
        raise PixelpilotError(f"{where} {shape} is channels-last; the networks take CHW: use grayscale without a "
                              "new axis and replay.frame_stack, or a wrapper that moves channels first")


def check_spaces(env: gym.Env) -> None:
    """One line where the wrapped env's spaces are not what a Q-network takes."""
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise PixelpilotError(f"env.wrappers: the action space became {env.action_space}; the learners need a "
                              "Discrete one: drop the wrapper that changes it")
    space = env.observation_space
    spaces = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"": space}
    for name, sub in spaces.items():
        _check_box(name, sub)


def _stack(env: gym.Env, k: int) -> gym.Env:
    return gym.wrappers.FrameStackObservation(env, k)


def apply_wrappers(env: gym.Env, cfg: EnvConfig, evaluation: bool = False) -> gym.Env:
    """``env`` wrapped by ``env.wrappers`` (``train_only`` ones left out of evaluation envs), then its
    frames stacked ``replay.frame_stack`` deep."""
    if not cfg.wrappers and cfg.frame_stack == 1:
        return env
    for i, spec in enumerate(cfg.wrappers):
        if evaluation and spec.train_only:
            continue
        cls = wrapper_class(i, spec)
        try:
            env = cls(env, **spec.kwargs)
        except (TypeError, ValueError, AssertionError, gym.error.Error) as exc:
            env.close()
            msg = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
            raise PixelpilotError(f"{_where(i, spec)} rejects its kwargs {spec.kwargs} ({msg}); fix "
                                  f"env.wrappers[{i}].kwargs") from None
    if cfg.frame_stack > 1:
        env = _stack(env, cfg.frame_stack)
    try:
        check_spaces(env)
    except PixelpilotError:
        env.close()
        raise
    return env


def applied(cfg: EnvConfig, evaluation: bool = True) -> list[dict[str, Any]]:
    """The wrappers an env of ``cfg`` gets, in order, frame stacking included (export metadata)."""
    out: list[dict[str, Any]] = [{"name": w.name, "kwargs": w.kwargs} for w in cfg.wrappers
                                 if not (evaluation and w.train_only)]
    if cfg.frame_stack > 1:
        out.append({"name": "gymnasium.wrappers:FrameStackObservation", "kwargs": {"stack_size": cfg.frame_stack}})
    return out


class Wrapped:
    """A picklable ``env -> wrapped env`` for gymnasium's vector envs (async ones pickle it)."""

    def __init__(self, cfg: EnvConfig, evaluation: bool = False):
        self.cfg, self.evaluation = cfg, evaluation

    def __call__(self, env: gym.Env) -> gym.Env:
        return apply_wrappers(env, self.cfg, self.evaluation)


__all__ = ["Wrapped", "applied", "apply_wrappers", "check_spaces", "check_wrappers", "wrapper_class"]
