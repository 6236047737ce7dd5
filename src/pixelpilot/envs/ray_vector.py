"""``env.vectorization: ray``: sub-envs (or a world's native batches) stepped in Ray actors.

Render-bound worlds (MuJoCo) spend their step in the renderer, which one Python process runs on one
core. :class:`RayVectorEnv` splits the ``num_envs`` envs into ``env.ray_actors`` contiguous shards;
each shard is one Ray actor (a process, on this machine or on any node of a cluster) that holds a
gymnasium ``SyncVectorEnv`` of its envs (``env.ray_batch: sync``) or the world's native batch
(``native``). The learner stays in the driver: one ``step`` sends every actor its slice of the
actions, the actors step at the same time, and the driver concatenates observations, rewards,
terminations, truncations and infos in env order.

Same envs, same frames as ``sync``: env ``i`` is built with the same kwargs and, for
``reset(seed=s)``, seeded ``s + i`` (an actor whose shard starts at env ``o`` resets with ``s + o``);
autoreset is each shard's own (gymnasium's next-step mode, per env), so it is the same per env as in
one ``SyncVectorEnv``. Infos are merged into the layout gymnasium's vector envs use (one array per
key over all envs, with its ``_key`` mask); a key only some shards report is zero (or ``None``) and
masked off elsewhere, as ``SyncVectorEnv._add_info`` leaves it.

Ray is imported only when such an env is built (``import pixelpilot`` does not import it). Without a
running Ray, the env starts one (``ray.init()``: ``RAY_ADDRESS`` if set, else a local instance) and
shuts it down on ``close``; inside a Ray job (a sweep trial) it uses that job's cluster.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space, create_empty_array

from pixelpilot.core.errors import PixelpilotError

# Ray starts its workers at niceness 15; on a shared machine they then render (or train) at a fraction
# of the driver's priority, which made 2 actors slower than sync in our first measurements. 0: the
# same priority as the process that starts Ray.
SYSTEM_CONFIG = {"worker_niceness": 0}
START_TIMEOUT_S = 300  # actors that cannot be placed (CPUs taken) fail with one line instead of hanging


class EnvShard:
    """One actor's envs: built, reset and stepped in the actor's process."""

    def __init__(self, env_id: str, num_envs: int, kwargs: dict, batch: str):
        # deferred: registers the pixelpilot/* ids (and picks MuJoCo's GL backend) in the actor's process
        import pixelpilot.core.gl  # noqa: F401
        # deferred: see above
        import pixelpilot.worlds  # noqa: F401

        mode = "vector_entry_point" if batch == "native" else "sync"
        self.envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode, **kwargs)

    def spaces(self) -> tuple:
        e = self.envs
        mode = e.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        return e.single_observation_space, e.single_action_space, {**e.metadata, "autoreset_mode": str(
            getattr(mode, "value", mode))}, getattr(e, "render_mode", None)

    def reset(self, seed, options):
        return self.envs.reset(seed=seed, options=options)

    def step(self, actions):
        return self.envs.step(actions)

    def call(self, name: str, *args, **kwargs):
        return self.envs.call(name, *args, **kwargs)

    def get_attr(self, name: str):
        return self.envs.get_attr(name)

    def close(self) -> None:
        self.envs.close()


def shard_sizes(num_envs: int, actors: int) -> list[int]:
    """Contiguous shards as equal as they can be: 5 envs on 2 actors -> [3, 2]."""
    return [num_envs // actors + (k < num_envs % actors) for k in range(actors)]


def merge_infos(parts: list[tuple[int, dict]], num_envs: int) -> dict:
    """Vector infos of shards (each with its first env's index) -> one vector info over all envs."""
    out: dict[str, Any] = {}
    for offset, info in parts:
        for key, value in info.items():
            if isinstance(value, dict):
                continue
            n = len(value)
            if key not in out:
                if value.dtype == object:
                    out[key] = np.full((num_envs, *value.shape[1:]), None, dtype=object)
                else:
                    out[key] = np.zeros((num_envs, *value.shape[1:]), dtype=value.dtype)
            out[key][offset:offset + n] = value
    nested = {k for _, info in parts for k, v in info.items() if isinstance(v, dict)}
    for key in sorted(nested):
        out[key] = merge_infos([(o, info[key]) for o, info in parts if isinstance(info.get(key), dict)], num_envs)
    return out


def _ray():
    try:
        import ray  # slow to import (about a second): only where this env is built
    except ImportError:
        raise PixelpilotError("env.vectorization=ray needs Ray: pip install 'ray[tune]' (or pixelpilot[ray]), "
                              "or use env.vectorization=sync/async") from None
    return ray


def _concat(space: gym.Space, parts: list) -> Any:
    """Shards' batched observations -> one batch (a new array: nothing aliases Ray's read-only buffers)."""
    if isinstance(space, gym.spaces.Dict):
        return {k: _concat(space[k], [p[k] for p in parts]) for k in space.keys()}
    return np.concatenate([np.asarray(p) for p in parts], axis=0)


class RayVectorEnv(gym.vector.VectorEnv):
    """A gymnasium VectorEnv whose sub-envs step in ``actors`` Ray actors (see the module docstring)."""

    def __init__(self, env_id: str, num_envs: int, actors: int | None = None, kwargs: dict | None = None,
                 batch: str = "sync", actor_cpus: float = 1.0):
        if actors is not None and not 1 <= actors <= num_envs:
            raise PixelpilotError(f"env.ray_actors {actors}: need 1 to env.num_envs ({num_envs}) actors, each "
                                  "holding at least one env; lower env.ray_actors or raise env.num_envs")
        ray = self._ray = _ray()
        self._owns_ray = not ray.is_initialized()
        if self._owns_ray:
            ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False,
                     _system_config=SYSTEM_CONFIG)
        if actors is None:  # one per CPU of the cluster (this machine's, locally), at most one per env
            actors = max(1, min(num_envs, int(ray.cluster_resources().get("CPU", 1) // max(actor_cpus, 1e-9))))
        self._closed_actors = False
        self.actors = []
        self.sizes = shard_sizes(num_envs, actors)
        self.offsets = [int(o) for o in np.cumsum([0, *self.sizes[:-1]])]
        total = ray.cluster_resources().get("CPU", 0)
        if actors * actor_cpus > total:  # the actors would wait for CPUs forever
            raise PixelpilotError(f"env.ray_actors={actors}: the actors need {actors * actor_cpus:g} CPUs and the "
                                  f"Ray cluster has {total:g}; lower env.ray_actors or add nodes")
        remote = ray.remote(num_cpus=actor_cpus)(EnvShard)
        self.actors = [remote.remote(env_id, n, dict(kwargs or {}), batch) for n in self.sizes]
        try:
            spaces = ray.get([a.spaces.remote() for a in self.actors], timeout=START_TIMEOUT_S)
        except ray.exceptions.GetTimeoutError:
            self.close()
            raise PixelpilotError(f"env.vectorization=ray: {actors} env actors did not start within "
                                  f"{START_TIMEOUT_S} s (the cluster's CPUs are taken by other work); free CPUs "
                                  "or lower env.ray_actors") from None
        except ray.exceptions.RayActorError as exc:
            self.close()
            cause = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else type(exc).__name__
            raise PixelpilotError(f"env.vectorization=ray: the env actors of {env_id!r} did not start ({cause}); "
                                  "check env.id and env.kwargs with env.vectorization=sync") from None
        obs_space, act_space, metadata, render_mode = spaces[0]
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = obs_space, act_space
        self.observation_space = batch_space(obs_space, num_envs)
        self.action_space = batch_space(act_space, num_envs)
        self.metadata = {**metadata, "autoreset_mode": gym.vector.AutoresetMode(metadata["autoreset_mode"])}
        self.render_mode = render_mode
        self._obs = create_empty_array(obs_space, n=num_envs, fn=np.zeros)

    # ------------------------------------------------------------------ slicing per shard
    def _slices(self):
        return [slice(o, o + n) for o, n in zip(self.offsets, self.sizes)]

    def _gather(self, refs) -> list:
        try:
            return self._ray.get(refs)
        except self._ray.exceptions.RayTaskError as exc:  # the env raised in its actor: raise it here
            raise exc.as_instanceof_cause() from None
        except self._ray.exceptions.RayActorError:  # the process died (killed, out of memory, node lost)
            raise PixelpilotError("env.vectorization=ray: an env actor died (killed, out of memory or its node "
                                  "lost); resume the run with pixelpilot train --resume") from None

    def _concat_obs(self, parts: list) -> Any:
        return _concat(self.single_observation_space, parts)

    # ------------------------------------------------------------------ the VectorEnv API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + o for o in self.offsets]
        else:
            if len(seed) != self.num_envs:
                raise ValueError(f"seed list of length {len(seed)}; need num_envs={self.num_envs} seeds")
            seeds = [list(seed[s]) for s in self._slices()]
        opts = [options] * len(self.actors)
        active = list(range(len(self.actors)))
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            rest = {k: v for k, v in options.items() if k != "reset_mask"}
            opts = [{**rest, "reset_mask": mask[s]} for s in self._slices()]
            active = [k for k, s in enumerate(self._slices()) if mask[s].any()]
        out = self._gather([self.actors[k].reset.remote(seeds[k], opts[k]) for k in active])
        obs = list(self._split_obs(self._obs))
        for k, (o, _) in zip(active, out):
            obs[k] = o
        infos = merge_infos([(self.offsets[k], info) for k, (_, info) in zip(active, out)], self.num_envs)
        self._obs = self._concat_obs(obs)
        return self._obs, infos

    def _split_obs(self, obs) -> list:
        if isinstance(obs, dict):
            return [{k: v[s] for k, v in obs.items()} for s in self._slices()]
        return [obs[s] for s in self._slices()]

    def step(self, actions):
        actions = np.asarray(actions)
        out = self._gather([a.step.remote(actions[s]) for a, s in zip(self.actors, self._slices())])
        self._obs = self._concat_obs([o[0] for o in out])
        rewards = np.concatenate([np.asarray(o[1], dtype=np.float64) for o in out])
        terminations = np.concatenate([np.asarray(o[2], dtype=np.bool_) for o in out])
        truncations = np.concatenate([np.asarray(o[3], dtype=np.bool_) for o in out])
        infos = merge_infos([(off, o[4]) for off, o in zip(self.offsets, out)], self.num_envs)
        return self._obs, rewards, terminations, truncations, infos

    def call(self, name: str, *args, **kwargs) -> tuple:
        parts = self._gather([a.call.remote(name, *args, **kwargs) for a in self.actors])
        return tuple(x for p in parts for x in p)

    def get_attr(self, name: str) -> tuple:
        parts = self._gather([a.get_attr.remote(name) for a in self.actors])
        return tuple(x for p in parts for x in p)

    def close_extras(self, **kwargs) -> None:
        if self._closed_actors:
            return
        self._closed_actors = True
        ray = self._ray
        try:
            ray.get([a.close.remote() for a in self.actors], timeout=30)
        except Exception:  # an actor that died or hangs is killed below all the same
            pass
        for a in self.actors:
            ray.kill(a)
        if self._owns_ray:
            ray.shutdown()


__all__ = ["SYSTEM_CONFIG", "EnvShard", "RayVectorEnv", "merge_infos", "shard_sizes"]
