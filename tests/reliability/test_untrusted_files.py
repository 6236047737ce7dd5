"""Damaged, hand-edited and hostile run folders and inputs: one line, exit 2, nothing written.

Each case is a defect of issue 10 that gave a traceback or was accepted silently."""

from __future__ import annotations

import errno
import json
import os
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from helpers import TOTAL, assert_whole, snapshot, tiny_config, write_config
from pixelpilot.cli import main
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_text
from pixelpilot.runs import checkpoints
from pixelpilot.runs.checkpoints import Checkpointer
from pixelpilot.runs.lock import RunLock
from pixelpilot.training.hooks import TrainHooks
from pixelpilot.training.loop import train
from pixelpilot.worlds.illumination.dataset import load_vehicles, read_manifest


@pytest.fixture(scope="module")
def trained(trained_tiny):
    return trained_tiny  # conftest's session run: tiny_config(), trained once


@pytest.fixture
def run(trained, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(trained, dst)
    return dst


def ckpt(run):
    return run / "checkpoints" / f"step_{TOTAL:012d}"


def one_line_exit_2(argv, capsys, *words, folder=None):
    before = snapshot(folder) if folder is not None else None
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pixelpilot: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    if folder is not None:
        assert snapshot(folder) == before, "the command wrote into the folder it refused"
    return err


def resume(run):
    return ["train", "--resume", str(run), "--quiet"]


def test_state_json_of_the_wrong_shape(run, capsys):
    (ckpt(run) / "state.json").write_text("{}")
    one_line_exit_2(resume(run), capsys, "state.json: 'counters': Field required", folder=run)


def test_latest_json_that_is_a_list(run, capsys):
    (run / "checkpoints" / "latest.json").write_text("[]")
    one_line_exit_2(resume(run), capsys, "latest.json holds a JSON list, not a dict", folder=run)


def test_counter_that_is_not_a_number(run, capsys):
    f = ckpt(run) / "state.json"
    state = json.loads(f.read_text())
    state["counters"]["env_steps"] = "600"
    f.write_text(json.dumps(state))
    one_line_exit_2(resume(run), capsys, "'counters.env_steps': Input should be a valid integer", folder=run)
    one_line_exit_2(["evaluate", "--run", str(run)], capsys, "'counters.env_steps'", folder=run)


def test_latest_json_leading_outside_the_run_is_refused_and_the_other_run_untouched(run, trained, capsys):
    other = run.parent / "other"
    shutil.copytree(trained, other)
    (run / "checkpoints" / "latest.json").write_text(json.dumps(
        {"step": TOTAL, "path": f"../../other/checkpoints/step_{TOTAL:012d}"}))
    before = snapshot(other)
    one_line_exit_2(resume(run), capsys, "must name a step_* folder of this run", folder=run)
    one_line_exit_2(["evaluate", "--run", str(run)], capsys, "must name a step_* folder", folder=run)
    assert snapshot(other) == before


def test_nan_weights_are_refused_on_load(run, capsys):
    f = ckpt(run) / "model.safetensors"
    tensors = load_file(str(f))
    name = sorted(tensors)[0]
    tensors[name] = torch.full_like(tensors[name], float("nan"))
    save_file(tensors, str(f))
    one_line_exit_2(["evaluate", "--run", str(run)], capsys, f"tensor {name!r} holds NaN or infinite values",
                    folder=run)
    one_line_exit_2(resume(run), capsys, "holds NaN or infinite values", folder=run)


def test_nan_weights_are_refused_on_save_and_the_last_checkpoint_kept(tmp_path):
    net = torch.nn.Linear(2, 2)
    opt = torch.optim.Adam(net.parameters())
    c = Checkpointer(tmp_path)
    c.save(10, {"q.weight": net.weight}, opt, {"counters": {"env_steps": 10}})
    with torch.no_grad():
        net.weight[0, 0] = float("inf")
    with pytest.raises(PixelpilotError, match="training at step 20: tensor 'q.weight' holds NaN or infinite"):
        c.save(20, {"q.weight": net.weight}, opt, {"counters": {"env_steps": 20}})
    assert sorted(p.name for p in c.dir.iterdir()) == ["latest.json", "step_000000000010"]


def test_hand_edited_config_is_refused_on_resume(run, capsys):
    f = run / "config.yaml"
    f.write_text(f.read_text().replace("gamma: 0.99", "gamma: 0.5"))
    one_line_exit_2(resume(run), capsys, "config.yaml was edited after step_000000000600 was saved", folder=run)


def test_config_that_is_not_utf8(run, tmp_path, capsys):
    (run / "config.yaml").write_bytes(b"name: \xff\xfe\n")
    one_line_exit_2(resume(run), capsys, "is not UTF-8 text (byte 6)", folder=run)
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"env: {id: \xe9}\n")
    one_line_exit_2(["train", "--config", str(bad), "--out", str(tmp_path / "new")], capsys, "not UTF-8")
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("damage,words", [
    (lambda r: (r / "actions.npy").write_bytes((r / "actions.npy").read_bytes()[:100]), "actions.npy is unreadable"),
    (lambda r: (r / "rewards.npy").unlink(), "rewards.npy is missing"),
    (lambda r: (r / "replay.json").write_text("garbage"), "replay.json is not valid JSON"),
    (lambda r: np.save(r / "actions.npy", np.full(np.load(r / "actions.npy").shape, 7, np.int32)),
     "actions.npy: actions outside the action space"),
])
def test_damaged_replay_on_resume(run, capsys, damage, words):
    damage(ckpt(run) / "replay")
    one_line_exit_2(resume(run), capsys, words, "delete", folder=run)


def test_weights_of_the_wrong_shape_on_resume(run, capsys):
    f = ckpt(run) / "model.safetensors"
    save_file({k: torch.zeros(3, *v.shape[1:]) if v.dim() else v for k, v in load_file(str(f)).items()}, str(f))
    one_line_exit_2(resume(run), capsys, "model.safetensors: Error(s) in loading state_dict", folder=run)


def test_device_on_resume_is_a_run_time_choice(run, capsys):
    f = run / "config.yaml"
    f.write_text(f.read_text().replace("device: cpu", "device: cuda"))  # as if trained on a GPU machine
    assert main([*resume(run), "--device", "cpu"]) == 0, capsys.readouterr().err
    if not torch.cuda.is_available():
        one_line_exit_2(resume(run), capsys, "no CUDA device is available; use --device cpu")


@pytest.mark.parametrize("args,words", [
    (["--episodes", "0"], "--episodes 0: need 1 to"),
    (["--episodes", "-3"], "--episodes -3"),
    (["--seed", "-1"], "--seed -1: seeds are whole numbers from 0"),
    (["--seed", str(2**70)], "--seed 1180591620717411303424"),
    (["--epsilon", "nan"], "--epsilon nan"),
    (["--epsilon", "1.5"], "--epsilon 1.5"),
])
def test_evaluate_arguments_out_of_range_fail_before_any_episode(run, capsys, args, words):
    one_line_exit_2(["evaluate", "--run", str(run), *args], capsys, words, folder=run)


def test_train_refuses_a_task_section(tmp_path, capsys):
    cfg = tiny_config().model_dump(mode="json")
    cfg["task"] = {"anything": 1}
    path = tmp_path / "c.yaml"
    path.write_text(json.dumps(cfg))
    one_line_exit_2(["train", "--config", str(path), "--out", str(tmp_path / "r")], capsys,
                    "the task: section (anything) is read by pixelpilot run TASK")
    assert not (tmp_path / "r").exists()


def test_yaml_alias_bomb_is_refused(tmp_path, capsys):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    one_line_exit_2(["train", "--config", str(path), "--out", str(tmp_path / "r")], capsys,
                    "expands to more than 100,000 values (YAML aliases)")


def test_out_that_is_a_file_or_too_long(tmp_path, capsys):
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    f = tmp_path / "file"
    f.write_text("mine")
    one_line_exit_2(["train", "--config", str(cfg), "--out", str(f)], capsys, "is a file, not a folder")
    assert f.read_text() == "mine"
    one_line_exit_2(["train", "--config", str(cfg), "--out", str(tmp_path / ("x" * 300))], capsys,
                    "File name too long")


def test_full_disk_is_one_line_and_the_run_restarts_in_place(tmp_path, capsys, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "r" / "checkpoints"))

    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    monkeypatch.setattr(checkpoints, "save_file", full)
    one_line_exit_2(["train", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet"], capsys,
                    "(ENOSPC: No space left on device); free disk space")
    monkeypatch.undo()
    assert not (tmp_path / "r" / "checkpoints" / "latest.json").exists()
    assert main(["train", "--resume", str(tmp_path / "r")]) == 0  # not --quiet: it says it starts over
    assert f"{tmp_path / 'r'} has no checkpoint yet (it was stopped before its first one): starting it over " \
        "from step 0" in capsys.readouterr().out
    assert_whole(tmp_path / "r")


def test_a_second_writer_is_refused_and_a_stale_lock_is_not(run, capsys):
    with RunLock(run):
        one_line_exit_2(resume(run), capsys, f"is being written by another pixelpilot process (pid {os.getpid()})")
    (run / ".lock").write_text("999999\n")  # a crashed writer's pid file: no flock is held on it
    assert main(resume(run)) == 0


def test_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640
    os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o644


def test_manifest_that_is_not_utf8(tmp_path):
    m = tmp_path / "manifest.csv"
    m.write_bytes(b"vehicle,lamp1,lamp2,capture,path\ncar\xff,0,0,0,a.png\n")
    with pytest.raises(PixelpilotError, match=r"manifest .*manifest.csv is not UTF-8 text \(byte 36\)"):
        read_manifest(m)


class _Sleep:
    """A sleep hook that never runs; its saved state is {"phases": N}, read back with int()."""

    def __init__(self):
        self.phases = 0

    def due(self, env_steps):
        return False

    def fields(self):
        return {}

    def state_dict(self):
        return {"phases": self.phases}

    def load_state_dict(self, state):
        self.phases = int(state.get("phases", 0))


def test_a_hook_state_that_does_not_load(tmp_path):
    run = tmp_path / "run"
    train(tiny_config(total=200), run, quiet=True, hooks=TrainHooks(sleep=_Sleep()))
    f = ckpt(run).parent / "step_000000000200" / "state.json"
    state = json.loads(f.read_text())
    assert state["sleep"] == {"phases": 0}
    state["sleep"] = {"phases": "many"}
    f.write_text(json.dumps(state))
    with pytest.raises(PixelpilotError, match=r"state.json: 'sleep' \(the dream phase's state\) does not load "
                                              r"\(ValueError\)"):
        train(tiny_config(total=200), run, resume=True, quiet=True, hooks=TrainHooks(sleep=_Sleep()))


def test_png_decompression_bomb_is_refused_before_decoding(tmp_path):
    import zlib
    ihdr = b"IHDR" + (100_000).to_bytes(4, "big") * 2 + bytes([8, 2, 0, 0, 0])
    png = (b"\x89PNG\r\n\x1a\n" + len(ihdr[4:]).to_bytes(4, "big") + ihdr + zlib.crc32(ihdr).to_bytes(4, "big"))
    (tmp_path / "bomb.png").write_bytes(png)
    m = tmp_path / "manifest.csv"
    m.write_text("vehicle,lamp1,lamp2,capture,path\ncar,0,0,0,bomb.png\n")
    with pytest.raises(PixelpilotError, match=r"row 2: image .*bomb.png is 100000x100000 pixels, more than 67,108,864"):
        load_vehicles([m])


def test_a_run_saved_before_a_key_was_added_resumes_and_setting_it_is_an_edit(run, capsys):
    # as a run saved before network.channels_last existed: its config.yaml without the key, its
    # checkpoint's digest of the config as it was then
    f, state_f = run / "config.yaml", ckpt(run) / "state.json"
    text = f.read_text()
    assert text.count("  channels_last: false\n") == 1
    old = checkpoints.saved_config(run).model_dump(mode="json")
    del old["network"]["channels_last"]
    state = json.loads(state_f.read_text())
    state["config_digest"] = checkpoints.config_digest(checkpoints.config_identity(old))
    state_f.write_text(json.dumps(state))
    f.write_text(text.replace("  channels_last: false\n", ""))
    assert main(resume(run)) == 0 and "was edited" not in capsys.readouterr().err
    assert main(["evaluate", "--run", str(run), "--episodes", "1"]) == 0
    f.write_text(text.replace("channels_last: false", "channels_last: true"))
    one_line_exit_2(resume(run), capsys, "config.yaml was edited after step_000000000600 was saved", folder=run)
