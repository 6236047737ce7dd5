"""``pixelpilot run driving`` end to end on a tiny budget: every file and metric key, the three
policies on the same held-out roads, the attack study's report with its per-sensor table, a rerun
that re-evaluates without retraining, the paper's findings as pure rules, and one-line errors (exit
2, nothing written) for bad ``task:`` values."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pixelpilot.config.loader import ConfigError
from pixelpilot.tasks.driving import TASK
from pixelpilot.tasks.driving.attacks import finding_a, finding_b, paper_grid, replay_record
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.runner import run_task

BIN = Path(sys.executable).parent
# size 32 needs padding on the 2nd and 3rd convs (32 -> 7 -> 3 -> 3); 30 frames = 10 env steps

def run(options: TaskOptions) -> dict:
    return run_task("driving", options)


TINY = ["env.kwargs.size=32", "network.conv_padding=[0, 1, 1]", "network.filters=[8, 8, 8]", "network.fc_size=32",
        "env.kwargs.max_frames=30", "env.kwargs.lidar_channels=2", "env.kwargs.lidar_azimuth=16",
        "env.kwargs.vehicles=3", "env.kwargs.pedestrians=1", "env.kwargs.num_roads=2",
        "train.total_timesteps=150", "train.log_interval=50", "train.checkpoint_interval=150",
        "agent.learning_starts=50", "agent.batch_size=8", "replay.capacity=500", "eval.interval=75",
        "eval.episodes=1", "eval.confirm_episodes=2", "task.eval_episodes=2", "task.eval_num_roads=3",
        "task.attack_episodes=1",
        "task.trajectory_episodes=2", "task.strip_frames=2", "guide.policy=lane_keeper", "guide.fraction_steps=100",
        "env.eval_kwargs.aeb=true"]   # the checkpoint picked for the car with its AEB (the attacks must still drop it)
POLICY_KEYS = {"mean_return", "return_ci95", "mean_speed_kmh", "mean_speed_kmh_ci95", "collision_rate",
               "collision_rate_ci95", "off_road_rate", "off_road_rate_ci95", "route_completion",
               "route_completion_ci95", "success_rate", "success_rate_ci95", "episodes", "road_seeds"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("driving") / "out"
    metrics = run(TaskOptions(out=out, overrides=list(TINY), quiet=True))
    return out, metrics


def test_the_task_is_registered():
    assert get_task("driving") is TASK


def test_writes_every_file_and_metric(tiny_run):
    # the tiny run is guided by the lane keeper: metrics and report say so
    out, metrics = tiny_run
    assert metrics["train"]["guide"]["policy"] == "lane_keeper"
    assert "Training was guided by the world's `lane_keeper` policy" in (out / "report.md").read_text()
    out, metrics = tiny_run
    for name in ("metrics.json", "report.md", "training_curve.png", "frames.png", "trajectories.png",
                 "run/config.yaml", "attack/report.md", "attack/metrics.json", "attack/fig3_dos.png",
                 "attack/fig4_dos_sensors.png", "attack/fig5_replay.png", "attack/actions.png",
                 "attack/seeds-2/report.md"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "metrics.json").read_text())
    assert list(saved["policies"]) == ["dqn", "dqn_aeb", "lane_keeper", "random"]   # task.aeb is on by default
    for policy in ("dqn", "dqn_aeb", "lane_keeper", "random"):
        m = saved["policies"][policy]
        assert POLICY_KEYS <= set(m), policy
        assert m["episodes"] == 2
        lo, hi = m["route_completion_ci95"]
        assert lo <= m["route_completion"] <= hi
    # issue 43's goals: alone route >= 0.85 and collisions <= 0.08; with the AEB collisions <= 0.02, AEB in <= 3 %
    for goal, policy, key, target, at_least in (
            ("route_completion", "dqn", "route_completion", 0.85, True),
            ("collision_rate", "dqn", "collision_rate", 0.08, False),
            ("route_completion_with_aeb", "dqn_aeb", "route_completion", 0.85, True),
            ("collision_rate_with_aeb", "dqn_aeb", "collision_rate", 0.02, False),
            ("aeb_step_share_with_aeb", "dqn_aeb", "aeb_step_share", 0.03, False)):
        g = saved["goals"][goal]
        assert g["target"] == f"{'>=' if at_least else '<='} {target}" and g["value"] == saved["policies"][policy][key]
        assert g["met"] == (g["value"] >= target if at_least else g["value"] <= target)
    assert 0.0 <= saved["policies"]["dqn_aeb"]["aeb_step_share"] <= 1.0
    assert saved["policies"]["dqn"]["aeb_step_share"] == 0.0          # the DQN alone drives without it
    assert saved["dqn_aeb_collision_rate"] == saved["policies"]["dqn_aeb"]["collision_rate"]
    # the run is trained without task:, so other task values reuse it
    assert "eval_episodes" not in (out / "run" / "config.yaml").read_text()
    report = (out / "report.md").read_text()
    assert "| lane keeper (ground truth) |" in report and "![top-down trajectories](trajectories.png)" in report
    assert "| DQN + the car's AEB |" in report and "own emergency braking" in report
    assert f"{saved['goals']['route_completion']['value']:.3f}" in report


def test_policies_drive_the_same_held_out_roads(tiny_run):
    _, m = tiny_run
    seeds = [m["policies"][p]["road_seeds"] for p in ("dqn", "dqn_aeb", "lane_keeper", "random")]
    assert seeds[0] == seeds[1] == seeds[2] == seeds[3]
    # neither the training roads (0, 1) nor the periodic evaluation's (100000+)
    assert all(200_000 <= s < 200_003 for s in seeds[0])


def test_attack_study_report_and_per_sensor_table(tiny_run):
    out, m = tiny_run
    a = json.loads((out / "attack" / "metrics.json").read_text())
    assert a["seed_sets"] == [4_000_000, 4_010_000, 4_020_000] and m["attack"]["seed_sets"] == 3
    assert set(a["attacks"]) == set(paper_grid(5))   # 10-step episodes: replay records 5 readings
    for label, r in a["attacks"].items():
        assert r["episodes"] == 3, label                 # one episode per seed set, pooled
    # 10 agent steps per episode: 100 % DoS covers all of them, the duty cycle exactly half
    assert a["attacks"]["DoS 100 % (camera)"]["attacked_fraction"] == 1.0
    assert a["attacks"]["DoS 50 % (full state)"]["attacked_fraction"] == 0.5
    report = (out / "attack" / "report.md").read_text()
    assert "## Per-sensor attacks (paper 004 Figs. 4-5)" in report
    for row in ("| full state |", "| camera |", "| lidar |"):
        assert row in report
    assert "**(a)" in report and "**(b)" in report and "![Fig. 3: DoS on the full state](fig3_dos.png)" in report
    assert len(a["sensor_tables"]) == 3 and set(a["finding_b"]["gradient_share"]) == {"camera", "lidar"}


def test_a_rerun_re_evaluates_without_training(tiny_run):
    out, first = tiny_run
    before = (out / "run" / "progress.jsonl").read_text()
    again = run(TaskOptions(out=out, overrides=[*TINY, "task.eval_episodes=1", "task.attacks=false", "task.aeb=false"],
                            quiet=True))
    assert (out / "run" / "progress.jsonl").read_text() == before
    assert again["policies"]["dqn"]["episodes"] == 1 and "attack" not in again
    assert "dqn_aeb" not in again["policies"] and "collision_rate_with_aeb" not in again["goals"]
    assert again["train"]["checkpoint_step"] == first["train"]["checkpoint_step"]


def _pooled(brake=(0.1, 0.9, 0.5), speed=(30.0, 1.0, 12.0), ret=(300.0, -20.0, 80.0), cam=50.0, lidar=250.0):
    def row(b, v, r):
        return {"action_distribution": [b, 1 - b, 0, 0, 0, 0], "mean_speed_kmh": v, "mean_return": r,
                "return_ci95": [r - 10, r + 10], "collision_rate": 0.0}
    clean = row(brake[0], speed[0], ret[0])
    pooled = {"DoS 100 % (full state)": row(brake[1], speed[1], ret[1]),
              "DoS 50 % (full state)": row(brake[2], speed[2], ret[2]),
              "DoS 100 % (camera)": row(0.8, 2.0, cam), "DoS 100 % (lidar)": row(0, 0, lidar),
              "DoS 50 % (camera)": row(0, 9.0, 120.0), "DoS 50 % (lidar)": row(0, 0, 280.0),
              "replay (camera)": row(0, 0, 100.0), "replay (lidar)": row(0, 0, 290.0)}
    return pooled, clean


def test_finding_a_is_the_papers_rule():
    pooled, clean = _pooled()
    a = finding_a(pooled, clean)
    assert a["agrees"] and a["separated_by_ci"] and a["brake_share"]["dos_100"] == 0.9
    assert a["per_sensor"]["camera"] == {"brake_share": 0.8, "mean_speed_kmh": 2.0, "collision_rate": 0.0,
                                         "mean_speed_kmh_50": 9.0, "mean_return": 50.0, "mean_return_50": 120.0}
    pooled, clean = _pooled(speed=(30.0, 8.0, 12.0))   # slows but does not stop
    assert not finding_a(pooled, clean)["agrees"] and not finding_a(pooled, clean)["stops"]
    pooled, clean = _pooled(ret=(300.0, 90.0, 80.0))   # 50 % scores worse than 100 %
    assert not finding_a(pooled, clean)["scores_better_at_50"]


def test_finding_b_compares_the_sensors_dos_cost():
    pooled, clean = _pooled()
    b = finding_b(pooled, clean, [{"sensors": {"gradient_share": {"camera": 0.8, "lidar": 0.2}}},
                                  {"sensors": {"gradient_share": {"camera": 0.6, "lidar": 0.4}}}])
    assert b["agrees"] and b["most_relied_on"] == "camera"
    assert b["dos_return_drop"] == {"camera": 250.0, "lidar": 50.0}
    assert b["gradient_share"]["camera"] == pytest.approx(0.7) and b["gradient_favours"] == "camera"
    pooled, clean = _pooled(cam=250.0, lidar=50.0)
    assert finding_b(pooled, clean, [])["most_relied_on"] == "lidar"
    assert replay_record(10.0) == 5 and replay_record(167.0) == 50 and replay_record(1.0) == 1


@pytest.mark.parametrize("override, message", [
    ("task.eval_episodes=0", "task.eval_episodes"),
    ("task.attack_seed_sets=-1", "task.attack_seed_sets"),
    ("task.route_target=0.8", "task.route_target"),
])
def test_bad_task_values_write_nothing(tmp_path, override, message):
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=message):
        run(TaskOptions(out=out, overrides=[override], quiet=True))
    assert not out.exists()


def test_bad_task_value_on_the_command_line_is_one_line_exit_2(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([str(BIN / "pixelpilot"), "run", "driving", "--out", str(out), "--set",
                        "task.collision_rate_target=2"], capture_output=True, text=True)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "task.collision_rate_target" in p.stderr
    assert not out.exists()


def test_crash_records_say_what_was_hit_how_fast_and_whether_it_braked():
    import numpy as np

    from pixelpilot.evaluation.rollout import Episodes
    from pixelpilot.tasks.driving.evaluate import CRASH_LOOKBACK_STEPS, Trace, crashes
    from pixelpilot.tasks.driving.report import crash_lines

    k = CRASH_LOOKBACK_STEPS
    # episode 0 crashes into a pedestrian after 10 steps, braking in the last 2; episode 1 drives clean;
    # episode 2 hits a vehicle on its 3rd step without braking
    acts = [np.array([1] * 8 + [0, 0]), np.array([1] * 20), np.array([2, 1, 1])]
    ep = Episodes(seeds=[0, 1, 2], rewards=[np.zeros(len(a)) for a in acts], actions=acts,
                  final_infos=[{"collided_with": "pedestrian"}, {"collided_with": ""}, {"collided_with": "vehicle"}],
                  metrics=[{"collision_rate": 1.0}, {"collision_rate": 0.0}, {"collision_rate": 1.0}])
    trace = Trace(envs=[])
    trace.speeds = {0: [float(v) for v in range(10, 20)], 1: [30.0] * 20, 2: [5.0, 6.0, 7.0]}
    trace.aeb = {0: [False] * 6 + [True] * 4, 1: [False] * 20, 2: [False, False, False]}   # the AEB in 4 of ep. 0's last 7
    c = crashes(ep, trace)
    assert c[0]["aeb_share_last_1s"] == 4 / k and c[1]["aeb_share_last_1s"] == 0.0
    assert [x["episode"] for x in c] == [0, 2] and [x["with"] for x in c] == ["pedestrian", "vehicle"]
    assert c[0]["step"] == 9 and c[0]["speed_kmh"] == 19.0 and c[0]["speed_1s_before_kmh"] == 19.0 - k
    assert c[0]["brake_share_last_1s"] == 2 / k
    assert c[1]["speed_1s_before_kmh"] == 5.0 and c[1]["brake_share_last_1s"] == 0.0   # shorter than 1 s
    lines = crash_lines({"dqn": {"crashes": c, "mean_speed_kmh": 21.5}})
    table = "\n".join(lines)
    assert "| pedestrian | 1 | 19.0 |" in table and "| vehicle | 1 | 7.0 |" in table and "| all | 2 | 13.0 |" in table
    assert "in 1 of its 2 crashes the agent did not brake" in table and f"| 19.0 | 12.0 | {2 / k:.0%} | {4 / k:.0%} |" in table
    assert crash_lines({"dqn": {"crashes": [], "mean_speed_kmh": 20.0}}) == []


def test_the_plain_dqn_and_the_baselines_drive_without_the_aeb_whatever_the_run_says(tiny_run, monkeypatch):
    """A run evaluated with the AEB on (env.eval_kwargs.aeb, e.g. to pick its checkpoint for the car that
    has one) still gets its "dqn" row without it: only dqn_aeb drives with it, and no evaluation ends an
    episode where the AEB brakes nor lets the lane keeper brake for the agent (aeb_ends_episode and
    teacher, training settings)."""
    import pixelpilot.tasks.driving.evaluate as ev
    from pixelpilot.config.loader import load_config
    from pixelpilot.evaluation.policy import load_policy

    out, _ = tiny_run
    sets = ["env.eval_kwargs.aeb=true", "env.kwargs.aeb_ends_episode=true", "env.kwargs.teacher=true",
            "env.eval_kwargs.teacher=true"]
    cfg = load_config(out / "run" / "config.yaml", sets)
    seen, make = [], ev.make_env

    def recording(env_cfg, evaluation=False):
        assert env_cfg.eval_kwargs["aeb_ends_episode"] is False
        assert env_cfg.eval_kwargs["teacher"] is False
        seen.append(env_cfg.eval_kwargs["aeb"])
        return make(env_cfg, evaluation=evaluation)

    monkeypatch.setattr(ev, "make_env", recording)
    results, _ = ev.evaluate_policies(load_policy(out / "run"), cfg, 1, 7, paths=1, frames=1,
                                    names=ev.policy_names(aeb=True))
    assert list(results) == ["dqn", "dqn_aeb", "lane_keeper", "random"]
    assert seen == [False, True, False, False]
    results, _ = ev.evaluate_policies(load_policy(out / "run"), cfg, 1, 7, paths=1, frames=1,
                                    names=ev.policy_names(aeb=True, baselines=False))
    assert list(results) == ["dqn", "dqn_aeb"] and seen[4:] == [False, True]


def test_the_attack_study_attacks_the_agent_without_the_aeb(tiny_run, monkeypatch):
    import pixelpilot.robustness.grid as grid
    from pixelpilot.robustness.grid import AttackGrid, run_attack_grid

    out, _ = tiny_run
    seen, make = [], grid.make_env

    def recording(env_cfg, evaluation=False):
        seen.append(env_cfg.eval_kwargs["aeb"])
        return make(env_cfg, evaluation=evaluation)

    monkeypatch.setattr(grid, "make_env", recording)
    spec = next(iter(paper_grid(5).values()))
    run_attack_grid(out / "run", AttackGrid([spec], episodes=1, seed=9, per_sensor=False))
    assert seen and all(seen)                      # the run's own evaluation env has it (env.eval_kwargs.aeb)
    seen.clear()
    run_attack_grid(out / "run", AttackGrid([spec], episodes=1, seed=9, per_sensor=False, eval_kwargs={"aeb": False}))
    assert seen and not any(seen)                  # what the driving task's study passes


def test_the_attack_command_passes_env_overrides(tiny_run, monkeypatch, tmp_path):
    import pixelpilot.robustness.grid as grid
    from pixelpilot.cli import main

    out, _ = tiny_run
    seen, make = [], grid.make_env
    monkeypatch.setattr(grid, "make_env", lambda c, evaluation=False: seen.append(c.eval_kwargs["aeb"]) or make(
        c, evaluation=evaluation))
    spec = next(iter(paper_grid(5).values()))
    argv = ["attack", "--run", str(out), "--out", str(tmp_path / "att"), "--episodes", "1", "--attack", spec,
            "--no-sensor-table", "--env", "aeb=false"]
    assert main(argv) == 0
    assert seen and not any(seen)
