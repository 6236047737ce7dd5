"""Issue 41, files the run does not own: a run never follows a symbolic link it did not make, its
``--out`` is never inside another run nor a folder of the user's own files, and a config's ``name``
never puts a run outside ``runs/``. Each case failed on main at f07335d (written into, pruned, loaded
or overwritten silently)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import TOTAL, snapshot, tiny_config, write_config
from pixelpilot.config import config_from_dict
from pixelpilot.core.errors import ConfigError
from round2 import copy_run, refused, trained  # noqa: F401  (trained: a fixture)

STEP = f"step_{TOTAL:012d}"


def test_a_lock_that_is_a_link_is_refused_and_its_target_untouched(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    victim = tmp_path / "notes.txt"
    victim.write_text("the user's notes\n")
    (run / ".lock").unlink()
    (run / ".lock").symlink_to(victim)
    refused(["train", "--resume", run, "--quiet"], capsys, "lock file", "is a symbolic link", folder=run)
    assert victim.read_text() == "the user's notes\n"


def test_checkpoints_linked_to_another_run_are_neither_written_nor_pruned(trained, tmp_path, capsys):
    run, other = copy_run(trained, tmp_path / "run"), copy_run(trained, tmp_path / "other")
    before = snapshot(other)
    for p in sorted((run / "checkpoints").rglob("*"), reverse=True):
        p.unlink() if not p.is_dir() else p.rmdir()
    (run / "checkpoints").rmdir()
    (run / "checkpoints").symlink_to(other / "checkpoints")
    refused(["train", "--resume", run, "--quiet"], capsys, "checkpoint folder", "symbolic link")
    refused(["evaluate", "--run", run], capsys, "symbolic link")
    assert snapshot(other) == before


@pytest.mark.parametrize("what", [STEP, f"{STEP}/model.safetensors", f"{STEP}/state.json", "best",
                                  "latest.json"])
def test_checkpoint_parts_linked_from_elsewhere_are_not_loaded(trained, tmp_path, capsys, what):
    run, other = copy_run(trained, tmp_path / "run"), copy_run(trained, tmp_path / "other")
    target = run / "checkpoints" / what
    target.rename(tmp_path / "moved")
    target.symlink_to(other / "checkpoints" / what)
    argv = ["evaluate", "--run", run, "--checkpoint", "best" if what == "best" else "latest"]
    refused(argv, capsys, "symbolic link", folder=run)


def test_train_out_into_a_users_folder_is_refused(tmp_path, capsys):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "progress.jsonl").write_text('{"step": 1, "mine": true}\n')
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", user, "--quiet"], capsys, "already holds files pixelpilot did not "
            "write (progress.jsonl)", folder=user)


def test_run_out_into_a_users_folder_with_some_run_in_it_is_refused(trained, tmp_path, capsys):
    user = tmp_path / "project"
    user.mkdir()
    copy_run(trained, user / "my-experiment")
    (user / "report.md").write_text("my report\n")
    (user / "metrics.json").write_text('{"mine": 1}\n')
    refused(["run", "cartpole", "--out", user, "--quiet"], capsys, "not the output of pixelpilot run", folder=user)


@pytest.mark.parametrize("inside", ["checkpoints/x", "tb", "sub"])
def test_out_inside_another_run_is_refused(trained, tmp_path, capsys, inside):
    a, b = copy_run(trained, tmp_path / "a"), copy_run(trained, tmp_path / "b")
    before = snapshot(b)
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", b / inside, "--quiet"], capsys, "is inside another run")
    refused(["attack", "--run", a, "--out", b / inside, "--episodes", "1"], capsys, "is inside another run")
    refused(["defend", "--run", a, "--defense", "augment", "--out", b / inside], capsys, "is inside another run")
    assert snapshot(b) == before and not (b / inside).exists() or inside == "tb"


def test_attack_out_inside_its_own_runs_checkpoints_is_refused(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    refused(["attack", "--run", run, "--out", run / "checkpoints" / "attack", "--episodes", "1"], capsys,
            "is inside the run it attacks", folder=run)


@pytest.mark.parametrize("name", ["../../x", "/abs/run", "a/b", "..", ".hidden", "x\\y"])
def test_a_name_that_is_a_path_is_refused(tmp_path, capsys, name, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(["train", "--set", f"name={json.dumps(name)}", "--quiet"], capsys, "'name'", "not a path")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- generated cases
RUN_PARTS = ["config.yaml", ".lock", "checkpoints", "checkpoints/latest.json", f"checkpoints/{STEP}",
             f"checkpoints/{STEP}/model.safetensors", f"checkpoints/{STEP}/optimizer.safetensors",
             f"checkpoints/{STEP}/state.json", f"checkpoints/{STEP}/replay", f"checkpoints/{STEP}/replay/actions.npy",
             "checkpoints/best", "checkpoints/best/best.json"]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(part=st.sampled_from(RUN_PARTS), command=st.sampled_from(["evaluate", "resume", "export"]))
def test_any_part_of_a_run_replaced_by_a_link_is_refused(trained, capsys, part, command):
    """Any file or folder of a run, replaced by a link to the same part of another run: refused, and
    neither run is written."""
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        run, other = copy_run(trained, d / "run"), copy_run(trained, d / "other")
        if not (run / part).exists():
            (run / part).write_bytes(b"")
            (other / part).write_bytes(b"")
        before = snapshot(other)
        os.rename(run / part, d / "moved")
        (run / part).symlink_to(other / part)
        best = part.startswith("checkpoints/best")
        if part == ".lock":  # only a writer takes the lock
            command = "resume"
        elif best and command == "resume":  # a finished run's resume reads no best weights
            command = "evaluate"
        argv = {"evaluate": ["evaluate", "--run", run, "--checkpoint", "best" if best else "latest"],
                "resume": ["train", "--resume", run, "--quiet"],
                "export": ["export", "--run", run, "--out", d / "m.onnx", "--checkpoint",
                           "best" if best else "latest"]}[command]
        refused(argv, capsys, "symbolic link", folder=run)
        assert snapshot(other) == before and not (d / "m.onnx").exists()


@settings(max_examples=60, deadline=None)
@given(name=st.text(alphabet=st.sampled_from("ab1._-/\\ :~"), min_size=1, max_size=12))
def test_a_name_is_accepted_only_as_one_plain_folder_name(name):
    plain = (name[0].isalnum() and all(c.isalnum() or c in "._-" for c in name) and ".." not in name)
    if plain:
        assert config_from_dict({"name": name}).name == name
    else:
        with pytest.raises(ConfigError, match="'name'"):
            config_from_dict({"name": name})
