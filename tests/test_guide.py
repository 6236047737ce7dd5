"""Training guided by a world's scripted policy (the config's guide: section, training/guide.py)."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pixel_toy  # noqa: F401  (registers PixelToy-v0 and its oracle guide)
from pixelpilot.config import GuideConfig, config_from_dict
from pixelpilot.config.loader import ConfigError
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.training.guide import Guide
from pixelpilot.training.loop import train


def toy(guide=None, total=96, learning_starts=10_000):
    return config_from_dict({
        "name": "toy", "env": {"id": "pixel_toy:PixelToy-v0", "num_envs": 2},
        "network": {"name": "conv", "layers": [[4, 3, 1]], "fc_size": 16},
        "agent": {"learning_starts": learning_starts, "batch_size": 8, "exploration_fraction": 0.5},
        "replay": {"capacity": 500},
        "train": {"total_timesteps": total, "log_interval": 32, "checkpoint_interval": total, "torch_threads": 1},
        "eval": {"episodes": 1, "interval": 0},
        **({"guide": guide} if guide is not None else {}),
    })


def episode_returns(run: Path) -> list[float]:
    return [json.loads(line)["return"] for line in (run / "episodes.jsonl").read_text().splitlines()]


def test_a_full_guide_plays_the_scripted_policy_and_an_empty_one_does_not(tmp_path):
    # no learning (learning_starts beyond the run): the actions are the guide's or uniform random
    train(toy({"policy": "oracle", "initial_fraction": 1.0, "final_fraction": 1.0}), tmp_path / "g", quiet=True)
    assert episode_returns(tmp_path / "g") == [8.0] * 12            # 96 steps / 2 envs / 8 per episode
    train(toy({"policy": "oracle", "initial_fraction": 0.0, "final_fraction": 0.0}), tmp_path / "z", quiet=True)
    assert np.mean(episode_returns(tmp_path / "z")) < 6.5             # chance is 4 of 8
    rows = [json.loads(x) for x in (tmp_path / "g" / "progress.jsonl").read_text().splitlines()]
    assert all(r["guide_fraction"] == 1.0 for r in rows if "guide_fraction" in r) and rows


def test_the_fraction_anneals_linearly_and_draws_per_sub_env():
    envs = gym.make_vec("pixel_toy:PixelToy-v0", num_envs=4, vectorization_mode="sync")
    envs.reset(seed=0)
    g = Guide(GuideConfig(policy="oracle", initial_fraction=0.8, final_fraction=0.0, fraction_steps=1000), envs)
    assert g.fraction(0) == pytest.approx(0.8) and g.fraction(500) == pytest.approx(0.4) and g.fraction(5000) == 0.0
    rng = np.random.default_rng(0)
    taken = sum(int(g.apply(np.full(4, 7), 500, rng)[1].sum()) for _ in range(500))
    assert 0.35 < taken / 2000 < 0.45
    out, mask = g.apply(np.full(4, 7), 0, np.random.default_rng(1))
    right = np.array([int(e.unwrapped.col < 4) for e in envs.envs])
    guided = out != 7                                                  # the oracle answers 0 or 1
    assert np.array_equal(mask, guided) and np.array_equal(out[guided], right[guided])
    envs.close()


def test_without_a_guide_the_saved_config_has_no_guide_key(tmp_path):
    train(toy(), tmp_path / "r", quiet=True)
    assert "guide" not in (tmp_path / "r" / "config.yaml").read_text()


def test_a_guide_the_env_does_not_offer_is_one_line():
    envs = gym.make_vec("pixel_toy:PixelToy-v0", num_envs=2, vectorization_mode="sync")
    with pytest.raises(PixelpilotError, match="offers no such scripted policy \\(it offers: broken, oracle\\)"):
        Guide(GuideConfig(policy="teacher"), envs, "pixel_toy:PixelToy-v0")
    with pytest.raises(PixelpilotError, match="does not load"):
        Guide(GuideConfig(policy="broken"), envs)
    envs.close()


def test_a_bad_fraction_is_a_config_error():
    with pytest.raises(ConfigError, match="initial_fraction"):
        config_from_dict({"guide": {"initial_fraction": 1.5}})


def pqn_toy(guide, demo_loss_weight=0.0):
    d = toy(guide).model_dump(mode="json")
    d["agent"] = {"algo": "pqn", "num_steps": 8, "num_minibatches": 2, "update_epochs": 1,
                  "demo_loss_weight": demo_loss_weight}
    return config_from_dict(d)


def test_pqn_plays_the_guide_and_flags_its_actions_for_the_margin_loss(tmp_path, monkeypatch):
    import torch

    from pixelpilot.agents.pqn import PQNLearner

    seen = []
    update = PQNLearner.update

    def recording(self, obs, actions, returns, transform=None, demo=None):
        seen.append(demo)
        return update(self, obs, actions, returns, transform, demo=demo)

    monkeypatch.setattr(PQNLearner, "update", recording)
    # a full guide: every action is the oracle's (PQN learns while it acts, so only the guide decides)
    full = {"policy": "oracle", "initial_fraction": 1.0, "final_fraction": 1.0}
    train(pqn_toy(full, 1.0), tmp_path / "g", quiet=True)
    assert episode_returns(tmp_path / "g") == [8.0] * 12
    assert seen and all(d is not None and bool(d.all()) for d in seen)
    seen.clear()
    train(pqn_toy(None), tmp_path / "n", quiet=True)
    assert seen and all(d is None for d in seen)
    seen.clear()                                                      # guided, no margin loss: no flags to read
    train(pqn_toy(full), tmp_path / "w", quiet=True)
    assert seen and all(d is None for d in seen)
    # the margin loss adds to the update where the guide's action is not the greedy one
    cfg = pqn_toy({"policy": "oracle"}, 1.0)
    envs = gym.make_vec("pixel_toy:PixelToy-v0", num_envs=2, vectorization_mode="sync")
    learner = PQNLearner(envs.single_observation_space, envs.single_action_space, cfg.agent, cfg.network)
    obs = np.zeros((4, *envs.single_observation_space.shape), np.uint8)
    q = learner.q(torch.as_tensor(obs)).detach()
    worst = q.argmin(dim=1)
    target = q.gather(1, worst.view(-1, 1)).squeeze(1)              # TD error 0: only the margin term is left
    assert float(learner.update(obs, worst, target).loss) < 1e-6       # no flags: the TD loss alone (0; no step)
    with_demo = learner.update(obs, worst, target, demo=torch.ones(4, dtype=torch.bool)).loss
    assert float(with_demo) >= 0.8 - 1e-5                               # max_a Q + margin - Q(worst) >= margin
    envs.close()


def test_bad_guide_on_the_cli_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    import yaml

    from pixelpilot.cli import main

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(toy().model_dump(mode="json")))
    out = tmp_path / "run"
    assert main(["train", "--config", str(path), "--out", str(out), "--quiet", "--set", "guide.policy=teacher"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "guide.policy='teacher'" in err
    assert not out.exists()


def test_the_drone_and_road_worlds_offer_their_scripted_policies():
    from pixelpilot.worlds.active_shooting.baselines import ScriptedController, ground_truths

    envs = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="vector_entry_point", size=32)
    envs.reset(seed=3)
    g = Guide(GuideConfig(policy="scripted"), envs)
    ctrl = ScriptedController(envs.unwrapped.settings)
    assert list(g.actions_fn()) == [ctrl(t) for t in ground_truths(envs)]
    envs.close()
    road = gym.make_vec("pixelpilot/Driving-v0", num_envs=1, vectorization_mode="sync", size=16, lidar_channels=1,
                        lidar_azimuth=8, vehicles=0, pedestrians=0)
    road.reset(seed=0)
    assert Guide(GuideConfig(policy="lane_keeper"), road).actions_fn().tolist() == [1]   # straight ahead at rest
    road.close()


def test_a_margin_loss_without_a_guide_is_one_config_line():
    with pytest.raises(ConfigError) as exc:
        config_from_dict({**toy().model_dump(mode="json"), "agent": {"demo_loss_weight": 1.0}})
    assert "demo_loss_weight" in str(exc.value) and "guide" in str(exc.value) and "\n" not in str(exc.value)


def test_guided_transitions_reach_the_replay_flagged(tmp_path):
    from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
    from pixelpilot.training.collector import Collector

    envs = gym.make_vec("pixel_toy:PixelToy-v0", num_envs=4, vectorization_mode="sync")
    replay = ReplayBuffer(envs.single_observation_space, ReplaySettings(200, 4), verbose=False)
    col = Collector(envs, replay)
    col.reset(seed=0)
    g = Guide(GuideConfig(policy="oracle", initial_fraction=0.5, final_fraction=0.5), envs)
    rng = np.random.default_rng(0)
    taken = []
    for _ in range(20):
        actions, mask = g.apply(np.full(4, 7), 0, rng)
        col.step(actions, mask)
        taken.append(mask)
    b = replay.batch_at(replay.valid_indices())
    assert b.demo.sum() == replay.demo.sum() and 0 < b.demo.mean() < 1
    assert np.all(b.actions[~b.demo] == 7) and np.all(b.actions[b.demo] != 7)   # flags follow the guide's actions
    envs.close()
