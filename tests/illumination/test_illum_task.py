"""End to end: `pixelpilot run illumination` on a tiny rendered dataset (seconds, not minutes)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import TINY_LEVELS

PIXELPILOT = Path(sys.executable).parent / "pixelpilot"


def _tiny_overrides(cache: Path) -> list[str]:
    sets = {
        "task.cache_dir": str(cache), "task.resolution": 16, "task.levels": list(TINY_LEVELS),
        "task.train_vehicles": ["white_sedan"], "task.unseen_vehicles": ["black_suv"],
        "task.step_size": 3, "task.eval_iterations": 60, "task.eval_abrupt_interval": 20,
        "task.train_abrupt_interval": 20, "task.feedback_tune_iterations": 20,
        "train.total_timesteps": 400, "agent.learning_starts": 100, "replay.capacity": 500,
        "train.log_interval": 100, "train.checkpoint_interval": 400, "env.num_envs": 2,
        "env.kwargs.episode_length": 50, "agent.target_update_interval": 100,
    }
    out = []
    for k, v in sets.items():
        out += ["--set", f"{k}={json.dumps(v) if not isinstance(v, str) else v}"]
    return out


def test_run_illumination_end_to_end(tmp_path, tiny_studio):
    cache, _, _ = tiny_studio
    out = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run([str(PIXELPILOT), "run", "illumination", "--out", str(out), *_tiny_overrides(cache)],
                          capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("metrics.json", "report.md", "fig1b_extremes.png", "fig2_quality_metric.png", "fig6_training.png",
                 "fig7_time_test.png", "fig7_time_unseen.png", "fig9_zoom.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    m = json.loads((out / "metrics.json").read_text())
    groups = [m, m["unseen"], *m["per_vehicle"].values()]
    for b in ("random", "no_action", "feedback", "oracle"):
        groups += [m["baselines"][b]["test"], m["baselines"][b]["unseen"]]
    for g in groups:
        assert 0.0 <= g["in_zone_fraction"] <= 1.0
        assert g["reversals_per_100_steps"] >= 0.0
        assert g["changes"] == 2   # changes at t = 20, 40 (t = 60 is the last step)
        for k in ("recovery_steps_mean", "recovery_steps_optimal_mean"):
            assert g[k] is None or (0.0 <= g[k] <= 60 and math.isfinite(g[k]))
    assert set(m["per_vehicle"]) == {"white_sedan", "black_suv"}
    # the oracle is never slower than the optimum and the optimum is the same for every policy
    oracle = m["baselines"]["oracle"]["test"]
    assert oracle["recovery_steps_mean"] == pytest.approx(oracle["recovery_steps_optimal_mean"])
    assert m["baselines"]["random"]["test"]["recovery_steps_optimal_mean"] == oracle["recovery_steps_optimal_mean"]
    assert m["training"]["env_steps"] >= 400
    report = (out / "report.md").read_text()
    assert "| dqn | test |" in report and "| oracle | unseen |" in report
    # the report's videos (eval.video_episodes, 2): the protocol's first two DQN sequences, recorded as they
    # were played (seeds 12345 + 7919 i), not evaluation episodes played again
    assert [(v["seed"], v["frames"]) for v in m["videos"]] == [(12345, 60), (12345 + 7919, 60)]
    assert "episodes of the task's own evaluation" in report and "(videos/episode_12345.mp4)" in report


def test_bad_task_key_exits_2(tmp_path):
    proc = subprocess.run([str(PIXELPILOT), "run", "illumination", "--out", str(tmp_path / "x"),
                           "--set", "task.vehicels=[a]"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "task.vehicels" in proc.stderr


@pytest.mark.parametrize("name", ["illumination.yaml", "illumination-paper.yaml"])
def test_shipped_configs_validate(name, tmp_path):
    from pixelpilot.tasks.illumination import TASK
    from pixelpilot.tasks.registry import TaskOptions, packaged_config
    from pixelpilot.tasks.runner import load_settings

    run = load_settings(TASK, TaskOptions(out=tmp_path, config=packaged_config(name)))
    cfg, task = run.cfg, run.settings
    # the default names the tower by its structure, the paper config by the paper's name (an alias)
    assert cfg.network.name == {"illumination.yaml": "strided", "illumination-paper.yaml": "illumination"}[name]
    assert cfg.agent.loss == "huber"
    if name == "illumination-paper.yaml":   # paper 000 Table 2 / section III.B.3
        assert task.resolution == 224 and cfg.replay.capacity == 1000 and cfg.agent.gamma == 0.99
        assert cfg.train.total_timesteps == 1000 * 500 and cfg.agent.target_update_interval == 10 * 500
        assert cfg.env.kwargs["episode_length"] == 500


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_config_reaches_the_goals(tmp_path, seed):
    """Learning threshold of issues 3 and 40 with the shipped default config, on every one of three seeds
    (about 5 minutes each on 2 cores)."""
    from pixelpilot.tasks.registry import TaskOptions
    from pixelpilot.tasks.runner import run_task

    m = run_task("illumination", TaskOptions(out=tmp_path / "demo", quiet=True, seed=seed))
    assert m["in_zone_fraction"] >= 0.95
    assert m["unseen"]["in_zone_fraction"] >= 0.90
    assert m["recovery_ratio"] <= 1.2
    assert m["reversals_per_100_steps"] < 5 and m["unseen"]["reversals_per_100_steps"] < 5
    # and it beats every pixel-only baseline by a wide margin
    for b in ("random", "no_action", "feedback"):
        assert m["in_zone_fraction"] > m["baselines"][b]["test"]["in_zone_fraction"] + 0.2
