"""``pixelpilot run active-shooting`` end to end on a tiny budget: every file and metric key, the
same episodes for every policy, a rerun that re-evaluates without retraining, and one-line errors
(exit 2, nothing written) for bad ``task:`` values."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pixelpilot.config import load_config
from pixelpilot.config.loader import ConfigError
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs import make_env
from pixelpilot.tasks.active_shooting import TASK
from pixelpilot.tasks.active_shooting.config import split_env
from pixelpilot.tasks.active_shooting.episodes import END_KINDS, Recorder, end_kind, ends_summary, held_shots
from pixelpilot.tasks.registry import TaskOptions, get_task, packaged_config
from pixelpilot.tasks.runner import run_task

BIN = Path(sys.executable).parent
# the whole frame (the face view is the last test's); size 32 needs padding on the Nature CNN's 2nd and 3rd convs (32 -> 7 -> 3 -> 3)
TINY = ["env.kwargs.face_view=0", "env.kwargs.face_range=false", "network.encoders={}", "task.eval_workers=1", "env.kwargs.size=32", "network.conv_padding=[0, 1, 1]", "env.kwargs.max_steps=20", "env.num_envs=2",
        "train.total_timesteps=300", "train.log_interval=100", "train.checkpoint_interval=300",
        "agent.learning_starts=100", "replay.capacity=1000", "eval.interval=150", "eval.episodes=2",
        "task.eval_episodes=4", "task.eval_num_envs=2", "task.trajectory_episodes=2",
        "guide.policy=scripted", "guide.initial_fraction=0.5", "guide.fraction_steps=200"]


def run(options: TaskOptions) -> dict:
    return run_task("active-shooting", options)


def default_config_path():
    return packaged_config(TASK.config)


SPLIT_KEYS = {"mean_distance_error", "mean_angle_error", "mean_reward", "success_rate", "mean_steps"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("as") / "out"
    metrics = run(TaskOptions(out=out, overrides=list(TINY), quiet=True))
    return out, metrics


def test_the_task_is_registered():
    assert get_task("active-shooting") is TASK


def test_writes_every_file_and_metric(tiny_run):
    out, metrics = tiny_run
    for name in ("metrics.json", "report.md", "training_curve.png", "frames.png", "trajectories.png",
                 "run/config.yaml"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "metrics.json").read_text())
    for policy in ("drl", "stay", "scripted"):
        for split in ("train", "test"):
            assert SPLIT_KEYS <= set(saved[policy][split]), (policy, split)
            assert saved[policy][split]["episodes"] == 4
    assert set(saved["goals"]) == {"drl_vs_stay", "drl_vs_scripted"}
    # the tiny run is guided by the scripted controller: metrics and report say so
    assert saved["training"]["guide"] == {"policy": "scripted", "initial_fraction": 0.5, "final_fraction": 0.1,
                                          "fraction_steps": 200}
    assert "Training was guided by the world's `scripted` policy" in (out / "report.md").read_text()
    for g in saved["goals"].values():
        assert isinstance(g["met"], bool) and g["target"].startswith("<=")
    d = {p: saved[p]["test"]["mean_distance_error"] for p in ("drl", "stay", "scripted")}
    assert saved["goals"]["drl_vs_stay"]["value"] == pytest.approx(d["drl"] / d["stay"])
    assert saved["goals"]["drl_vs_stay"]["met"] == (d["drl"] / d["stay"] <= 0.3)
    # the run's config leaves out task:, so a rerun with other task values can resume it
    assert "eval_episodes" not in (out / "run" / "config.yaml").read_text()
    report = (out / "report.md").read_text()
    assert "0.148" in report and "0.605" in report and "![frames](frames.png)" in report


def test_policies_fly_the_same_episodes(tiny_run):
    _, m = tiny_run
    # stay never moves: its final error is the start error, which the scripted controller shares
    stay, scripted = m["stay"]["test"], m["scripted"]["test"]
    assert stay["mean_steps"] == 20 and stay["failure_rate"] == 0.0 and stay["success_rate"] == 0.0
    assert set(stay["per_person_distance_error"]) == set(scripted["per_person_distance_error"])
    # the geometric controller reaches the shot from every start within 20 steps of 0.09 m
    assert scripted["mean_distance_error"] < 0.1 < stay["mean_distance_error"]
    # eq. 4 outside the zone: stay earns 1 - d0 on each of its 20 steps
    assert stay["mean_reward"] == pytest.approx(20 * (1 - stay["mean_distance_error"]))
    assert all(0.0 <= v <= 1.2 for v in stay["per_person_distance_error"].values())


def test_every_episode_has_one_end_and_stay_holds_every_shot(tiny_run):
    out, m = tiny_run
    for policy in ("drl", "stay", "scripted"):
        for split in ("train", "test"):
            ends = m[policy][split]["ends"]
            assert set(ends) <= set(END_KINDS)
            assert sum(e["episodes"] for e in ends.values()) == 4
            assert sum(e["share_of_error"] for e in ends.values()) == pytest.approx(1.0)
    # stay never moves: every episode runs to the step limit, held where it started, d0 from fp
    stay = m["stay"]["test"]
    assert set(stay["ends"]) <= {"step limit, in the zone", "step limit, outside the zone"}
    assert sum(h["episodes"] for h in stay["held_shots"].values()) == 4
    report = (out / "report.md").read_text()
    assert "## How the episodes end" in report and "Where DRL holds its shot" in report


def test_the_recorded_end_offset_is_the_drone_from_fp_at_its_distance_error():
    env = make_env(split_env(load_config(default_config_path(), ["env.kwargs.size=32"]).env, "test"),
                   evaluation=True)
    try:
        rec = Recorder([env])
        _, info = env.reset(seed=5)
        for episode, action in enumerate((0, 2, 4)):   # forward, left, up: off the start pose each time
            _, _, _, _, info = env.step(action)
            rec.on_end(0, episode, info)
            along, across, up = rec.end_offsets[episode]
            assert (along ** 2 + across ** 2 + up ** 2) ** 0.5 == pytest.approx(info["distance_error"], abs=1e-6)
        assert len(set(rec.end_offsets.values())) == 3
    finally:
        env.close()


def test_an_end_is_the_first_failure_that_holds_or_the_step_limit():
    ok = {"collision": False, "face_in_frame": True, "angle_error": 0.05, "distance_error": 0.3, "in_zone": False}
    kind = lambda length, **info: end_kind({**ok, **info}, length, 200, 0.4, 1.13)  # noqa: E731
    assert kind(200) == "step limit, outside the zone"
    assert kind(200, in_zone=True, distance_error=0.05) == "step limit, in the zone"
    assert kind(37, collision=True, face_in_frame=False) == "collision"
    assert kind(37, face_in_frame=False, angle_error=0.5) == "face lost"
    assert kind(37, angle_error=0.5, distance_error=1.2) == "theta > theta2"
    assert kind(37, distance_error=1.2) == "d > d2"
    # at the step limit the episode was truncated, whatever the last pose
    assert kind(200, angle_error=0.5) == "step limit, outside the zone"


def test_ends_and_held_shots_add_up():
    kinds = ["face lost", "step limit, outside the zone", "step limit, outside the zone", "step limit, in the zone"]
    s = ends_summary(kinds, [0.4, 0.2, 0.3, 0.1])
    assert list(s) == ["face lost", "step limit, in the zone", "step limit, outside the zone"]
    assert s["step limit, outside the zone"] == pytest.approx(
        {"episodes": 2, "share": 0.5, "mean_distance_error": 0.25, "share_of_error": 0.5})
    assert s["face lost"]["share_of_error"] == pytest.approx(0.4)
    offsets = [[9.0, 9.0, 9.0], [0.1, -0.05, 0.02], [0.3, 0.01, -0.02], [-0.04, 0.03, 0.0]]
    h = held_shots(["kofi", "kofi", "kofi", "nora"], offsets, kinds)
    # the face-lost episode is not a held shot
    assert h["kofi"] == pytest.approx({"episodes": 2, "along_median": 0.2, "across_abs_median": 0.03,
                                       "up_median": 0.0})
    assert h["nora"]["episodes"] == 1 and h["nora"]["along_median"] == pytest.approx(-0.04)


def test_a_rerun_re_evaluates_without_training(tiny_run):
    out, first = tiny_run
    before = (out / "run" / "progress.jsonl").read_text()
    again = run(TaskOptions(out=out, overrides=[*TINY, "task.eval_episodes=2"], quiet=True))
    assert (out / "run" / "progress.jsonl").read_text() == before   # nothing trained
    assert again["drl"]["test"]["episodes"] == 2
    assert again["checkpoint_step"] == first["checkpoint_step"]


def test_the_splits_in_two_processes_give_the_figures_of_one(tiny_run):
    out, first = tiny_run            # evaluated in this process (TINY: task.eval_workers 1)
    again = run(TaskOptions(out=out, overrides=[*TINY, "task.eval_workers=2"], quiet=True))   # a process per split
    for policy in ("drl", "stay", "scripted"):
        for split in ("train", "test"):
            for key in ("mean_distance_error", "mean_reward", "mean_steps", "action_distribution", "ends",
                        "held_shots"):
                assert again[policy][split][key] == first[policy][split][key], (policy, split, key)


def test_train_false_evaluates_a_stopped_run_as_it_stands(tiny_run, tmp_path):
    out, first = tiny_run
    before = (out / "run" / "progress.jsonl").read_text()
    # a longer budget would resume training; task.train=false evaluates the 300-step run instead
    again = run(TaskOptions(out=out, overrides=[*TINY, "train.total_timesteps=900", "task.train=false"],
                            quiet=True))
    assert (out / "run" / "progress.jsonl").read_text() == before
    assert again["train_env_steps"] == first["train_env_steps"] and again["training"]["total_timesteps"] == 900
    assert "stopped at" in (out / "report.md").read_text()
    with pytest.raises(PixelpilotError, match="no checkpoint"):
        run(TaskOptions(out=tmp_path / "empty", overrides=[*TINY, "task.train=false"], quiet=True))


@pytest.mark.parametrize("override, message", [
    ("task.eval_episodes=0", "task.eval_episodes"),
    ("task.eval_splits=[train]", "must include test"),
    ("task.eval_split=[test]", "task.eval_split"),
    ("task.checkpoint=final", "task.checkpoint"),
])
def test_bad_task_values_fail_in_one_line_before_writing(tmp_path, override, message):
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as exc:
        run(TaskOptions(out=out, overrides=[*TINY, override], quiet=True))
    assert message in str(exc.value) and "\n" not in str(exc.value)
    assert not out.exists()


def test_the_cli_exits_2_with_one_line(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([str(BIN / "pixelpilot"), "run", "active-shooting", "--out", str(out), "--set",
                        "task.eval_episodes=-3"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "task.eval_episodes" in lines[0]
    assert not out.exists()


def test_evaluation_envs_are_the_split_in_eq4_reward_alone_at_the_people_s_own_sizes():
    cfg = load_config(default_config_path(), ["env.kwargs.size=32", "env.eval_kwargs={split: train}",
                                              "env.kwargs.person_scale_jitter=0.1"])
    assert cfg.env.kwargs["shaping"] > 0 and TASK.training_config(cfg, None).task == {} and cfg.task
    env = make_env(split_env(cfg.env, "test"), evaluation=True)
    s = env.unwrapped.settings
    assert s.split == "test" and s.shaping == 0.0 and s.shaping_angle == 0.0 and s.person_scale_jitter == 0.0
    assert make_env(cfg.env).unwrapped.settings.person_scale_jitter == 0.1   # training draws sizes
    train_env = make_env(cfg.env)
    assert set(s.pool).isdisjoint(train_env.unwrapped.settings.pool)
    env.close()
    train_env.close()


def test_with_the_face_view_the_task_trains_a_face_detector_and_plays_drl_on_both_views(tmp_path):
    """env.kwargs.face_view: the DQN trains on the true face view; the task trains the face detector,
    scores it, plays DRL on the view it finds (the goals' figures) and on the true one, same episodes."""
    out = tmp_path / "fv"
    fv = ["env.kwargs.face_view=16", "env.kwargs.face_view_source=64", "task.face_detector.arch=tiny",
          "task.face_detector.frames=32", "task.face_detector.test_frames=16", "task.face_detector.iterations=12",
          "task.face_detector.batch_size=4", "task.face_detector.refine_frames=16", "task.face_detector.refine_steps=5",
          "task.eval_workers=2"]   # the default: the detector loaded per process
    m = run(TaskOptions(out=out, overrides=[*TINY, *fv], quiet=True))
    saved = json.loads((out / "metrics.json").read_text())
    assert (out / "face-detector" / "detector.safetensors").is_file()
    fd = saved["face_detector"]
    assert fd["iterations"] == 12 and fd["test_frames"] == 16 and 0.0 <= fd["person_face_found"] <= 1.0
    assert fd["trained_beside_dqn"] is True and fd["proposals"] == 20
    assert fd["refiner"]["steps"] == 5 and fd["refiner"]["max_offset_px"] == 4.0 and fd["refiner"]["test_crops"] == 64
    assert (out / "face-detector" / "refiner.safetensors").is_file()
    view = saved["drl"]["test"]["face_view"]
    assert view["observations"] >= 4 * 1 and 0.0 <= view["miss_rate"] <= 1.0 and view["refined"] is True
    assert view["first_episodes"] == 4    # true_view_episodes (100) capped at the 4 episodes
    assert view["mean_distance_error_first"] == pytest.approx(saved["drl"]["test"]["mean_distance_error"])
    assert saved["drl_true_view"]["test"]["episodes"] == 4 and "face_view" not in saved["drl_true_view"]["test"]
    assert m["drl_true_view_test_distance_error"] == saved["drl_true_view"]["test"]["mean_distance_error"]
    assert "found by the task's face detector" in saved["face_view"]
    report = (out / "report.md").read_text()
    assert "## Face detector" in report and "DRL on the true face view" in report
    # a rerun finds the detector and the refiner trained and loads them, at another score threshold too
    # (the threshold acts at inference only)
    files = [out / "face-detector" / name for name in ("detector.json", "refiner.json")]
    before = [f.stat().st_mtime_ns for f in files]
    again = run(TaskOptions(out=out, overrides=[*TINY, *fv, "task.train=false", "task.face_detector.threshold=0.3",
                                                "task.eval_workers=1"], quiet=True))
    assert [f.stat().st_mtime_ns for f in files] == before and again["face_detector"]["threshold"] == 0.3


def test_the_detector_trained_beside_the_dqn_is_the_one_trained_here(tmp_path):
    from pixelpilot.tasks.active_shooting.config import FaceDetectorSettings
    from pixelpilot.tasks.active_shooting.face import FOLDER, BackgroundDetector, train_face_detector

    cfg = load_config(default_config_path(), ["env.kwargs.size=32", "env.kwargs.face_view=16",
                                              "env.kwargs.face_view_source=64"])
    fd = FaceDetectorSettings(arch="tiny", frames=24, iterations=6, batch_size=4, refine_frames=16, refine_steps=4)
    threads = torch.get_num_threads()
    try:   # the task trains here on the run's torch threads (1); the child must too, whatever the cores
        torch.set_num_threads(cfg.train.torch_threads)
        train_face_detector(cfg, fd, tmp_path / "here", quiet=True, say=lambda *a: None)
    finally:
        torch.set_num_threads(threads)
    assert BackgroundDetector(cfg, fd, tmp_path / "beside", cfg.train.torch_threads).wait() == 0
    for name in ("detector.safetensors", "refiner.safetensors"):
        weights = [(tmp_path / d / FOLDER / name).read_bytes() for d in ("here", "beside")]
        assert weights[0] == weights[1], name


def test_the_detector_beside_the_dqn_stops_when_the_task_is_killed(tmp_path):
    import os
    import signal
    import time

    script = f"""
import sys, time
from pixelpilot.config import load_config
from pixelpilot.tasks.active_shooting.config import FaceDetectorSettings
from pixelpilot.tasks.active_shooting.face import BackgroundDetector
from pixelpilot.tasks.registry import packaged_config
cfg = load_config(packaged_config("active-shooting.yaml"), ["env.kwargs.size=32", "env.kwargs.face_view=16", "env.kwargs.face_view_source=64"])
b = BackgroundDetector(cfg, FaceDetectorSettings(arch="tiny", frames=24, iterations=100000, batch_size=4), {str(tmp_path)!r})
print(b.process.pid, flush=True)
time.sleep(120)
"""
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)

    def alive(pid):
        try:
            return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0] != "Z"
        except (FileNotFoundError, IndexError):
            return False

    deadline = time.monotonic() + 20
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not alive(child)


def test_the_report_says_what_drl_observed():
    from pixelpilot.tasks.active_shooting.descriptions import face_view_note

    cfg = load_config(default_config_path(), [])
    assert cfg.env.kwargs["face_range"] and "rangefinder" in face_view_note(cfg, {"arch": "small"})
    assert "MLP of its own" in face_view_note(cfg, {"arch": "small"})   # the config's network.encoders.range
    plain = load_config(default_config_path(), ["env.kwargs.face_range=false"])
    note = face_view_note(plain, None)
    assert "rangefinder" not in note and "64 px face view" in note and "true place" in note
    assert face_view_note(load_config(default_config_path(), ["env.kwargs.face_view=0", "env.kwargs.face_range=false"]),
                          None) == "the whole frame"
