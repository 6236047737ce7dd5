"""One output layout for every task: `pixelpilot run TASK --out DIR` keeps its run in DIR/run, and
evaluate, attack, defend and train --resume take DIR itself; a folder of several runs is refused
with their names."""

import json

from pixelpilot.cli import main

NAV = ["--set", "train.total_timesteps=600", "--set", "eval.interval=300", "--set", "eval.episodes=2",
       "--set", "agent.learning_starts=100", "--set", "task.eval_episodes=2", "--set", "env.kwargs.size=16",
       "--set", "env.kwargs.grid=8", "--set", "env.kwargs.max_steps=20", "--set", "task.table2_block=10",
       "--set", "train.checkpoint_interval=600"]


def test_commands_take_a_navigation_task_folder(tmp_path, capsys):
    out = tmp_path / "nav"
    assert main(["run", "navigation", "--quiet", "--out", str(out), *NAV]) == 0
    task_metrics = (out / "metrics.json").read_text()
    assert (out / "run" / "config.yaml").is_file()
    capsys.readouterr()
    assert main(["evaluate", "--run", str(out), "--episodes", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 3
    # evaluate writes into the run, never over the task's own metrics
    assert (out / "metrics.json").read_text() == task_metrics and (out / "run" / "metrics.json").is_file()
    assert main(["attack", "--run", str(out), "--out", str(tmp_path / "att"), "--episodes", "2",
                 "--attack", "dos", "--attack", "noise:std=8"]) == 0
    m = json.loads((tmp_path / "att" / "metrics.json").read_text())
    assert m["run"] == str(out / "run") and set(m["attacks"]) == {"dos", "noise:std=8"}
    assert "success_rate" in m["clean"] and m["task_metric"] == "success_rate"
    assert main(["defend", "--run", str(out), "--defense", "augment", "--out", str(tmp_path / "aug"), "--quiet"]) == 0
    assert (tmp_path / "aug" / "config.yaml").is_file()
    assert main(["train", "--resume", str(out), "--quiet"]) == 0  # finished: resumes and stops at once


def test_a_folder_of_several_runs_names_them(tmp_path, capsys):
    cp = ["--set", "train.total_timesteps=300", "--set", "train.checkpoint_interval=300", "--set",
          "agent.learning_starts=100", "--set", "eval.interval=0", "--quiet"]
    for name in ("a", "b"):
        assert main(["train", "--config", "configs/cartpole.yaml", "--out", str(tmp_path / "many" / name), *cp]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--run", str(tmp_path / "many")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "holds 2" in err and "many/a" in err and "many/b" in err
    assert main(["evaluate", "--run", str(tmp_path / "many" / "a"), "--episodes", "2"]) == 0
