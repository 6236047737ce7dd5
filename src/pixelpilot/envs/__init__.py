"""Environments from a config: single envs, gymnasium's Sync/Async vectors or a world's native batch.

Generic: any gymnasium id works, including ``package.module:EnvId`` (gymnasium imports the module,
which registers the id). pixelpilot's own worlds are registered when ``pixelpilot`` is imported.
"""

from pixelpilot.envs.make import autoreset_mode, env_kwargs, make_env, make_vector_env

__all__ = ["autoreset_mode", "env_kwargs", "make_env", "make_vector_env"]
