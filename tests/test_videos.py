"""Episode videos: evaluate --video and attack --video write H.264 MP4s that OpenCV and imageio read back
with one frame per agent step, at the composed size, and a GIF that report.md embeds."""

from __future__ import annotations

import json

import cv2
import imageio
import imageio.v3 as iio
import numpy as np
import pytest
from probe_runs import probe_config

from pixelpilot.cli import main
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.evaluation.record import PANEL_HEIGHT, human_view, shows_a_sensor
from pixelpilot.reporting.video import GIF_FRAMES, GIF_STRIDE, LINE_PX, FrameWorker, compose, panel
from pixelpilot.tasks.common import task_videos
from pixelpilot.training.loop import train
from pixelpilot.worlds.navigation.env import NavigationEnv

STRIP = 2 * LINE_PX + 4  # the text strip under the panels
EPISODE = 20  # PixelProbe's episode length


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("videos")
    train(probe_config(1, total=400), root / "probe", quiet=True)
    return root / "probe"


def read_back(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    cap.release()
    reader = imageio.get_reader(str(path))
    meta, frames = reader.get_meta_data(), [f for f in reader]
    reader.close()
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")  # what browsers play
    assert len(frames) == n and frames[0].shape[1::-1] == size
    return n, size, frames


def test_evaluate_video_writes_one_h264_mp4_per_episode(run, capsys):
    assert main(["evaluate", "--run", str(run), "--episodes", "3", "--video", "2", "--force"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [p.rsplit("/", 1)[1] for p in out["videos"]] == ["episode_1000000.mp4", "episode_1000001.mp4"]
    metrics = json.loads((run / "metrics.json").read_text())
    assert [v["seed"] for v in metrics["videos"]] == [1000000, 1000001] and metrics["episodes"] == 3
    for v in metrics["videos"]:
        n, size, _ = read_back(run / "videos" / v["mp4"])
        # one frame per step; the 16 px sensor scaled to the panel height, shown once: the probe's render is
        # that very image (shows_a_sensor)
        assert n == v["frames"] == EPISODE and size == (PANEL_HEIGHT, PANEL_HEIGHT + STRIP)
        gif = iio.imread(run / "videos" / v["gif"])
        assert gif.shape == (EPISODE // 2, (PANEL_HEIGHT + STRIP) // 2, PANEL_HEIGHT // 2, 3)
    assert not (run / "videos" / "episode_1000002.mp4").exists()


@pytest.mark.parametrize("command", [["evaluate", "--run", "RUN"], ["attack", "--run", "RUN", "--out", "OUT"]])
def test_a_negative_video_count_is_one_line_and_exit_2(run, tmp_path, capsys, command):
    before = sorted(p.name for p in run.iterdir())
    argv = [str(run) if a == "RUN" else str(tmp_path / "attack") if a == "OUT" else a for a in command]
    assert main([*argv, "--video", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--video -1: give the number of episodes to record" in err and err.count("\n") == 0
    assert sorted(p.name for p in run.iterdir()) == before and not (tmp_path / "attack").exists()


def test_recording_does_not_change_the_evaluation(run):
    """The frames are drawn and encoded beside the rollout: the same episodes, figure for figure."""
    plain = evaluate_run(run, episodes=3, write=False)
    recorded = evaluate_run(run, episodes=3, write=False, video=3)
    videos = recorded.pop("videos")
    assert [v["frames"] for v in videos] == [EPISODE] * 3 and recorded == plain


def tensorboard_images(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(run_dir / "tb"), size_guidance={"images": 0})
    ea.Reload()
    return {tag: ea.Images(tag) for tag in ea.Tags()["images"]}


def test_periodic_evaluations_log_a_clip_to_tensorboard_when_asked(run, tmp_path):
    assert tensorboard_images(run) == {}  # off by default
    cfg = probe_config(1, total=400)
    cfg = cfg.model_copy(update={"eval": cfg.eval.model_copy(update={"interval": 200, "episodes": 2,
                                                                     "tensorboard_video": True})})
    train(cfg, tmp_path / "r", quiet=True)
    clips = tensorboard_images(tmp_path / "r")["eval/episode"]
    assert [c.step for c in clips] == [200, 400]
    gif = clips[-1].encoded_image_string
    assert gif[:6] == b"GIF89a" and (clips[-1].width, clips[-1].height) == (PANEL_HEIGHT // 2,
                                                                          (PANEL_HEIGHT + STRIP) // 2)
    assert iio.imread(gif, index=None).shape[0] == EPISODE // 2  # every second step of the episode
    assert not (tmp_path / "r" / "videos").exists()


def test_attack_video_puts_clean_and_attacked_side_by_side(run, tmp_path):
    out = tmp_path / "attack"
    assert main(["attack", "--run", str(run), "--out", str(out), "--attack", "noise:std=40", "--episodes", "2",
                 "--video", "1", "--no-sensor-table"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    (v,) = metrics["videos"]
    assert v["attack"] == "noise:std=40" and v["seed"] == metrics["seeds"][0]
    n, size, frames = read_back(out / "videos" / v["mp4"])
    # clean: sensor + view; attacked: sensor + |perturbation| + view; a 4 px white gap between them
    assert n == EPISODE and size == (5 * PANEL_HEIGHT + 4, PANEL_HEIGHT + STRIP)
    gap = frames[5][:PANEL_HEIGHT, 2 * PANEL_HEIGHT: 2 * PANEL_HEIGHT + 4]
    assert gap.mean() > 240  # (H.264 blurs the edges a little)
    perturbation = frames[5][40:PANEL_HEIGHT, 4 * PANEL_HEIGHT + 4 - PANEL_HEIGHT: 4 * PANEL_HEIGHT + 4]
    assert perturbation.mean() > 20  # noise is on: the stretched difference is visible
    report = (out / "report.md").read_text()
    assert f"[![noise:std=40, seed {v['seed']}" in report and f"](videos/{v['gif']})](videos/{v['mp4']})" in report


def test_panels_show_the_newest_frame_of_a_stack_and_vectors_as_text():
    stack = np.zeros((9, 8, 8), np.uint8)
    stack[6:] = 200  # the newest RGB frame of three
    p = panel(stack, 32)
    assert p.shape == (32, 32, 3) and (p == 200).all()
    grey = panel(np.full((1, 4, 6), 90, np.uint8), 32)  # CHW grey
    assert grey.shape == (32, 48, 3) and (grey == 90).all()
    text = panel(np.array([0.5, -1.25], np.float32), 40, "range")
    assert text.shape == (40, 220, 3) and text.max() > 200
    frame = compose([p, grey], ["a", "b"])
    assert frame.shape == (32 + STRIP, 80, 3) and frame.shape[0] % 2 == 0 and frame.shape[1] % 2 == 0


def test_panels_shrink_without_aliasing():
    """A view shrunk by more than half is averaged (area), so a one-pixel checkerboard turns grey; one
    shrunk a little (the drone's 200 px view to 192) is interpolated and keeps a smooth ramp."""
    board = ((np.indices((576, 576)).sum(0) % 2) * 255).astype(np.uint8)
    grey = panel(np.repeat(board[:, :, None], 3, axis=2), 192, chw=False)
    assert grey.shape == (192, 192, 3) and 100 <= grey.min() and grey.max() <= 155  # linear: 0 and 255
    ramp = np.repeat(np.linspace(0, 255, 200, dtype=np.float32)[:, None], 300, axis=1).astype(np.uint8)
    shrunk = panel(np.repeat(ramp[:, :, None], 3, axis=2), 192, chw=False)
    want = np.linspace(0, 255, 192)[:, None]
    assert shrunk.shape == (192, 288, 3) and np.abs(shrunk[:, :, 0] - want).max() <= 3


def test_the_navigation_world_gives_its_top_down_view():
    env = NavigationEnv(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    view = human_view(env)
    assert view is not None and view.ndim == 3 and view.shape[2] == 3 and view.dtype == np.uint8
    assert shows_a_sensor(view, obs)  # the top-down map is what the agent sees: a video shows it once
    assert GIF_FRAMES == 60


def test_a_view_that_is_a_sensor_pixel_for_pixel_is_shown_once():
    cam = np.arange(3 * 4 * 5, dtype=np.uint8).reshape(3, 4, 5)
    assert shows_a_sensor(cam.transpose(1, 2, 0).copy(), cam)
    assert shows_a_sensor(cam.transpose(1, 2, 0).copy(), {"range": np.zeros(3, np.float32), "camera": cam})
    other = cam.transpose(1, 2, 0).copy()
    other[0, 0, 0] += 1
    assert not shows_a_sensor(other, cam) and not shows_a_sensor(cam.transpose(2, 1, 0).copy(), cam)


def test_the_worker_keeps_frame_order_across_batches_and_gifs_every_second_frame(tmp_path):
    """More frames than one batch to the worker holds: the MP4 has them all, in order; the GIF every
    GIF_STRIDE-th of the first GIF_FRAMES * GIF_STRIDE, from its own ffmpeg."""
    n, h, w = 3 * GIF_FRAMES * GIF_STRIDE, 64, 96
    per_batch = FrameWorker.BATCH_BYTES // (h * w * 3)
    assert n > 4 * per_batch
    levels = [int(v) for v in np.linspace(16, 235, n)]  # frame i's grey level: its place in the episode
    worker = FrameWorker().start()
    try:
        key = worker.open(tmp_path / "order.mp4", 10.0)
        for v in levels:
            worker.frame(key, "frame", np.full((h, w, 3), v, np.uint8))
        worker.close(key)
        (r,) = worker.results().values()
    finally:
        worker.shutdown()
    assert r["frames"] == n and r["error"] is None
    got, size, frames = read_back(r["mp4"])
    assert got == n and size == (w, h)
    assert np.abs(np.array([f.mean() for f in frames]) - levels).max() < 3
    gif = iio.imread(r["gif"], index=None)
    assert gif.shape == (GIF_FRAMES, h // 2, w // 2, 3)
    assert np.abs(gif.reshape(GIF_FRAMES, -1).mean(axis=1) - levels[: 2 * GIF_FRAMES: 2]).max() < 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["order.gif", "order.mp4"]  # no partial files left


def test_a_tasks_report_shows_eval_video_episodes(run, tmp_path):
    policy = load_policy(run)
    cfg = policy.config.model_copy(update={"eval": policy.config.eval.model_copy(update={"video_episodes": 1})})
    videos, lines = task_videos(policy, cfg, tmp_path)
    assert [v["mp4"] for v in videos] == ["episode_1000000.mp4"] and (tmp_path / "videos" / "episode_1000000.gif").is_file()
    assert lines[0] == "## Videos" and "[![seed 1000000: return 20, 20 steps](videos/episode_1000000.gif)]" \
        "(videos/episode_1000000.mp4)" in lines
    off = cfg.model_copy(update={"eval": cfg.eval.model_copy(update={"video_episodes": 0})})
    assert task_videos(policy, off, tmp_path / "none") == ([], []) and not (tmp_path / "none").exists()
