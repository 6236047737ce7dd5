"""Build vector envs from the config: gymnasium's Sync/Async vector envs, an env's native batch,
sub-envs in Ray actors (:mod:`pixelpilot.envs.ray_vector`), or a world's batch of torch tensors on a
device."""

from __future__ import annotations

import importlib
import os

import gymnasium as gym

from pixelpilot.config import EnvConfig
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs.envpool_vector import make_envpool
from pixelpilot.envs.ray_vector import RayVectorEnv
from pixelpilot.envs.wrappers import Wrapped, apply_wrappers, check_wrappers
from pixelpilot.worlds import TORCH_BATCHES

_MODES = {"sync": "sync", "async": "async", "native": "vector_entry_point", "ray": "ray", "torch": "torch",
          "envpool": "envpool"}


def env_kwargs(cfg: EnvConfig, evaluation: bool = False) -> dict:
    kwargs = {**cfg.kwargs, **(cfg.eval_kwargs if evaluation else {})}
    check_display(kwargs, "env.eval_kwargs" if evaluation and "render_mode" in cfg.eval_kwargs else "env.kwargs")
    return kwargs


def check_display(kwargs: dict, where: str) -> None:
    """``render_mode: human`` opens a window: on a machine without a display it would fail deep in
    pygame or GLFW once the env first renders; refused here, before any work."""
    if kwargs.get("render_mode") == "human" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise PixelpilotError(f"{where}.render_mode=human needs a display, and this machine has none (no DISPLAY "
                              "or WAYLAND_DISPLAY); remove it, or use render_mode=rgb_array")


def _known() -> str:
    return ", ".join(sorted(k for k in gym.registry if k.startswith("pixelpilot/")))


def register_ale(env_id: str) -> None:
    """Import ale-py for an ``ALE/`` id (importing it registers the games with gymnasium)."""
    if env_id.startswith("ALE/") and env_id not in gym.registry:
        try:
            importlib.import_module("ale_py")
        except ImportError:
            raise PixelpilotError(f"env.id={env_id!r} needs the ale-py package; pip install ale-py (or "
                                  "pip install 'pixelpilot[atari]')") from None


def make_env(cfg: EnvConfig, evaluation: bool = False, **extra) -> gym.Env:
    """One env of the run, wrapped by ``env.wrappers`` and its frames stacked (envs/wrappers.py)."""
    check_wrappers(cfg)
    register_ale(cfg.id)
    try:
        env = gym.make(cfg.id, **{**env_kwargs(cfg, evaluation), **extra})
    except gym.error.Error as exc:
        raise PixelpilotError(f"env.id: cannot make {cfg.id!r} ({exc}); use a gymnasium id or one of: "
                              f"{_known()}") from None
    except (TypeError, ValueError) as exc:
        raise PixelpilotError(f"env.kwargs: {cfg.id} rejects its arguments ({exc}); fix env.kwargs") from None
    return apply_wrappers(env, cfg, evaluation)


def torch_batch_entry(env_id: str) -> str:
    """"module:class" of the world's torch batch, or one line naming the worlds that have one."""
    if env_id not in TORCH_BATCHES:
        offered = ", ".join(sorted(TORCH_BATCHES)) or "none"
        raise PixelpilotError(f"env.vectorization=torch: {env_id!r} has no torch batch (worlds with one: {offered}); "
                              "use env.vectorization=native or sync")
    return TORCH_BATCHES[env_id]


def make_torch_batch(env_id: str, num_envs: int, device, kwargs: dict):
    """``env.vectorization: torch``: the world's batch of tensors on ``device`` (worlds.TORCH_BATCHES)."""
    module, _, name = torch_batch_entry(env_id).partition(":")
    return getattr(importlib.import_module(module), name)(num_envs, device=device, **kwargs)


def make_vector_env(cfg: EnvConfig, num_envs: int | None = None, evaluation: bool = False,
                    device=None) -> gym.vector.VectorEnv:
    """``device``: where a torch batch lives (``env.vectorization: torch``; default cpu)."""
    n = num_envs or cfg.num_envs
    mode = _MODES[cfg.vectorization]
    check_display(cfg.eval_kwargs, "env.eval_kwargs")  # training's envs come first: its evaluations' are checked too
    kwargs = env_kwargs(cfg, evaluation)
    check_wrappers(cfg)
    register_ale(cfg.id)
    if mode == "envpool":
        return _envpool_matching_eval(cfg, n)
    wrapped = bool(cfg.wrappers) or cfg.frame_stack > 1
    if wrapped and mode not in ("sync", "async"):
        raise PixelpilotError(f"env.wrappers and replay.frame_stack wrap gymnasium envs; env.vectorization="
                              f"{cfg.vectorization} builds its batch without them: use env.vectorization=sync or async")
    if wrapped:
        if mode == "async":  # a bad wrapper fails here in one line, not in a subprocess
            make_env(cfg, evaluation).close()
        kwargs = {**kwargs, "wrappers": [Wrapped(cfg, evaluation)]}
    try:
        if mode == "torch":
            return make_torch_batch(cfg.id, n, device or "cpu", kwargs)
        if mode == "ray":
            if cfg.id not in gym.registry and ":" not in cfg.id:
                raise gym.error.NameNotFound(f"Environment {cfg.id} doesn't exist.")
            return RayVectorEnv(cfg.id, n, cfg.ray_actors, kwargs, batch=cfg.ray_batch or "sync")
        if mode == "async":
            return gym.make_vec(cfg.id, num_envs=n, vectorization_mode="async",
                                vector_kwargs={"context": "spawn"}, **kwargs)
        return gym.make_vec(cfg.id, num_envs=n, vectorization_mode=mode, **kwargs)
    except gym.error.Error as exc:
        if mode == "vector_entry_point":
            raise PixelpilotError(f"env.vectorization=native: {cfg.id!r} has no natively batched version "
                                  f"({exc}); use env.vectorization=sync") from None
        raise PixelpilotError(f"env.id: cannot make {cfg.id!r} ({exc}); use a gymnasium id or one of: "
                              f"{_known()}") from None
    except (TypeError, ValueError) as exc:
        raise PixelpilotError(f"env.kwargs: {cfg.id} rejects its arguments ({exc}); fix env.kwargs") from None


def _envpool_matching_eval(cfg: EnvConfig, n: int) -> gym.vector.VectorEnv:
    """EnvPool's training batch, refused in one line where its frames are not the shape of the evaluation
    env's (gymnasium's game through env.wrappers): the evaluated network would not fit them."""
    envs = make_envpool(cfg, n)
    ev = make_env(cfg, evaluation=True)
    try:
        if (ev.observation_space.shape, ev.observation_space.dtype, ev.action_space) != (
                envs.single_observation_space.shape, envs.single_observation_space.dtype, envs.single_action_space):
            raise PixelpilotError(
                f"env.vectorization=envpool: EnvPool's frames {envs.single_observation_space} and actions "
                f"{envs.single_action_space} differ from the evaluation env's {ev.observation_space} and "
                f"{ev.action_space} (env.wrappers); make env.wrappers preprocess as env.envpool_kwargs does")
    finally:
        ev.close()
    return envs


def autoreset_mode(envs: gym.vector.VectorEnv) -> str:
    """'next_step' (gymnasium's default) or 'same_step'."""
    mode = envs.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
    if not isinstance(mode, gym.vector.AutoresetMode):
        try:
            mode = gym.vector.AutoresetMode(mode)
        except ValueError:
            mode = None
    mode = {gym.vector.AutoresetMode.NEXT_STEP: "next_step", gym.vector.AutoresetMode.SAME_STEP: "same_step"}.get(mode)
    if mode is None:
        raise PixelpilotError(f"vector env autoreset mode {mode!r} is not supported; use NEXT_STEP or SAME_STEP")
    return mode
