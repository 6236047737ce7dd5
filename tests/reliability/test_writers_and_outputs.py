"""One writer per run, and no command silently replaces another's results."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from helpers import snapshot, tiny_config, write_config
from pixelpilot.cli import main
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.reporting.logger import read_progress
from pixelpilot.runs.outputs import check_output
from pixelpilot.training.loop import train


def test_a_second_train_into_a_run_being_trained_is_refused(tmp_path, capsys):
    """A real second process: ``pixelpilot train`` runs in a subprocess; while it holds the lock (its pid
    is in RUN/.lock), this process's train into the same --out and --resume of it are refused."""
    cfg = write_config(tmp_path / "c.yaml", tiny_config(total=1500))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pixelpilot.cli", "train", "--quiet", "--config", str(cfg),
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (out / "config.yaml").is_file() and (out / ".lock").read_text().strip() == str(proc.pid):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the first writer finished before the second one came"
    for argv in (["train", "--quiet", "--config", str(cfg), "--out", str(out)], ["train", "--resume", str(out)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err == (f"pixelpilot: error: {out} is being written by another pixelpilot process (pid {proc.pid}); "
                       "wait for it to finish or stop it, then retry\n")
    assert proc.wait(timeout=300) == 0, proc.stderr.read()[-2000:]
    steps = [r["step"] for r in read_progress(out / "progress.jsonl")]
    assert steps == list(range(100, 1501, 100))  # one writer's rows, once each


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    run = tmp_path_factory.mktemp("fin") / "run"
    train(tiny_config(), run, quiet=True)
    (run / "metrics.json").write_text(json.dumps({"mean_return": 9.0, "checkpoint_step": 600}))
    return run


def one_line_exit_2(argv, capsys, words, folder):
    before = snapshot(folder)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert snapshot(folder) == before


def test_attack_out_onto_a_finished_run_is_refused(finished, capsys):
    one_line_exit_2(["attack", "--run", str(finished), "--out", str(finished), "--episodes", "1"], capsys,
                    f"--out {finished} already holds a run, not the output of pixelpilot attack; choose a new "
                    "folder, or pass --force", finished)


def test_attack_out_onto_a_task_folder_is_refused(finished, tmp_path, capsys):
    task = tmp_path / "task"
    shutil.copytree(finished, task / "run")
    (task / "metrics.json").write_text("{}")
    (task / "report.md").write_text("# mine")
    one_line_exit_2(["attack", "--run", str(task), "--out", str(task), "--episodes", "1"], capsys,
                    "already holds a task's results and its run", task)


def test_evaluate_does_not_replace_attack_results_in_a_run_without_force(finished, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "metrics.json").write_text(json.dumps({"clean": {}, "attacks": {}}))
    one_line_exit_2(["evaluate", "--run", str(run), "--episodes", "1"], capsys,
                    "metrics.json is not an evaluation's metrics (it holds attack results)", run)
    assert main(["evaluate", "--run", str(run), "--episodes", "1", "--force"]) == 0
    assert json.loads((run / "metrics.json").read_text())["episodes"] == 1


def test_run_task_onto_a_bare_run_folder_is_refused(finished, capsys):
    one_line_exit_2(["run", "cartpole", "--out", str(finished)], capsys,
                    "already holds a run, not the output of pixelpilot run", finished)


def test_output_folders_a_command_may_write(tmp_path):
    attack = tmp_path / "attack"
    attack.mkdir()
    (attack / "metrics.json").write_text(json.dumps({"clean": {}, "attacks": {}}))
    assert check_output(attack, "attack", force=False) == attack            # its own earlier results
    assert check_output(tmp_path / "new", "attack", force=False) == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", "run", force=False) == tmp_path / "empty"
    task = tmp_path / "task"
    (task / "run").mkdir(parents=True)
    (task / "run" / "config.yaml").write_text("name: x\n")
    assert check_output(task, "run", force=False) == task                    # a task folder: rerun resumes
    with pytest.raises(PixelpilotError, match="already holds attack results, not the output of pixelpilot run"):
        check_output(attack, "run", force=False)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    with pytest.raises(PixelpilotError, match="holds files pixelpilot did not write"):
        check_output(mine, "attack", force=False)
    assert check_output(mine, "attack", force=True) == mine
    assert os.listdir(mine) == ["notes.txt"]
