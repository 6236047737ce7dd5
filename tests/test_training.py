import dataclasses
import json

import numpy as np
import pytest
from kill_runs import kill_after_checkpoint, spawn_train

from pixelpilot.cli import main
from pixelpilot.config import config_from_dict
from pixelpilot.reporting.logger import read_progress
from pixelpilot.evaluation.evaluate import evaluate_run, load_policy
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.runs.checkpoints import _Counters, read_state
from pixelpilot.training.loop import train
from pixelpilot.training.services import Counters

TIMING = {"steps_per_s", "time_s"}


def cartpole(total=3000, eval_interval=0, **agent):
    return config_from_dict({
        "name": "t", "env": {"id": "CartPole-v1"},
        "network": {"name": "mlp", "hidden_sizes": [64, 64]},
        "agent": {"learning_starts": 500, "train_freq": 4, "target_update_interval": 250,
                  "learning_rate": 1e-3, "batch_size": 32, **agent},
        "replay": {"capacity": 5000},
        "train": {"total_timesteps": total, "log_interval": 250, "checkpoint_interval": 1000, "device": "cpu"},
        "eval": {"episodes": 3, "interval": eval_interval},
    })


def probe(total=1500, vectorization="native", num_envs=4, **agent):
    return config_from_dict({
        "name": "probe", "env": {"id": "pixelpilot/PixelProbe-v0", "num_envs": num_envs,
                                 "vectorization": vectorization, "kwargs": {"size": 16, "n_actions": 4}},
        "network": {"name": "illumination", "filters": [8, 16], "fc_size": 32},
        "agent": {"learning_starts": 200, "train_freq": 1, "target_update_interval": 200, "gamma": 0.0,
                  "learning_rate": 1e-3, "batch_size": 32, "exploration_fraction": 0.3, **agent},
        "replay": {"capacity": 2000},
        "train": {"total_timesteps": total, "log_interval": 250, "checkpoint_interval": 1000, "device": "cpu"},
        "eval": {"episodes": 5},
    })


def strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_two_seeded_runs_give_identical_progress(tmp_path):
    a = train(cartpole(prioritized=True, n_step=3), tmp_path / "a", quiet=True)
    b = train(cartpole(prioritized=True, n_step=3), tmp_path / "b", quiet=True)
    ra, rb = read_progress(tmp_path / "a" / "progress.jsonl"), read_progress(tmp_path / "b" / "progress.jsonl")
    assert len(ra) == 12 and strip(ra) == strip(rb)
    assert any(r["loss"] is not None for r in ra)
    for k, v in a.learner.q.state_dict().items():
        assert np.array_equal(v.numpy(), b.learner.q.state_dict()[k].numpy())


def test_periodic_evaluation_leaves_the_training_run_unchanged(tmp_path):
    # the evaluation plays its own seeded envs and draws from no RNG the training uses (issue 40)
    quiet = train(cartpole(1500), tmp_path / "a", quiet=True)
    evaluated = train(cartpole(1500, eval_interval=500), tmp_path / "b", quiet=True)
    assert len(read_progress(tmp_path / "b" / "evaluations.jsonl")) == 3
    ra, rb = read_progress(tmp_path / "a" / "progress.jsonl"), read_progress(tmp_path / "b" / "progress.jsonl")
    assert strip(ra) == strip(rb)
    for k, v in quiet.learner.q.state_dict().items():
        assert np.array_equal(v.numpy(), evaluated.learner.q.state_dict()[k].numpy())


def test_run_folder_layout_and_evaluation(tmp_path):
    run = tmp_path / "r"
    train(cartpole(total=1200), run, quiet=True)
    assert (run / "config.yaml").is_file() and (run / "progress.jsonl").is_file()
    assert any((run / "tb").iterdir())
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert latest["step"] == 1200
    ck = run / "checkpoints" / latest["path"]
    assert {p.name for p in ck.iterdir()} >= {"model.safetensors", "optimizer.safetensors", "state.json"}
    m = evaluate_run(run, episodes=3)
    assert json.loads((run / "metrics.json").read_text())["mean_return"] == m["mean_return"]
    assert m["episodes"] == 3 and m["return_ci95"][0] <= m["mean_return"] <= m["return_ci95"][1]
    assert abs(sum(m["action_distribution"]) - 1.0) < 1e-9


def test_pixel_agent_learns_probe_with_native_and_sync_vector_envs(tmp_path):
    for mode in ("native", "sync"):
        run = tmp_path / mode
        train(probe(vectorization=mode, double=True, dueling=True), run, quiet=True)
        m = evaluate_run(run, episodes=5)
        # 20 steps per episode, 4 cells: random play scores ~5; reading the pixels scores 20
        assert m["mean_return"] >= 18, (mode, m["mean_return"])


def test_dict_observation_agent_uses_the_cue_sensor(tmp_path):
    # Two sensors, the cue on "camera" only; kernels 8/4/3 with strides 4/2/1 need >= 36 pixels.
    cfg = probe(total=1500, vectorization="sync", num_envs=2).model_dump(mode="json")
    cfg["env"]["kwargs"] = {"size": 36, "n_actions": 4, "sensors": 2}
    cfg["network"] = {"name": "two_branch", "filters": [8, 8, 8], "fc_size": 32}
    cfg = config_from_dict(cfg)
    train(cfg, tmp_path / "d", quiet=True)
    assert evaluate_run(tmp_path / "d", episodes=5)["mean_return"] >= 18


_spawn_train = spawn_train


def test_resume_after_sigkill_continues_with_same_config_and_counter(tmp_path):
    import yaml
    cfg = cartpole(total=4000).model_dump(mode="json")
    cfg["train"]["checkpoint_interval"] = 500
    cfg_path = tmp_path / "c.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    proc = _spawn_train(cfg_path, run)
    latest = run / "checkpoints" / "latest.json"
    killed_at = kill_after_checkpoint(proc, run, 2000)
    assert killed_at is not None, "run finished before it was killed"
    resumed = _spawn_train(None, run, resume=True)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err.decode()[-2000:]
    state_step = json.loads(latest.read_text())["step"]
    assert state_step == 4000
    steps = [r["step"] for r in read_progress(run / "progress.jsonl")]
    assert steps == sorted(set(steps)) and steps[-1] == 4000  # one continuous log, no duplicates
    counters = json.loads((run / "checkpoints" / json.loads(latest.read_text())["path"] / "state.json")
                          .read_text())["counters"]
    assert counters["resumes"] == 1 and counters["env_steps"] == 4000
    assert load_policy(run).step == 4000


def test_resume_errors(tmp_path, capsys):
    run = tmp_path / "r"
    train(cartpole(total=600), run, quiet=True)
    # a resume with a different config is refused
    assert main(["train", "--resume", str(run), "--set", "agent.gamma=0.5", "--quiet"]) == 2
    assert "different config" in capsys.readouterr().err
    # training into an existing run folder is refused (nothing overwritten)
    assert main(["train", "--config", str(run / "config.yaml"), "--out", str(run), "--quiet"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    # a corrupt checkpoint gives one clear line
    ck = run / "checkpoints" / json.loads((run / "checkpoints" / "latest.json").read_text())["path"]
    (ck / "model.safetensors").write_bytes(b"not a safetensors file")
    assert main(["evaluate", "--run", str(run)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and err.strip().count("\n") == 0
    # a missing checkpoint pointer: resume finds the newest step folder (here the corrupt one)
    (run / "checkpoints" / "latest.json").unlink()
    assert main(["train", "--resume", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"checkpoint {ck} is missing or corrupt (model.safetensors" in err and err.count("\n") == 1
    # not a run at all
    assert main(["evaluate", "--run", str(tmp_path)]) == 2
    assert "not a pixelpilot run" in capsys.readouterr().err


def test_resume_of_finished_run_is_a_no_op(tmp_path):
    run = tmp_path / "r"
    cfg = cartpole(total=600)
    train(cfg, run, quiet=True)
    rows = read_progress(run / "progress.jsonl")
    res = train(cfg, run, resume=True, quiet=True)
    assert res.env_steps == 600 and read_progress(run / "progress.jsonl") == rows


def test_async_vector_env_trains_and_stores_real_transitions(tmp_path):
    cfg = probe(total=400, vectorization="async", num_envs=2, learning_starts=100)
    res = train(cfg, tmp_path / "a", quiet=True)
    assert res.env_steps >= 400
    rows = read_progress(tmp_path / "a" / "progress.jsonl")
    assert rows[-1]["step"] == res.env_steps and rows[-1]["episodes"] >= 18  # 20-step episodes



def test_the_checkpoint_loader_checks_every_counter_training_saves(tmp_path):
    assert {f.name for f in dataclasses.fields(Counters)} == set(_Counters.model_fields)
    run = tmp_path / "r"
    train(cartpole(total=300), run, quiet=True)
    ckpt = run / "checkpoints" / json.loads((run / "checkpoints" / "latest.json").read_text())["path"]
    state = json.loads((ckpt / "state.json").read_text())
    state["counters"]["eval_s"] = "soon"
    (ckpt / "state.json").write_text(json.dumps(state))
    with pytest.raises(PixelpilotError, match="eval_s"):
        read_state(ckpt)


def _nav(**eval_cfg):
    return config_from_dict({
        "env": {"id": "pixelpilot/Navigation-v0", "num_envs": 4, "vectorization": "native",
                "kwargs": {"size": 16, "grid": 8, "max_steps": 16}},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 16},
        "agent": {"learning_starts": 64, "batch_size": 16},
        "replay": {"capacity": 1000},
        "train": {"total_timesteps": 1200, "torch_threads": 1, "checkpoint_interval": 1200},
        "eval": {"episodes": 6, "num_envs": 3, "interval": 200, **eval_cfg},
    })


def test_the_best_checkpoint_can_be_picked_by_a_declared_metric_lower_being_better(tmp_path):
    """eval.best_metric: the world's collision_rate (lower is better): best.json names the first
    evaluation with the lowest rate, whatever its return."""
    train(_nav(best_metric="collision_rate"), tmp_path / "r", quiet=True)
    rows = [json.loads(line) for line in (tmp_path / "r" / "evaluations.jsonl").read_text().splitlines()]
    rates = [r["collision_rate"] for r in rows]
    assert len(rows) == 6 and len(set(rates)) > 1          # the figure moved, so the pick means something
    best = json.loads((tmp_path / "r" / "checkpoints" / "best" / "best.json").read_text())
    first_lowest = rows[int(np.argmin(rates))]
    assert best["step"] == first_lowest["step"] and best["picked_by"] == {"collision_rate": min(rates)}
    assert best["mean_return"] == first_lowest["mean_return"]


def test_an_unknown_best_metric_is_one_line_naming_the_figures(tmp_path):
    with pytest.raises(PixelpilotError, match="eval.best_metric: 'mean_length' is not one of .*success_rate, "
                                              "collision_rate"):
        train(_nav(best_metric="mean_length"), tmp_path / "r", quiet=True)
    assert not (tmp_path / "r" / "checkpoints").exists()


def test_evaluate_command_plays_on_the_threads_the_run_trained_with(tmp_path, capsys):
    """`pixelpilot evaluate` sets torch's thread count from the run's train.torch_threads (torch's own
    default, one per core, stalls a small network's forward passes on shared cores)."""
    import torch

    data = cartpole(total=600).model_dump(mode="json")
    data["train"]["torch_threads"] = 1
    train(config_from_dict(data), tmp_path / "r", quiet=True)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert main(["evaluate", "--run", str(tmp_path / "r"), "--episodes", "2"]) == 0
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
