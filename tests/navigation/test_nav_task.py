import json

import cv2

from pixelpilot.cli import main
from pixelpilot.tasks.navigation import steps_to_target, table2

TINY = ["--set", "train.total_timesteps=1200", "--set", "eval.interval=600", "--set", "eval.episodes=4",
        "--set", "agent.learning_starts=300", "--set", "task.eval_episodes=6", "--set", "env.kwargs.size=16",
        "--set", "env.kwargs.grid=8", "--set", "env.kwargs.max_steps=20", "--set", "task.table2_block=10",
        "--set", "task.dream={wake_steps: 400, start_steps: 400, fit_steps: 6, refresh_steps: 2, frames: 64, "
                 "pool_size: 8, min_layouts: 1, diffusion: {image_size: 16, block_out_channels: [8, 16], "
                 "norm_num_groups: 4, batch_size: 8, sample_steps: 3}}"]


def test_run_navigation_dream_end_to_end(tmp_path):
    out = tmp_path / "nav"
    assert main(["run", "navigation", "--dream", "--quiet", "--out", str(out), *TINY]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in ("success_rate", "collision_rate", "mean_reward", "mean_steps", "real_env_steps",
                "dream_env_steps", "dream_valid_fraction"):
        assert key in m, key
    assert m["real_env_steps"] >= 1200
    assert 0.0 <= m["success_rate"] <= 1.0 and 0.0 <= m["dream_valid_fraction"] <= 1.0
    assert m["sleep_phases"] >= 2 and m["eval_episodes"] == 6
    for name in ("report.md", "training_curve.png", "success.png", "trajectories.png", "dreams.png"):
        assert (out / name).is_file(), name
    assert (out / "run" / "dream" / "model" / "dream.json").is_file()
    report = (out / "report.md").read_text()
    assert "Table 2" in report and "dream samples" in report
    # the runner's videos (eval.video_episodes, default 2): the first evaluation seeds, one frame a step,
    # each GIF linked to its MP4 at the end of the report
    videos = m["videos"]
    assert [v["seed"] for v in videos] == [1_000_000, 1_000_001]
    for v in videos:
        cap = cv2.VideoCapture(str(out / "videos" / v["mp4"]))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert n == v["frames"] and 1 <= n <= 20 and (out / "videos" / v["gif"]).is_file()
        assert f"[![seed {v['seed']}: return" in report and f"](videos/{v['gif']})](videos/{v['mp4']})" in report
    assert report.rstrip().splitlines()[-1].endswith(f"(videos/{videos[-1]['mp4']})")
    # a second call resumes the finished run and only re-evaluates
    assert main(["run", "navigation", "--dream", "--quiet", "--out", str(out), *TINY]) == 0


def test_bad_dream_config_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["run", "navigation", "--dream", "--quiet", "--out", str(tmp_path / "x"),
               "--set", "task.dream.wake_steps=0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "task.dream.wake_steps" in err[0]
    assert not (tmp_path / "x").exists()


def test_sleep_phase_plays_dream_layouts_and_trains_the_learner(tmp_path):
    import numpy as np
    from pixelpilot.agents.dqn import DQNLearner
    from pixelpilot.config import config_from_dict
    from pixelpilot.dreams.diffusion import DiffusionConfig
    from pixelpilot.dreams.parse import parse_frames
    from pixelpilot.dreams.schedule import DreamConfig, DreamSchedule
    from pixelpilot.worlds.navigation.env import NavigationVectorEnv
    from pixelpilot.worlds.navigation.layout import WorldSpec, frame_chw, generate_layout
    from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
    from pixelpilot.training.collector import Collector

    kw = {"size": 16, "grid": 8, "max_steps": 20}
    cfg = config_from_dict({"env": {"id": "pixelpilot/Navigation-v0", "kwargs": kw},
                            "network": {"name": "navigation", "filters": [8, 8], "fc_size": 32},
                            "agent": {"batch_size": 16, "train_freq": 1, "target_update_interval": 100}})
    real_env = NavigationVectorEnv(num_envs=2, **kw)
    real = ReplayBuffer(real_env.single_observation_space, ReplaySettings(2000, 2), verbose=False)
    col = Collector(real_env, real)
    col.reset(seed=0)
    for _ in range(100):
        col.step(np.random.default_rng(0).integers(0, 4, 2))
    learner = DQNLearner(real_env.single_observation_space, real_env.single_action_space, cfg.agent, cfg.network)
    dream = DreamConfig(wake_steps=300, start_steps=0, refresh_every=100, pool_size=4, min_layouts=1, learning_starts=50,
                        diffusion=DiffusionConfig(image_size=16, block_out_channels=[8, 16], norm_num_groups=4,
                                                  batch_size=8, sample_steps=2))
    sched = DreamSchedule(cfg, dream, tmp_path, say=lambda *a: None)
    assert sched.due(0)
    sched.run(learner, real, 0, 0.5)          # first phase: fits, samples, parses (few valid this early)
    assert (tmp_path / "dream" / "model" / "dream.json").is_file() and sched.sampled == 4
    # the next phase does not refit (refresh_every=100): give it layouts as the parser makes them
    spec = WorldSpec(size=16, grid=8)
    sched.layouts = [r.layout for r in parse_frames(np.stack([frame_chw(generate_layout(s, spec), spec)
                                                              for s in range(5)]), spec)]
    assert len(sched.layouts) == 5
    before = learner.num_updates
    info = sched.run(learner, real, 300, 0.5)
    assert info["dream_env_steps"] >= 300 and info["dream_episodes"] > 0
    assert learner.num_updates > before and len(sched.replay) >= 300
    assert not sched.due(300) and sched.due(600)
    state = sched.state_dict()
    again = DreamSchedule(cfg, dream, tmp_path, say=lambda *a: None)
    again.load_state_dict(state)
    assert again.phases == 2 and again.model is not None and again.dream_steps == sched.dream_steps


def test_table2_blocks_and_steps_to_target():
    eps = [{"step": 10 * i, "return": float(i)} for i in range(250)]
    rows = table2(eps, 100)
    assert [r["episode"] for r in rows] == [99, 199] and rows[0]["reward"] == 49.5
    evals = [{"step": 1, "success_rate": 0.5}, {"step": 2, "success_rate": 0.91}, {"step": 3, "success_rate": 0.2}]
    assert steps_to_target(evals, 0.9) == 2 and steps_to_target(evals, 0.95) is None


def test_bad_env_argument_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    rc = main(["run", "navigation", "--quiet", "--out", str(tmp_path / "y"), "--set", "env.kwargs.actions=5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].endswith("Navigation-v0 argument actions=5 is invalid; pass 4 or 8")
    assert not (tmp_path / "y").exists()
