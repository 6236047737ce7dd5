"""`pixelpilot run atari` at a tiny budget, the published scores table, and the replay at Atari scale."""

import json

import cv2
import gymnasium as gym
import numpy as np
import pytest

from pixelpilot.cli import main
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.tasks.atari import game_name, normalised, reference_scores


def test_game_names_and_the_published_scores():
    assert [game_name(i) for i in ("ALE/Breakout-v5", "ALE/MontezumaRevenge-v5", "ALE/UpNDown-v5")] == [
        "breakout", "montezuma_revenge", "up_n_down"]
    assert reference_scores("ALE/Breakout-v5") == {"random": 1.7, "human": 30.5}
    assert reference_scores("ALE/Pong-v5") == {"random": -20.7, "human": 14.6}
    assert normalised(30.5, reference_scores("ALE/Breakout-v5")) == pytest.approx(1.0)
    assert normalised(16.1, reference_scores("ALE/Breakout-v5")) == pytest.approx(0.5)
    assert reference_scores("ALE/NoSuchGame-v5") is None and normalised(3.0, None) is None


def test_the_task_at_a_tiny_budget(tmp_path, capsys):
    pytest.importorskip("ale_py")
    pytest.importorskip("envpool")
    out = tmp_path / "atari"
    sets = ["env.id=ALE/Breakout-v5", "train.total_timesteps=256", "agent.num_steps=16", "eval.interval=0",
            "task.eval_episodes=2", "env.kwargs.max_num_frames_per_episode=400", "train.device=cpu",
            "train.log_interval=64"]
    argv = ["run", "atari", "--out", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["game"] == "breakout" and m["episodes"] == 2 and m["reference"] == {"random": 1.7, "human": 30.5}
    assert m["human_normalised"] == pytest.approx((m["mean_return"] - 1.7) / (30.5 - 1.7))
    # the protocol as the evaluation env holds it: v5's sticky actions, 30 no-ops; 400 frames is not standard
    assert m["protocol"] == {"repeat_action_probability": 0.25, "noop_max": 30, "max_frames": 400,
                             "frame_skip": 4, "standard": False}
    assert all(length <= 100 for length in [m["mean_length"]])   # 400 frames = 100 agent steps at most
    assert m["train_env_steps"] >= 256 and "Mnih et al. 2015" in m["scores_source"]
    frames = cv2.imread(str(out / "frames.png"), cv2.IMREAD_GRAYSCALE)
    assert frames.shape == (88 * 3, 4 * 88 * 3)      # 4 frames of 84x84 (2 px border), scaled 3x
    report = (out / "report.md").read_text()
    assert "NOT the standard protocol" in report and "human-normalised" in report
    assert (out / "learning_curve.png").stat().st_size > 0


def test_the_task_refuses_a_game_that_is_not_ale(tmp_path, capsys):
    code = main(["run", "atari", "--out", str(tmp_path / "x"), "--set", "env.id=CartPole-v1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "set env.id=ALE/<Game>-v5" in err
    assert not (tmp_path / "x").exists()


def test_a_million_atari_frames_are_stored_once(capsys):
    """1M transitions of 4 stacked 84x84 frames: the buffer holds one frame each, its arrays within 1.05x
    the frames' own bytes (np.zeros maps the pages lazily: the 6.6 GiB are not touched here)."""
    space = gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    buf = ReplayBuffer(space, ReplaySettings(1_000_000, 1, frame_stack=4, max_memory_fraction=1.0), verbose=True)
    line = capsys.readouterr().out.strip()
    frames = 1_000_000 * 84 * 84
    arrays = sum(a.nbytes for a in (*buf.frames.values(), buf.actions, buf.rewards, buf.terminated, buf.ended,
                                    buf.valid, buf.demo))
    assert buf.frame_bytes == frames and arrays <= 1.05 * frames and buf.nbytes <= 1.05 * frames
    assert line.startswith("replay: 1,000,000 transitions, one frame each (obs 84x84 uint8) = 6.6 GiB (1.002x the "
                           "frames' own 6.6 GiB) of ")


def test_a_replay_the_machine_cannot_hold_is_refused_in_one_line():
    space = gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    with pytest.raises(PixelpilotError, match=r"replay.capacity=1,000,000,000 needs 6.4 TiB but only .* lower "
                                              r"replay.capacity to at most"):
        ReplayBuffer(space, ReplaySettings(1_000_000_000, 1, frame_stack=4), verbose=False)
