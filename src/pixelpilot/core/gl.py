"""The one place that picks MuJoCo's offscreen OpenGL backend: import this before ``mujoco``.

``MUJOCO_GL`` must be set before mujoco is first imported; EGL renders offscreen without a screen
(Mesa's llvmpipe on CPU-only machines). A user's own ``MUJOCO_GL=osmesa`` (or ``glfw``) wins.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa" if os.environ["MUJOCO_GL"] == "osmesa" else "egl")

BACKEND = os.environ["MUJOCO_GL"]
