"""Export for the field: ONNX with its metadata gives torch's actions; serve drives it from a video."""

import json
import socket
import threading

import cv2
import numpy as np
import pytest
from probe_runs import probe_config

from pixelpilot.cli import main
from pixelpilot.deploy.onnx import read_metadata
from pixelpilot.deploy.serve import OnnxPolicy, frame_to_obs
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import load_policy
from pixelpilot.evaluation.rollout import rollout
from pixelpilot.training.loop import train


class Recorder:
    def __init__(self):
        self.frames = []

    def on_step(self, slot, episode, seen, action, reward, info):
        self.frames.append(seen)


def recorded(run, n=1000):
    """n observations the trained agent actually sees (its own episodes, epsilon 0.3 for variety)."""
    policy = load_policy(run)
    env = make_env(policy.config.env, evaluation=True)
    rec, rng = Recorder(), np.random.default_rng(0)
    rollout([env], lambda o, s, i: policy.act(o, 0.3, rng), list(range(n // 20 + 1)), [rec])
    env.close()
    return policy, rec.frames[:n]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("deploy")
    train(probe_config(1, total=800), root / "one", quiet=True)
    train(probe_config(2, total=400), root / "two", quiet=True)
    return root


def test_onnx_gives_torchs_actions_on_1000_observations(runs, tmp_path, capsys):
    out = tmp_path / "probe.onnx"
    assert main(["export", "--run", str(runs / "one"), "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["inputs"] == ["obs"]
    meta = read_metadata(out)
    assert meta["env_id"] == "pixelpilot/PixelProbe-v0" and meta["observation"] == [
        {"name": "obs", "shape": [3, 16, 16], "dtype": "uint8"}]
    assert meta["action_names"] == ["0", "1", "2", "3"] and meta["checkpoint_step"] >= 800
    policy, frames = recorded(runs / "one")
    assert len(frames) == 1000
    batch = np.stack(frames)
    onnx_policy = OnnxPolicy(out)
    np.testing.assert_array_equal(onnx_policy.act(batch), policy.act(batch))
    np.testing.assert_allclose(onnx_policy.q_values(batch), policy.q_values(batch), rtol=1e-4, atol=1e-5)


def test_a_dict_of_sensors_exports_one_input_per_key(runs, tmp_path):
    out = tmp_path / "two.onnx"
    assert main(["export", "--run", str(runs / "two"), "--out", str(out)]) == 0
    assert [s["name"] for s in read_metadata(out)["observation"]] == ["camera", "lidar"]
    policy, frames = recorded(runs / "two", 200)
    batch = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
    np.testing.assert_array_equal(OnnxPolicy(out).act(batch), policy.act(batch))


def test_serve_decides_every_frame_of_a_video(runs, tmp_path, capsys):
    out = tmp_path / "probe.onnx"
    assert main(["export", "--run", str(runs / "one"), "--out", str(out)]) == 0
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    rng = np.random.default_rng(0)
    for _ in range(12):
        writer.write(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    writer.release()
    capsys.readouterr()
    assert main(["serve", "--model", str(out), "--source", str(video), "--max-frames", "10"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["frame"] for x in lines] == list(range(10)) and all(0 <= x["action"] < 4 for x in lines)
    assert frame_to_obs(np.zeros((64, 48, 3), np.uint8), [3, 16, 16]).shape == (1, 3, 16, 16)


@pytest.mark.parametrize("argv, match", [
    (["export", "--run", "RUNS/nope", "--out", "m.onnx"], "no such run folder"),
    (["export", "--run", "RUNS/one", "--out", "m.txt"], "ending in .onnx"),
    (["serve", "--model", "TMP/none.onnx"], "no such file"),
    (["serve", "--model", "TMP/junk.onnx"], "not a loadable ONNX model"),
    (["serve", "--model", "TMP/ok.onnx", "--source", "TMP/no-video.avi"], "cannot open it"),
])
def test_bad_export_and_serve_input_is_one_line(runs, tmp_path, capsys, argv, match):
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    assert main(["export", "--run", str(runs / "one"), "--out", str(tmp_path / "ok.onnx")]) == 0
    capsys.readouterr()
    argv = [a.replace("RUNS", str(runs)).replace("TMP", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and err.count("\n") == 0
    # an existing export is not replaced without --force
    assert main(["export", "--run", str(runs / "one"), "--out", str(tmp_path / "ok.onnx")]) == 2
    assert "already exists" in capsys.readouterr().err


def _video(path, frames=8):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    rng = np.random.default_rng(1)
    for _ in range(frames):
        writer.write(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    writer.release()
    return path


def test_serve_sends_each_decision_over_udp_and_tcp(runs, tmp_path, capsys):
    model, video = tmp_path / "probe.onnx", _video(tmp_path / "clip.avi")
    assert main(["export", "--run", str(runs / "one"), "--out", str(model)]) == 0
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.settimeout(10)
    capsys.readouterr()
    assert main(["serve", "--model", str(model), "--source", str(video), "--max-frames", "5",
                 "--send", f"udp://127.0.0.1:{udp.getsockname()[1]}"]) == 0
    printed = capsys.readouterr().out.splitlines()
    got = [udp.recv(4096).decode() for _ in range(5)]
    udp.close()
    # the printed line adds wire_ms: the time until the line was on the socket, known only after sending
    sent = [{k: v for k, v in json.loads(p).items() if k != "wire_ms"} for p in printed]
    assert [json.loads(g) for g in got] == sent and all(g.endswith("\n") for g in got)
    assert [json.loads(g)["frame"] for g in got] == list(range(5)) and all("wire_ms" in json.loads(p) for p in printed)

    server = socket.create_server(("127.0.0.1", 0))
    received = []

    def accept():
        conn, _ = server.accept()
        with conn, conn.makefile("r") as f:
            received.extend(f.read().splitlines())

    t = threading.Thread(target=accept)
    t.start()
    assert main(["serve", "--model", str(model), "--source", str(video), "--max-frames", "4",
                 "--send", f"tcp://127.0.0.1:{server.getsockname()[1]}"]) == 0
    t.join(10)
    server.close()
    printed = [{k: v for k, v in json.loads(p).items() if k != "wire_ms"} for p in capsys.readouterr().out.splitlines()]
    assert [json.loads(r) for r in received] == printed and len(received) == 4


@pytest.mark.parametrize("send, match", [("udp://no-port", "write udp://HOST:PORT"),
                                         ("http://127.0.0.1:80", "write udp://HOST:PORT"),
                                         ("tcp://127.0.0.1:PORT", "cannot reach it")])
def test_a_bad_send_target_is_one_line(runs, tmp_path, capsys, send, match):
    model, video = tmp_path / "probe.onnx", _video(tmp_path / "clip.avi", 2)
    assert main(["export", "--run", str(runs / "one"), "--out", str(model)]) == 0
    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # bound, never listening: a connect is refused
    capsys.readouterr()
    argv = ["serve", "--model", str(model), "--source", str(video), "--send", send.replace("PORT", str(s.getsockname()[1]))]
    assert main(argv) == 2
    s.close()
    captured = capsys.readouterr()
    assert match in captured.err and captured.err.strip().count("\n") == 0 and captured.out == ""


def test_a_camera_index_that_does_not_open_is_one_line(runs, tmp_path, capsys):
    model = tmp_path / "probe.onnx"
    assert main(["export", "--run", str(runs / "one"), "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["serve", "--model", str(model), "--source", "57"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--source 57: cannot open it" in err and err.count("\n") == 0
