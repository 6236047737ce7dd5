"""Learning from the car's emergency braking (issue 43): what a shielded step stores, where the AEB's cost
goes, and the shield: section's one-line errors."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from kill_runs import kill_after_checkpoint, spawn_train
from test_events import _park_car_ahead   # the one traffic car standing in the ego's lane

from pixelpilot.config import ShieldConfig, config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.reporting.logger import read_progress
from pixelpilot.training.collector import Collector
from pixelpilot.training.services import check_shield
from pixelpilot.worlds.driving.env import DrivingEnv

QUIET = dict(size=48, lidar_channels=2, lidar_azimuth=16, curves=False, junctions=False, parked_cars=False,
             pedestrians=0, start_lane=0, vehicles=1, initial_speed_kmh=45.0)
CONFIGS = Path(__file__).resolve().parents[2] / "src" / "pixelpilot" / "configs"
PENALTY = -0.5   # per frame the AEB brakes
FORWARD = 1


class Recorded(gym.Wrapper):
    """Keeps what each step of the env returned: (reward, info)."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = []

    def step(self, action):
        out = self.env.step(action)
        self.steps.append((out[1], out[4]))
        return out


def _drive_at_a_standing_car(shield: ShieldConfig | None, steps: int = 14):
    """At 45 km/h towards a car standing 30 m ahead, the AEB on, the agent driving on every step: the
    replay's stored (actions, rewards, demo flags), the env's (reward, info) per step, the interventions
    the collector counted."""
    env = Recorded(DrivingEnv(aeb=True, aeb_penalty=PENALTY, **QUIET))
    envs = gym.vector.SyncVectorEnv([lambda: env])
    replay = ReplayBuffer(envs.single_observation_space, ReplaySettings(64), verbose=False)
    collector = Collector(envs, replay, shield)
    collector.reset(seed=0)
    _park_car_ahead(env.unwrapped, 30.0)
    counted = sum(collector.step(np.array([FORWARD])).interventions for _ in range(steps))
    n = int(replay.pos[0])
    stored = replay.actions[0, :n].copy(), replay.rewards[0, :n].copy(), replay.demo[0, :n].copy()
    envs.close()
    return stored, env.steps, counted


@pytest.mark.parametrize("store", ["executed", "agent"])
def test_a_shielded_step_stores_the_action_the_info_reports_and_the_cost(store):
    margin = store == "executed"
    (actions, rewards, demo), steps, counted = _drive_at_a_standing_car(ShieldConfig(store=store, margin=margin))
    infos = [info for _, info in steps]
    hit = np.array([i["aeb"] for i in infos])
    assert len(actions) == len(steps) == 14 and 0 < hit.sum() < 14 and counted == hit.sum()
    assert not any(i["collision"] for i in infos)                     # the AEB stopped the car short
    # the env reports the agent's action, the executed one (the brake where the AEB braked) and the cost
    assert all(i["agent_action"] == FORWARD for i in infos)
    assert [i["executed_action"] for i in infos] == [0 if h else FORWARD for h in hit]
    assert all((i["r_aeb"] < 0) == i["aeb"] and i["r_aeb"] >= 3 * PENALTY for i in infos)
    # stored: the executed action (or the agent's), the env's reward plus the cost, a demonstration where overridden
    expected = [i["executed_action"] if store == "executed" else i["agent_action"] for i in infos]
    assert actions.tolist() == expected
    np.testing.assert_allclose(rewards, [r + i["r_aeb"] for r, i in steps], rtol=1e-6)
    assert demo.tolist() == (hit.tolist() if margin else [False] * 14)


def test_the_aeb_cost_is_in_the_learners_reward_never_the_envs():
    """The env's reward (what every evaluation sums) is the paper's terms alone; the cost reaches the
    replay only, with or without a shield: section."""
    (actions, rewards, _), steps, _ = _drive_at_a_standing_car(None)
    paid = [i for _, i in steps if i["aeb"]]
    assert paid and sum(i["r_aeb"] for i in paid) < 0
    for (r, info), stored in zip(steps, rewards):
        paper = (-200.0 * info["r_col"] + info["r_radar"] + info["r_speed"] + info["r_cont"] + info["r_steer"]
                 + info["r_proxi"])
        assert r == pytest.approx(paper)                              # no r_aeb in the env's reward
        assert stored == pytest.approx(paper + info["r_aeb"], rel=1e-6)
    assert actions.tolist() == [FORWARD] * len(steps)                 # no shield: section: the agent's action


def _cfg(**sections):
    data = {"env": {"id": "pixelpilot/Driving-v0", "kwargs": {"aeb": True}}, "guide": None,
            "agent": {"demo_loss_weight": 1.0}, "shield": {"store": "executed", "margin": True}}
    for name, value in sections.items():
        data[name] = value
    return data


@pytest.mark.parametrize("sections, words", [
    ({"shield": {"store": "brake"}}, "shield.store"),
    ({"shield": {"margin": True, "store": "agent"}}, "shield.margin: true needs shield.store: executed"),
    ({"agent": {"demo_loss_weight": 0.0}}, "shield.margin: true needs agent.demo_loss_weight > 0"),
    ({"shield": {"stor": "agent"}}, "unknown key"),
    ({"agent": {"algo": "pqn", "demo_loss_weight": 1.0}}, "set agent.algo: dqn"),
])
def test_bad_shield_settings_are_one_line(sections, words):
    with pytest.raises(PixelpilotError) as err:
        config_from_dict(_cfg(**sections))
    assert words in str(err.value) and "\n" not in str(err.value)


def test_a_shield_needs_a_world_with_one_switched_on():
    cfg = config_from_dict(_cfg(env={"id": "pixelpilot/Driving-v0", "kwargs": {"aeb": False}}))
    envs = gym.vector.SyncVectorEnv([lambda: DrivingEnv(**QUIET)])
    with pytest.raises(PixelpilotError, match="set env.kwargs.aeb: true"):
        check_shield(envs, cfg)
    envs.close()
    cart = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")])
    with pytest.raises(PixelpilotError, match="declares no shield"):
        check_shield(cart, config_from_dict(_cfg()))
    cart.close()


# a shielded driving run small enough to train in seconds: 32 px, 10-step episodes that start at 40 km/h
TINY_RUN = {"env.kwargs.size": 32, "network.conv_padding": [0, 1, 1], "network.filters": [8, 8, 8],
            "network.fc_size": 32, "env.kwargs.max_frames": 30, "env.kwargs.lidar_channels": 2,
            "env.kwargs.lidar_azimuth": 16, "env.kwargs.vehicles": 8, "env.kwargs.pedestrians": 1,
            "env.kwargs.num_roads": 2, "env.kwargs.initial_speed_kmh": 40.0, "train.total_timesteps": 400,
            "train.log_interval": 50, "train.checkpoint_interval": 100, "agent.learning_starts": 50,
            "agent.batch_size": 8, "replay.capacity": 1000, "eval.interval": 200, "eval.episodes": 1,
            "guide.fraction_steps": 100}


def _tiny_config(path):
    import yaml

    from pixelpilot.config import load_config
    from pixelpilot.config.loader import config_to_yaml

    cfg = load_config(Path(CONFIGS) / "driving.yaml", [f"{k}={json.dumps(v)}" for k, v in TINY_RUN.items()])
    path.write_text(config_to_yaml(cfg))
    return yaml.safe_load(path.read_text())


@pytest.mark.slow
def test_a_shielded_run_resumes_after_a_kill_with_the_same_counters(tmp_path):
    """SIGKILLed after its checkpoint at step 200, resumed: the counters (the shield's overrides among them)
    go on from the checkpoint's, and the progress rows account for every override."""
    cfg = _tiny_config(tmp_path / "c.yaml")
    assert cfg["shield"] == {"store": "executed", "margin": True} and cfg["env"]["kwargs"]["aeb"] is True
    run = tmp_path / "run"
    killed = kill_after_checkpoint(spawn_train(tmp_path / "c.yaml", run), run, 200, timeout=300)
    assert killed is not None, "the run finished before it was killed"
    saved = _counters(run, f"step_{killed:012d}")
    resumed = spawn_train(None, run, resume=True)
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err.decode()[-2000:]
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    final = _counters(run, latest["path"])
    assert final["env_steps"] == 400 and final["resumes"] == 1 and saved["resumes"] == 0
    assert 0 < saved["shield_interventions"] <= final["shield_interventions"] < 400
    rows = [r for r in read_progress(run / "progress.jsonl") if "shield_share" in r]
    steps = [r["step"] for r in rows]
    assert steps == sorted(set(steps)) and steps[-1] == 400        # one continuous log
    overrides = sum(r["shield_share"] * (r["step"] - before) for r, before in zip(rows, [0, *steps[:-1]]))
    assert overrides == pytest.approx(final["shield_interventions"], abs=1e-6)


def _counters(run, folder):
    return json.loads((run / "checkpoints" / folder / "state.json").read_text())["counters"]


def test_bad_shield_settings_on_the_command_line_exit_2_with_one_line(tmp_path, capsys):
    from pixelpilot.cli import main

    _tiny_config(tmp_path / "c.yaml")
    for override, words in (("shield.store=brake", "shield.store"),
                            ("shield.margin=maybe", "shield.margin"),
                            ("env.kwargs.aeb_penalty=2.0", "aeb_penalty"),
                            ("env.kwargs.aeb=false", "set env.kwargs.aeb: true")):
        assert main(["train", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "r"), "--quiet",
                     "--set", override]) == 2, override
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err, (override, err)
        assert not (tmp_path / "r").exists()


def test_aeb_ends_episode_prices_a_near_miss_as_the_crash_it_prevented():
    """aeb_ends_episode: the step the AEB first brakes in ends the episode (terminated, no collision) and
    costs the learner the crash's price; the env's own reward still leaves the cost out. Without the AEB
    the setting does nothing (evaluation envs switch the AEB off)."""
    env = DrivingEnv(aeb=True, aeb_ends_episode=True, **QUIET)
    env.reset(seed=0)
    _park_car_ahead(env, 30.0)
    for n in range(1, 15):
        _, reward, terminated, truncated, info = env.step(FORWARD)
        if info["aeb"]:
            break
        assert not terminated and info["r_aeb"] == 0.0
    assert info["aeb"] and terminated and not truncated and not info["collision"]
    assert info["r_aeb"] == -200.0 and info["agent_action"] == FORWARD and 1 < n < 14
    paper = (-200.0 * info["r_col"] + info["r_radar"] + info["r_speed"] + info["r_cont"] + info["r_steer"]
             + info["r_proxi"])
    assert reward == pytest.approx(paper)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(FORWARD)
    env.close()
    env = DrivingEnv(aeb=False, aeb_ends_episode=True, **QUIET)   # no AEB: it never brakes, nothing ends early
    env.reset(seed=0)
    _park_car_ahead(env, 30.0)
    ends = [env.step(FORWARD)[2:4] for _ in range(n)]
    assert not any(t or tr for t, tr in ends)
    env.close()


def test_the_teacher_brakes_for_the_agent_where_the_lane_keeper_would():
    """teacher=True: on a step the lane keeper would brake in (45 km/h is over its 34, and a car stands
    ahead) and the agent drives on, the car executes Table I's brake for the whole step and reports it
    through the shield's keys at aeb_penalty a frame; a braking agent is left alone, and without the
    teacher nothing is overridden."""
    env = DrivingEnv(teacher=True, aeb_penalty=PENALTY, **QUIET)
    env.reset(seed=0)
    _park_car_ahead(env, 30.0)
    v0 = env.world.ego.v
    _, reward, _, _, info = env.step(FORWARD)
    assert info["aeb"] and info["agent_action"] == FORWARD and info["executed_action"] == 0
    assert info["r_aeb"] == pytest.approx(3 * PENALTY) and env.world.ego.v < v0 - 0.5   # braked on all 3 frames
    assert info["r_steer"] == 0.0 and reward == pytest.approx(
        info["r_radar"] + info["r_speed"] + info["r_cont"] + info["r_proxi"])       # the cost is not in it
    _, _, _, _, info = env.step(0)
    assert not info["aeb"] and info["r_aeb"] == 0.0 and info["executed_action"] == 0
    env.close()
    env = DrivingEnv(teacher=False, aeb_penalty=PENALTY, **QUIET)
    env.reset(seed=0)
    _park_car_ahead(env, 30.0)
    v0 = env.world.ego.v
    _, _, _, _, info = env.step(FORWARD)
    assert not info["aeb"] and info["executed_action"] == FORWARD and env.world.ego.v > v0 - 0.5
    env.close()
    with pytest.raises(PixelpilotError, match="teacher"):
        DrivingEnv(teacher="yes", **QUIET)
