"""``pixelpilot sweep --task NAME`` for every registered task: a 2x2 sweep (two learning rates x two
seeds) at tiny budgets, each trial the task's folder trained through the task's runner and scored by
the task's own metric, the table's numbers read from those trials."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pixelpilot.cli import main
from pixelpilot.evaluation.stats import t_ci95
from pixelpilot.tasks.registry import TASKS, get_task

pytest.importorskip("ray.tune")

TRAIN = {"train.total_timesteps": 200, "train.log_interval": 100, "train.checkpoint_interval": 200,
         "agent.learning_starts": 100, "replay.capacity": 1000, "eval.episodes": 1}
NAVIGATION = {"eval.interval": 100, "task.eval_episodes": 2, "env.kwargs.size": 16, "env.kwargs.grid": 8,
              "env.kwargs.max_steps": 20, "task.table2_block": 10}
# per task: what makes it tiny (its env, its evaluation, its own data)
TINY = {
    "cartpole": {"eval.interval": 100},
    "atari": {"env.id": "ALE/Breakout-v5", "train.total_timesteps": 128, "agent.num_steps": 16, "eval.interval": 0,
              "task.eval_episodes": 1, "task.frames": 0, "env.kwargs.max_num_frames_per_episode": 200,
              "train.log_interval": 64, "train.checkpoint_interval": 128},
    "active-shooting": {"env.kwargs.face_view": 0, "env.kwargs.face_range": False, "network.encoders": {},
                        "env.kwargs.size": 32, "network.conv_padding": [0, 1, 1], "env.kwargs.max_steps": 10,
                        "env.num_envs": 2, "eval.interval": 100, "task.eval_episodes": 2, "task.eval_num_envs": 2,
                        "task.eval_workers": 1, "task.true_view_episodes": 0},
    "driving": {"env.kwargs.size": 32, "network.conv_padding": [0, 1, 1], "network.filters": [8, 8, 8],
                "network.fc_size": 32, "env.kwargs.max_frames": 30, "env.kwargs.lidar_channels": 2,
                "env.kwargs.lidar_azimuth": 16, "env.kwargs.vehicles": 3, "env.kwargs.pedestrians": 1,
                "env.kwargs.num_roads": 2, "train.total_timesteps": 150, "train.checkpoint_interval": 150,
                "agent.learning_starts": 50, "agent.batch_size": 8, "eval.interval": 75, "task.eval_episodes": 1,
                "task.eval_num_roads": 2, "task.attacks": False, "task.aeb": False, "task.trajectory_episodes": 1,
                "task.strip_frames": 1},
    "illumination": {"task.resolution": 16, "task.levels": [0, 160, 254], "task.train_vehicles": ["white_sedan"],
                     "task.unseen_vehicles": ["black_suv"], "task.step_size": 3, "task.eval_iterations": 40,
                     "task.eval_abrupt_interval": 20, "task.train_abrupt_interval": 20,
                     "task.feedback_tune_iterations": 20, "env.num_envs": 2, "env.kwargs.episode_length": 50,
                     "agent.target_update_interval": 100},
    "navigation": NAVIGATION,
    "navigation-compare": NAVIGATION,
    "robot": {"task.scenario_seeds": 5, "task.folds": 2, "task.steps_per_seed": 4, "task.every": 2,
              "task.detector.iterations": 2, "task.detector.arch": "tiny", "env.kwargs.cameras": 2,
              "train.total_timesteps": 64, "train.log_interval": 32, "train.checkpoint_interval": 64,
              "agent.learning_starts": 32, "agent.batch_size": 8, "replay.capacity": 200,
              "task.eval_episodes_per_fold": 1, "env.kwargs.max_frames": 20},
}


def sets(values: dict) -> list[str]:
    out = []
    for k, v in values.items():
        out += ["--set", f"{k}={json.dumps(v)}"]
    return out


def test_every_task_has_a_tiny_budget():
    assert sorted(TINY) == sorted(TASKS)


# A 2x2 sweep is four trials on Ray: about a minute for cartpole on this 2-core machine when idle, two to
# three for a task that renders its world (measured under load: 100-135 s each, cartpole 59 s). The eight
# together do not fit the fast tier's five minutes: cartpole runs there, every task in the slow tier.
FAST = {"cartpole"}


@pytest.mark.parametrize("name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in sorted(TASKS)])
def test_a_2x2_sweep_of_every_task_trains_its_config_and_scores_its_metric(name, ray_local, tmp_path, capsys,
                                                                          monkeypatch):
    if name == "atari":
        pytest.importorskip("ale_py")
        pytest.importorskip("envpool")
    monkeypatch.setenv("PIXELPILOT_CACHE", str(tmp_path / "cache"))  # the illumination studio renders here
    task = get_task(name)
    out = tmp_path / "sweep"
    over = sets({**TRAIN, **TINY[name], "train.torch_threads": 1})
    argv = ["sweep", "--task", name, "--grid", "agent.learning_rate=[1e-4,1e-3]", "--seeds", "0-1", "--out", str(out),
            "--quiet", *over]
    assert main(argv) == 0, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert (summary["trials"], summary["finished"], summary["errored"]) == (4, 4, 0)
    assert summary["metric"] == task.metric
    plan = json.loads((out / "sweep.json").read_text())
    finals = {}
    for t in plan["trials"]:
        folder = out / t["folder"]
        trained = yaml.safe_load((folder / "run" / "config.yaml").read_text())
        assert trained["agent"]["learning_rate"] == [1e-4, 1e-3][t["setting"]] and trained["train"]["seed"] == t["seed"]
        assert trained == t["config"]  # the trial trained the task's training config, as planned
        m = json.loads((folder / "metrics.json").read_text())
        assert isinstance(m[task.metric], (int, float)), m.get(task.metric)
        finals[(t["setting"], t["seed"])] = m[task.metric]
        assert not (folder / "report.md").exists()  # a trial is scored, not reported
    rows = json.loads((out / "results.json").read_text())["settings"]
    for i, row in enumerate(rows):
        vals = [finals[(i, s)] for s in (0, 1)]
        assert row["metric"] == task.metric and row["seeds_finished"] == 2
        assert row["mean"] == pytest.approx(np.mean(vals))
        assert (row["ci95_low"], row["ci95_high"]) == pytest.approx(t_ci95(vals))
    pick = min if task.mode == "min" else max
    assert summary["best_setting"] == pick(rows, key=lambda r: r["mean"])["setting"]
