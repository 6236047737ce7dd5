"""Issue 41: serve on files from elsewhere (ONNX metadata checked against the graph before the first
frame, camera and host bounds), code named in a run's config (no import outside pixelpilot and
gymnasium unless trusted), and file modes (checkpoints follow the umask). On main at f07335d:
tampered metadata gave tracebacks, ``builtins:print``-style plug-ins of a loaded run were imported,
and safetensors files were 0600."""

from __future__ import annotations

import json
import os
import stat
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import tiny_config, write_config
from pixelpilot.cli import main
from pixelpilot.config import load_config
from pixelpilot.core import trust
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_text, current_umask
from pixelpilot.runs.checkpoints import check_config_code, save_tensors
from round2 import copy_run, refused, trained  # noqa: F401  (trained: a fixture)


@pytest.fixture(scope="module")
def model(trained, tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "m.onnx"
    assert main(["export", "--run", str(trained), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "v.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 32))
    for i in range(3):
        writer.write(np.full((32, 32, 3), 40 * i, np.uint8))
    writer.release()
    return path


def tampered(model: Path, dst: Path, key: str, value) -> Path:
    proto = onnx.load(str(model))
    for p in proto.metadata_props:
        if p.key == f"pixelpilot.{key}":
            p.value = json.dumps(value)
    onnx.save(proto, str(dst))
    return dst


def _raw(model: Path, dst: Path, key: str, text: str) -> Path:
    proto = onnx.load(str(model))
    for p in proto.metadata_props:
        if p.key == f"pixelpilot.{key}":
            p.value = text
    onnx.save(proto, str(dst))
    return dst


# ---------------------------------------------------------------------------------------- serve
# CartPole's model: one float32 input "obs" of shape [4], two actions (serve then says it drives
# cameras only: every tampering below must be caught before that, by the graph check)
TAMPERED = [
    ("observation", [{"name": "camera", "shape": [4], "dtype": "float32"}], "names ['camera']"),
    ("observation", [{"name": "obs", "shape": [3, 64, 64], "dtype": "uint8"}], "declared [3, 64, 64]"),
    ("observation", [{"name": "obs", "shape": [4], "dtype": "uint8"}], "declared 'uint8'"),
    ("observation", [{"name": "obs", "shape": [-4], "dtype": "float32"}], "not a list of sizes"),
    ("observation", {"obs": 1}, "'observation' is not a list"),
    ("observation", [], "'observation' is not a list"),
    ("action_names", ["left"], "1 action names but the graph's q output"),
    ("action_names", "left,right", "'action_names' is not a list"),
    ("action_names", [1, 2], "'action_names' is not a list"),
]


@pytest.mark.parametrize("key, value, words", TAMPERED)
def test_tampered_onnx_metadata_is_one_line_before_the_first_frame(model, video, tmp_path, capsys, key, value, words):
    bad = tampered(model, tmp_path / "bad.onnx", key, value)
    refused(["serve", "--model", bad, "--source", video], capsys, "does not match its graph", words)
    assert capsys.readouterr().out == ""  # no frame was decided


def test_metadata_that_is_not_json_is_one_line(model, video, tmp_path, capsys):
    bad = _raw(model, tmp_path / "bad.onnx", "observation", "{not json")
    refused(["serve", "--model", bad, "--source", video], capsys, "its metadata does not read")


@pytest.mark.parametrize("argv, words", [
    (["--source", "99999999999"], "a camera index is 0 to 1023"),
    (["--source", "no-such-video.avi"], "no such video file"),
    (["--send", "udp://" + "a" * 300 + ":9000"], "is not a host name"),
    (["--send", "udp://a..b:9000"], "is not a host name"),
])
def test_a_camera_index_or_host_out_of_range_is_one_line(model, capsys, argv, words):
    refused(["serve", "--model", model, *argv], capsys, words)


json_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-3, 70000), st.text(max_size=6),
                                     st.floats(allow_nan=False, allow_subnormal=False)),
                           lambda kids: st.one_of(st.lists(kids, max_size=3),
                                                  st.dictionaries(st.sampled_from(["name", "shape", "dtype", "x"]),
                                                                  kids, max_size=4)), max_leaves=10)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["observation", "action_names"]), value=json_values)
def test_any_tampered_metadata_is_one_line_or_served(model, video, capsys, key, value):
    """Whatever JSON the observation spec or the action names are replaced by: serve stops with one line
    before the first frame (a CartPole model is no camera model, so even the untampered one would);
    never a traceback."""
    with tempfile.TemporaryDirectory() as d:
        bad = tampered(model, Path(d) / "bad.onnx", key, value)
        rc = main(["serve", "--model", str(bad), "--source", str(video)])
        out, err = capsys.readouterr()
        assert rc == 2 and out == "" and err.startswith("pixelpilot: error: ") and err.count("\n") == 1, err


# ---------------------------------------------------------------------------------- code named in a config
@pytest.fixture
def no_trust(monkeypatch):
    """A clean trust state (the CLI's --trust-code and a user's config change the environment)."""
    for var in (trust.TRUST_ALL_VAR, trust.ALLOW_VAR):
        monkeypatch.setenv(var, "")  # recorded, so the teardown restores what was there before
        monkeypatch.delenv(var)
    return monkeypatch


def planted_module(folder: Path, name: str) -> Path:
    """A module that leaves a marker file when imported: the proof that a config ran its code."""
    marker = folder / f"{name}.imported"
    (folder / f"{name}.py").write_text(f"from pathlib import Path\nPath({str(marker)!r}).write_text('ran')\n"
                                       "def Net(*a, **k):\n    raise RuntimeError('not a network')\n")
    return marker


@pytest.mark.parametrize("key", ["network.name", "network.encoders.obs", "env.id"])
@pytest.mark.parametrize("command", ["evaluate", "attack", "export", "resume", "defend"])
def test_a_plugin_named_by_someone_elses_run_is_not_imported(trained, tmp_path, capsys, no_trust, key, command):
    name = f"planted_{abs(hash((key, command))) % 10**8}"
    marker = planted_module(tmp_path, name)
    no_trust.syspath_prepend(str(tmp_path))
    run = copy_run(trained, tmp_path / "run")
    data = yaml.safe_load((run / "config.yaml").read_text())
    if key == "network.name":
        data["network"]["name"] = f"{name}:Net"
    elif key == "env.id":
        data["env"]["id"] = f"{name}:CartPole-v1"
    else:
        data["network"]["encoders"] = {"obs": f"{name}:Net"}
    (run / "config.yaml").write_text(yaml.safe_dump(data))
    argv = {"evaluate": ["evaluate", "--run", run], "attack": ["attack", "--run", run, "--out", tmp_path / "a"],
            "export": ["export", "--run", run, "--out", tmp_path / "m.onnx"],
            "resume": ["train", "--resume", run, "--quiet"],
            "defend": ["defend", "--run", run, "--defense", "augment", "--out", tmp_path / "d"]}[command]
    refused(argv, capsys, f"{key} names code in module '{name}'", "--trust-code",
            f"{trust.ALLOW_VAR}={name}", folder=run)
    assert not marker.exists()
    if command == "evaluate" and key != "network.encoders.obs":  # (CartPole has no sensor keys to build)
        # the user says so: the module is imported (the run may then load, or not: its network is no network)
        assert main([*map(str, argv), "--trust-code"]) in (0, 2) and marker.exists()
        marker.unlink()
        sys.modules.pop(name, None)
        no_trust.delenv(trust.TRUST_ALL_VAR)
        no_trust.setenv(trust.ALLOW_VAR, name)
        assert main(list(map(str, argv))) in (0, 2) and marker.exists()
        capsys.readouterr()


def test_the_users_own_config_may_name_its_plugin(tmp_path, no_trust):
    """``train --config`` with a plug-in stays allowed, and its run then loads in the same process."""
    cfg = load_config(None, ["network.name=mine.nets:Tower", "env.id=mine_envs:Box-v0"])
    check_config_code(cfg, tmp_path / "config.yaml")  # trusted: the user's own config named them
    assert os.environ[trust.ALLOW_VAR] == "mine.nets,mine_envs"


@settings(max_examples=60, deadline=None)
@given(module=st.from_regex(r"[a-z_][a-z0-9_]{0,8}(\.[a-z_][a-z0-9_]{0,5}){0,2}", fullmatch=True),
       allowed=st.lists(st.from_regex(r"[a-z_][a-z0-9_]{0,8}", fullmatch=True), max_size=3))
def test_only_pixelpilot_gymnasium_and_allowed_packages_are_trusted(module, allowed):
    env = {trust.ALLOW_VAR: ",".join(allowed)}
    old = {k: os.environ.pop(k, None) for k in (trust.ALLOW_VAR, trust.TRUST_ALL_VAR)}
    try:
        os.environ.update(env)
        root = module.split(".")[0]
        expect = root in (*trust.TRUSTED, *allowed)
        assert trust.is_trusted(module) == expect
        if not expect:
            with pytest.raises(PixelpilotError, match=f"names code in module '{module}'"):
                trust.check_module(module, "network.name", "run/config.yaml")
    finally:
        for k, v in old.items():
            os.environ.pop(k, None)
            if v is not None:
                os.environ[k] = v


# ---------------------------------------------------------------------------------------- file modes
def test_checkpoints_follow_the_umask(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", tiny_config(total=200))
    old = os.umask(0o027)
    try:
        assert main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    finally:
        os.umask(old)
    files = [p for p in (tmp_path / "run" / "checkpoints").rglob("*") if p.is_file()]
    modes = {str(p.relative_to(tmp_path / "run")): stat.S_IMODE(p.stat().st_mode) for p in files}
    assert any(k.endswith("model.safetensors") for k in modes) and any("best" in k for k in modes)
    assert set(modes.values()) == {0o640}, modes


@settings(max_examples=20, deadline=None)
@given(umask=st.integers(0, 0o777))
def test_every_writer_gives_the_umasks_mode(umask):
    with tempfile.TemporaryDirectory() as d:
        old = os.umask(umask)
        try:
            assert current_umask() == umask
            save_tensors({"w": torch.ones(2)}, Path(d) / "w.safetensors")
            atomic_write_text(Path(d) / "t.txt", "x")
        finally:
            os.umask(old)
        for f in ("w.safetensors", "t.txt"):
            assert stat.S_IMODE((Path(d) / f).stat().st_mode) == 0o666 & ~umask

