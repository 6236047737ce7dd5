"""benchmarks/bench_drone.py's render ceiling renders the frames an env run shows (as BENCHMARKS.md says)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv


def test_the_ceilings_recorded_views_are_the_frames_the_env_returns(bench_script):
    acts = np.random.default_rng(0).integers(0, 9, 150)
    views = bench_script("bench_drone").recorded_views(32, acts)
    env = ActiveShootingEnv(size=32)
    env.reset(seed=0)
    world, renderer, resets = env.world, env._renderer, 0
    for a, view in zip(acts, views):
        obs, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            obs, _ = env.reset()
            resets += 1
        renderer.update_scene(view, camera=world.cam_id, scene_option=world.option)
        assert np.array_equal(renderer.render().transpose(2, 0, 1), obs)
    env.close()
    assert resets > 0  # the run's resets are among the views


def test_the_bench_script_runs_alone_without_mujoco_gl_in_the_shell():
    root = Path(__file__).resolve().parents[2]
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_drone.py"), "--steps", "30",
                          "--sizes", "32", "--face-view"], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "| 32x32 |" in out.stdout
