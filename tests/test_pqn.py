"""PQN: the Q(lambda) targets by hand, learning a probe task, resume, bad settings, attacks on a PQN run."""

import json
import time

import numpy as np
import pytest
import torch
import yaml
from safetensors.torch import load_file

from kill_runs import kill_after_checkpoint, spawn_train

from pixelpilot.agents.losses import q_lambda_returns
from pixelpilot.cli import main
from pixelpilot.config import config_from_dict
from pixelpilot.core.errors import ConfigError
from pixelpilot.evaluation.evaluate import evaluate_run, load_policy
from pixelpilot.reporting.logger import read_progress
from pixelpilot.training.loop import train

def test_q_lambda_returns_match_a_hand_computed_rollout():
    # one env, 5 steps: a truncation after step 1 (bootstraps from its final obs), a termination at step 3
    r = torch.tensor([[1.0], [2.0], [3.0], [4.0], [5.0]])
    v = torch.tensor([[10.0], [20.0], [30.0], [40.0], [50.0]])  # max Q of each step's true next obs
    term = torch.tensor([[False], [False], [False], [True], [False]])
    end = torch.tensor([[False], [True], [False], [True], [False]])
    g, lam = 0.9, 0.5
    G4 = 5 + g * 50                                  # last step: bootstrap only
    G3 = 4.0                                         # terminated: no bootstrap
    G2 = 3 + g * ((1 - lam) * 30 + lam * G3)         # v_3 = 30 mixes with G_3 (same episode)
    G1 = 2 + g * 20                                  # truncated: its own final obs, never G_2
    G0 = 1 + g * ((1 - lam) * 10 + lam * G1)
    out = q_lambda_returns(r, v, term, end, g, lam)
    torch.testing.assert_close(out[:, 0], torch.tensor([G0, G1, G2, G3, G4]))
    # lambda 0 is one-step Q-learning; lambda 1 is the Monte-Carlo return within an episode
    torch.testing.assert_close(q_lambda_returns(r, v, term, end, g, 0.0)[:, 0],
                               torch.tensor([1 + g * 10, G1, 3 + g * 30, 4.0, G4]))
    mc = q_lambda_returns(r, v, term, end, g, 1.0)[:, 0]
    assert mc[0] == pytest.approx(1 + g * (2 + g * 20)) and mc[2] == pytest.approx(3 + g * 4)


def probe_pqn(total=3000, **agent):
    return config_from_dict({
        "name": "probe-pqn",
        "env": {"id": "pixelpilot/PixelProbe-v0", "num_envs": 8, "vectorization": "native",
                "kwargs": {"size": 16, "n_actions": 4}},
        "network": {"name": "illumination", "filters": [8, 16], "fc_size": 32, "layer_norm": True},
        "agent": {"algo": "pqn", "gamma": 0.0, "learning_rate": 1e-3, "num_steps": 16, "num_minibatches": 4,
                  "update_epochs": 2, "loss": "mse", "exploration_fraction": 0.3, **agent},
        "train": {"total_timesteps": total, "log_interval": 500, "checkpoint_interval": 1000, "torch_threads": 1},
        "eval": {"episodes": 5},
    })


def test_pqn_learns_the_probe_task_in_seconds(tmp_path):
    t0 = time.perf_counter()
    result = train(probe_pqn(), tmp_path / "pqn", quiet=True)
    assert result.env_steps >= 3000 and time.perf_counter() - t0 < 60
    # the probe: 4 cue colours, act on the cue; 20-step episodes, +1 per right answer
    m = evaluate_run(tmp_path / "pqn", episodes=10, write=False)
    assert m["mean_return"] >= 0.9 * 20, m["mean_return"]
    rows = read_progress(tmp_path / "pqn" / "progress.jsonl")
    assert rows[-1]["step"] >= 3000 and rows[-1]["updates"] > 0 and rows[-1]["loss"] is not None
    # a PQN checkpoint holds the online network only (no target network)
    ckpt = tmp_path / "pqn" / "checkpoints" / json.loads((tmp_path / "pqn" / "checkpoints" / "latest.json").read_text())["path"]
    keys = list(load_file(ckpt / "model.safetensors"))
    assert keys and all(k.startswith("q.") for k in keys)
    assert load_policy(tmp_path / "pqn").step >= 3000


def test_pqn_resume_after_sigkill_continues_its_step_counter(tmp_path):
    cfg = probe_pqn(total=3000).model_dump(mode="json")
    cfg["train"]["checkpoint_interval"] = 500
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    latest = run / "checkpoints" / "latest.json"
    assert kill_after_checkpoint(spawn_train(path, run), run, 1000) is not None, "run finished before it was killed"
    assert main(["train", "--resume", str(run), "--quiet"]) == 0
    state = json.loads((run / "checkpoints" / json.loads(latest.read_text())["path"] / "state.json").read_text())
    assert state["counters"]["env_steps"] >= 3000 and state["counters"]["resumes"] == 1
    steps = [r["step"] for r in read_progress(run / "progress.jsonl")]
    assert steps == sorted(set(steps))  # one continuous log


def test_bad_algo_and_pqn_settings_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(ConfigError, match="agent.algo"):
        config_from_dict({"agent": {"algo": "ppo"}})
    with pytest.raises(ConfigError, match="num_minibatches=64 is more than the 32 transitions"):
        config_from_dict({"env": {"num_envs": 2}, "agent": {"algo": "pqn", "num_steps": 16, "num_minibatches": 64}})
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({**probe_pqn().model_dump(mode="json"),
                                    "env": {"id": "pixel_toy:PixelToy-v0", "vectorization": "native", "num_envs": 4}}))
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no natively batched version" in err and not (tmp_path / "o").exists()


def test_attack_and_defend_work_on_a_pqn_run(tmp_path):
    train(probe_pqn(total=1500), tmp_path / "pqn", quiet=True)
    assert main(["attack", "--run", str(tmp_path / "pqn"), "--out", str(tmp_path / "att"), "--episodes", "2",
                 "--attack", "dos", "--attack", "pgd:eps=8/255,steps=3"]) == 0
    m = json.loads((tmp_path / "att" / "metrics.json").read_text())
    assert m["attacks"]["dos"]["mean_return"] < m["clean"]["mean_return"]
    assert main(["defend", "--run", str(tmp_path / "pqn"), "--defense", "adversarial:steps=1",
                 "--out", str(tmp_path / "adv"), "--quiet"]) == 0
    assert yaml.safe_load((tmp_path / "adv" / "config.yaml").read_text())["agent"]["algo"] == "pqn"
    assert np.isfinite(evaluate_run(tmp_path / "adv", episodes=2, write=False)["mean_return"])


def test_terminal_memory_keeps_the_last_episode_ends_and_samples_only_them():
    from pixelpilot.training.pqn import TerminalMemory

    mem = TerminalMemory(3)
    obs = np.arange(5 * 2 * 2, dtype=np.uint8).reshape(5, 1, 2, 2)
    mem.add(obs[:2], np.array([0, 1]), np.array([-30.0, 2.5], np.float32))
    mem.add(obs[2:], np.array([2, 3, 0]), np.array([-30.0, -30.0, 2.5], np.float32))
    assert mem.size == 3                                                   # the ring holds the last 3 of 5
    o, a, g = mem.sample(200, np.random.default_rng(0))
    kept = {(int(x[0, 0, 0]), int(y), float(z)) for x, y, z in zip(o, a, g)}
    assert kept == {(8, 2, -30.0), (12, 3, -30.0), (16, 0, 2.5)}          # rows 2-4, each with its action and target
    d = TerminalMemory(2)                                                  # dict observations (one row per sensor)
    d.add({"a": obs[:3], "b": obs[:3, 0, 0]}, np.array([1, 2, 3]), np.zeros(3, np.float32))
    o, a, _ = d.sample(50, np.random.default_rng(1))
    assert set(a.tolist()) == {2, 3} and all(int(x[0, 0, 0]) == int(y[0]) for x, y in zip(o["a"], o["b"]))
    big = TerminalMemory(2)                                                # a batch larger than the ring
    big.add(obs, np.arange(5), np.arange(5, dtype=np.float32))
    assert big.size == 2 and set(big.sample(50, np.random.default_rng(2))[1].tolist()) == {3, 4}


def test_pqn_terminal_memory_holds_the_rollouts_terminations_and_joins_every_minibatch(tmp_path, monkeypatch):
    from pixelpilot.agents.pqn import PQNLearner

    seen, made = [], []
    update = PQNLearner.update

    def recording(self, obs, actions, returns, transform=None, demo=None):
        seen.append((made[0].size, len(actions), returns.detach().clone()))
        return update(self, obs, actions, returns, transform, demo=demo)

    monkeypatch.setattr(PQNLearner, "update", recording)
    cfg = config_from_dict({
        "env": {"id": "pixelpilot/Navigation-v0", "num_envs": 8, "vectorization": "native",
                "kwargs": {"size": 16, "grid": 8, "max_steps": 16, "collision_reward": -300.0, "goal_reward": 25.0}},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 16, "layer_norm": True},
        "agent": {"algo": "pqn", "num_steps": 8, "num_minibatches": 4, "update_epochs": 1, "reward_scale": 0.1,
                  "terminal_memory": 32, "terminal_samples": 5},
        "train": {"total_timesteps": 512, "torch_threads": 1, "checkpoint_interval": 512},
        "eval": {"episodes": 1, "interval": 0},
    })
    from pixelpilot.training import pqn

    class Kept(pqn.TerminalMemory):   # the memory train_pqn makes, kept for the checks below
        def __init__(self, capacity):
            super().__init__(capacity)
            made.append(self)

    monkeypatch.setattr(pqn, "TerminalMemory", Kept)
    train(cfg, tmp_path / "run", quiet=True)
    mem = made[0]
    assert 0 < mem.size <= 32
    # a termination's target is its scaled reward alone: a crash (-30) or the goal (+2.5, after the move's -0.1)
    ends = {-30.0, -30.1, 2.5, 2.4}
    assert set(np.round(mem.targets[:mem.size], 4).tolist()) <= ends
    # <= 16 of a rollout's 64 transitions per minibatch; once the memory holds ends, 5 of them join each
    assert all(n <= 16 for held, n, _ in seen if held == 0)
    joined = [(n, g) for held, n, g in seen if held > 0]
    assert joined and all(1 <= n - 5 <= 16 and set(np.round(g[-5:].numpy(), 4).tolist()) <= ends for n, g in joined)


def test_terminal_memory_needs_both_settings(tmp_path):
    with pytest.raises(ConfigError, match="terminal_memory and agent.terminal_samples go together"):
        config_from_dict({"agent": {"algo": "pqn", "terminal_memory": 100}})


def test_pqn_evaluates_when_its_weights_change_not_mid_rollout(tmp_path, monkeypatch):
    from pixelpilot.training import pqn, services

    seen, rollouts = [], []

    class Kept(pqn.Rollout):   # the rollout train_pqn fills, to see its size at each evaluation
        def __init__(self):
            super().__init__()
            if not rollouts:
                rollouts.append(self)

    real = services.run_episodes

    def spy(learner, *args, **kwargs):
        seen.append((len(rollouts[0]), learner.num_updates))
        return real(learner, *args, **kwargs)

    monkeypatch.setattr(pqn, "Rollout", Kept)
    monkeypatch.setattr(services, "run_episodes", spy)
    cfg = probe_pqn(total=1200).model_dump(mode="json")
    cfg["eval"] = {"episodes": 2, "interval": 100}  # due every 100 steps, a rollout is 128
    train(config_from_dict(cfg), tmp_path / "run", quiet=True)
    assert len(seen) >= 8
    assert all(size == 0 and updates > 0 for size, updates in seen), seen  # right after a learn
    assert len({updates for _, updates in seen}) == len(seen)  # never twice on the same weights
    rows = read_progress(tmp_path / "run" / "evaluations.jsonl")
    assert len(rows) == len(seen)


def test_every_agent_algo_the_config_accepts_has_its_loop_in_the_registry():
    from typing import get_args

    from pixelpilot.config import AgentConfig
    from pixelpilot.training import LOOPS
    from pixelpilot.training.dqn import train_dqn
    from pixelpilot.training.pqn import train_pqn

    assert set(get_args(AgentConfig.model_fields["algo"].annotation)) == set(LOOPS) == {"dqn", "pqn"}
    assert LOOPS["dqn"] is train_dqn and LOOPS["pqn"] is train_pqn


def test_bootstrap_values_in_cpu_chunks_equal_one_forward_over_the_rollout():
    import gymnasium as gym

    from pixelpilot.agents.pqn import PQNLearner
    from pixelpilot.config import AgentConfig, NetworkConfig
    from pixelpilot.training import pqn as loop

    space = gym.spaces.Box(0, 255, (3, 16, 16), np.uint8)
    torch.manual_seed(0)
    learner = PQNLearner(space, gym.spaces.Discrete(4), AgentConfig(algo="pqn"),
                         NetworkConfig(name="conv", layers=[[8, 3, 1, 1], [16, 3, 2, 1]], fc_size=32, layer_norm=True))
    rows = 2 * loop.VALUE_CHUNK["cpu"] + 37   # two whole chunks and a part
    obs = np.random.default_rng(0).integers(0, 256, (rows, 3, 16, 16), dtype=np.uint8)
    chunked = loop._next_values(learner, obs, rows)
    assert chunked.shape == (rows,)
    assert torch.equal(chunked, learner.max_q(obs))   # to the bit: the chunk size moves no PQN result


def test_precision_picks_bfloat16_only_where_asked_and_evaluation_stays_float32():
    import gymnasium as gym

    from pixelpilot.agents.pqn import PQNLearner, autocast_dtype
    from pixelpilot.config import AgentConfig, NetworkConfig

    assert autocast_dtype("float32", True) is None and autocast_dtype("bfloat16", False) is torch.bfloat16
    assert autocast_dtype("auto", True) is torch.bfloat16 and autocast_dtype("auto", False) is None
    space = gym.spaces.Box(0, 255, (3, 16, 16), np.uint8)
    net = NetworkConfig(name="conv", layers=[[8, 3, 1, 1], [16, 3, 2, 1]], fc_size=32, layer_norm=True)
    obs = np.random.default_rng(0).integers(0, 256, (64, 3, 16, 16), dtype=np.uint8)
    learners = {}
    for precision in ("float32", "bfloat16"):
        torch.manual_seed(0)
        learners[precision] = PQNLearner(space, gym.spaces.Discrete(4), AgentConfig(algo="pqn", precision=precision),
                                         net)
    full, mixed = learners["float32"], learners["bfloat16"]
    assert full.dtype is None and mixed.dtype is torch.bfloat16
    with mixed.mixed():   # the training forward in bfloat16: near float32's, not equal to it
        q_mixed = mixed.q_values(obs)
    assert q_mixed.dtype == torch.bfloat16
    q_full = full.q_values(obs)
    torch.testing.assert_close(q_mixed.float(), q_full, atol=0.05, rtol=0.05)
    assert not torch.equal(q_mixed.float(), q_full)
    assert mixed.q_values(obs).dtype == torch.float32 and torch.equal(mixed.q_values(obs), q_full)  # evaluation
    assert mixed.max_q(obs).dtype == torch.float32
    # updates in bfloat16 keep float32 weights and learn: the loss on a fixed batch falls
    actions, returns = torch.zeros(64, dtype=torch.long), torch.ones(64)
    losses = [float(mixed.update(obs, actions, returns).loss) for _ in range(30)]
    assert all(p.dtype == torch.float32 for p in mixed.q.parameters())
    assert losses[-1] < 0.2 * losses[0]


def test_precision_other_than_float32_is_refused_for_dqn():
    with pytest.raises(ConfigError, match="agent.precision=bfloat16 is PQN's"):
        config_from_dict({"env": {"id": "CartPole-v1"}, "agent": {"algo": "dqn", "precision": "bfloat16"}})
