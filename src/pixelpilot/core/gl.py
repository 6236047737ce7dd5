"""The one place that picks MuJoCo's offscreen OpenGL backend: import this before ``mujoco``.

``MUJOCO_GL`` must be set before mujoco is first imported; EGL renders offscreen without a screen
(Mesa's llvmpipe on CPU-only machines). A user's own ``MUJOCO_GL=osmesa`` (or ``glfw``) wins.

Triton (a dependency of the CUDA builds of torch) carries its own copy of LLVM, and so does Mesa's
llvmpipe. If triton's library is loaded after llvmpipe has opened a context, LLVM's static
initialisers collide and the process dies with a segmentation fault; torch loads triton lazily, for
instance on the first ``torch.optim.Adam(...)`` (which imports ``torch._dynamo``), so a training that
starts after a render crashes. Loading triton here, before any GL context exists, keeps the two apart
(measured: the crash every time in that order, never in this one; ``import triton`` costs ~0.1 s).
``PIXELPILOT_PRELOAD_TRITON=0`` turns this off.
"""

from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa" if os.environ["MUJOCO_GL"] == "osmesa" else "egl")

BACKEND = os.environ["MUJOCO_GL"]


def _preload_triton() -> bool:
    if os.environ.get("PIXELPILOT_PRELOAD_TRITON", "1") == "0" or importlib.util.find_spec("triton") is None:
        return False
    try:
        import triton  # noqa: F401  (its LLVM before Mesa's: see the module docstring)
    except Exception:  # a broken triton is torch's concern when it is used, not a reason to stop rendering
        return False
    return True


TRITON_PRELOADED = _preload_triton()
