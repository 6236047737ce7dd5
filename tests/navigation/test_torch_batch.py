"""The navigation world's torch batch (env.vectorization: torch) against the numpy batch, and PQN's
device rollout against the host rollout on the same transitions."""

import json

import numpy as np
import pytest
import torch
import yaml

from kill_runs import kill_after_checkpoint, spawn_train

from pixelpilot.cli import main
from pixelpilot.config import config_from_dict
from pixelpilot.reporting.logger import read_progress
from pixelpilot.training.collector import Collector
from pixelpilot.training.device_rollout import DeviceRollout
from pixelpilot.training.pqn import Rollout
from pixelpilot.worlds.navigation.baselines import shortest_path_action
from pixelpilot.worlds.navigation.env import NavigationVectorEnv
from pixelpilot.worlds.navigation.layout import goal_distances
from pixelpilot.worlds.navigation.torch_env import TorchNavigationBatch

WORLDS = [dict(size=16, grid=8, max_steps=6),
          dict(size=32, grid=8, shaping=0.1, max_steps=9, wall="collide", actions=8),
          dict(size=16, grid=8, shaping=0.2, shaping_potential="value", layout_split="val")]


@pytest.mark.parametrize("kw", WORLDS, ids=["plain", "shaped-collide-8", "value-shaping"])
def test_torch_batch_steps_as_the_numpy_batch_across_queue_refills(kw):
    n = 5
    ref, tb = NavigationVectorEnv(n, **kw), TorchNavigationBatch(n, reset_queue=3, **kw)
    a, ia = ref.reset(seed=5)
    b, ib = tb.reset(seed=5)
    np.testing.assert_array_equal(a, b.numpy())
    np.testing.assert_array_equal(ia["layout_seed"], ib["layout_seed"].numpy())
    rng, resets = np.random.default_rng(0), 0
    for t in range(70):
        act = rng.integers(0, ref.single_action_space.n, n)
        # the shortest_path guide of the torch batch, on its device, is the numpy guide's move
        want = [shortest_path_action(goal_distances(ref._blocked[i], tuple(ref._goal[i]), ref.s.moves), ref._pos[i],
                                     ref.s.moves) for i in range(n)]
        np.testing.assert_array_equal(tb.shortest_path_actions().numpy(), want, err_msg=f"guide, step {t}")
        xa, ra, ta, ua, ia = ref.step(act)
        xb, rb, tb_, ub, ib = tb.step(torch.as_tensor(act))
        np.testing.assert_array_equal(xa, xb.numpy(), err_msg=f"frame, step {t}")
        np.testing.assert_allclose(ra, rb.numpy(), rtol=1e-5, atol=1e-4, err_msg=f"reward, step {t}")
        np.testing.assert_array_equal(ta, tb_.numpy())
        np.testing.assert_array_equal(ua, ub.numpy())
        assert set(ia) == set(ib)
        for key in ia:
            np.testing.assert_allclose(np.asarray(ia[key], float), ib[key].numpy().astype(float), atol=1e-4,
                                       err_msg=f"info {key}, step {t}")
        resets += int((ta | ua).sum())
        if t == 35:  # an unseeded reset takes each env's next layout in both
            np.testing.assert_array_equal(ref.reset()[0], tb.reset()[0].numpy())
    assert resets > 3 * n  # more resets than one queue holds: the queues were refilled
    assert tb.metadata["pixelpilot.device_batch"]
    assert ("unshaped_reward" in ib) == bool(kw.get("shaping"))  # the task's reward beside the shaped one


def test_device_rollout_holds_the_host_rollouts_transitions_and_episodes():
    kw, n, steps = dict(size=16, grid=8, max_steps=5, shaping=0.5), 4, 12
    host_envs, dev_envs = NavigationVectorEnv(n, **kw), TorchNavigationBatch(n, **kw)
    host = Rollout()
    collector = Collector(host_envs, host)
    collector.reset(seed=3)
    dev = DeviceRollout(dev_envs, steps)
    dev.reset(seed=3)
    rng = np.random.default_rng(1)
    finished = []
    for _ in range(steps):
        act = rng.integers(0, 4, n)
        res = collector.step(act)
        finished += list(zip(res.finished_returns, res.finished_lengths, res.finished_success))
        dev.step(torch.as_tensor(act))
    got = dev.finished()
    assert got.vector_steps == steps and got.n_real == int(np.concatenate(host.valid).sum())
    assert got.finished_returns == pytest.approx([r for r, _, _ in finished])
    assert list(zip(got.finished_lengths, got.finished_success)) == [(n_, ok) for _, n_, ok in finished]
    assert len(finished) >= n  # episodes ended (5-step limit) and are reported in step order
    assert got.finished_real == sorted(got.finished_real) and got.finished_real[-1] <= got.n_real
    valid = torch.as_tensor(np.stack(host.valid))
    np.testing.assert_array_equal(dev.valid.numpy(), valid.numpy())
    np.testing.assert_array_equal(dev.obs[:-1].numpy(), np.stack(host.obs))
    np.testing.assert_array_equal(dev.obs[1:].numpy(), np.stack(host.next_obs))  # next obs = the next step's obs
    np.testing.assert_allclose(dev.rewards.numpy(), np.stack(host.rewards), atol=1e-5)
    np.testing.assert_array_equal(dev.terminated.numpy(), np.stack(host.terminated))
    np.testing.assert_array_equal(dev.actions.numpy(), np.stack(host.actions))
    with pytest.raises(RuntimeError, match="full"):
        dev.step(torch.zeros(n, dtype=torch.long))


def _torch_pqn(total=4096, **train_kw):
    return config_from_dict({
        "name": "nav-torch-pqn",
        "env": {"id": "pixelpilot/Navigation-v0", "num_envs": 32, "vectorization": "torch",
                "kwargs": {"size": 16, "grid": 8, "obstacles": [1, 2], "obstacle_cells": [1, 2], "max_steps": 16,
                           "shaping": 10.0, "shaping_gamma": 0.9},
                "eval_kwargs": {"shaping": 0.0, "layout_split": "val"}},
        "network": {"name": "conv", "layers": [[8, 3, 1, 1], [16, 3, 2, 1]], "fc_size": 64, "layer_norm": True},
        "agent": {"algo": "pqn", "gamma": 0.9, "reward_scale": 0.1, "num_steps": 16, "num_minibatches": 4,
                  "update_epochs": 2, "loss": "huber", "terminal_memory": 512, "terminal_samples": 16,
                  "exploration_fraction": 0.2, "exploration_final_eps": 0.1, "demo_loss_weight": 1.0,
                  "symmetry_augment": True},
        "guide": {"policy": "shortest_path", "initial_fraction": 0.5, "final_fraction": 0.0, "fraction_steps": 3000},
        "train": {"total_timesteps": total, "log_interval": 1024, "checkpoint_interval": 2048, "torch_threads": 1,
                  **train_kw},
        "eval": {"episodes": 10, "interval": 0},
    })


def test_pqn_on_the_torch_batch_trains_logs_and_resumes_after_sigkill(tmp_path):
    path, run = tmp_path / "c.yaml", tmp_path / "run"
    path.write_text(yaml.safe_dump(_torch_pqn().model_dump(mode="json")))
    assert kill_after_checkpoint(spawn_train(path, run), run, 2048) is not None, "run finished before it was killed"
    assert main(["train", "--resume", str(run), "--quiet"]) == 0
    state = json.loads((run / "checkpoints" / json.loads((run / "checkpoints" / "latest.json").read_text())["path"]
                        / "state.json").read_text())
    assert state["counters"]["env_steps"] >= 4096 and state["counters"]["resumes"] == 1
    assert state["counters"]["vector_steps"] >= 4096 // 32
    rows = read_progress(run / "progress.jsonl")
    assert [r["step"] for r in rows] == sorted({r["step"] for r in rows})  # one continuous log
    assert rows[-1]["updates"] > 0 and np.isfinite(rows[-1]["loss"]) and rows[-1]["episodes"] > 100
    episodes = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    steps = [e["step"] for e in episodes]
    # each episode logged at the step it ended, not all at its rollout's end
    assert steps == sorted(steps) and len(set(steps)) > len(episodes) // 4
    assert all(isinstance(e["success"], bool) for e in episodes) and any(e["success"] for e in episodes)
    assert max(e["return"] for e in episodes) <= 25  # logged in the task's reward (Table 1), not the shaped one


def test_torch_vectorization_is_refused_where_it_cannot_run(tmp_path, capsys):
    good = _torch_pqn().model_dump(mode="json")
    cases = [({"agent": {**good["agent"], "algo": "dqn"}}, "set agent.algo=pqn"),
             ({"env": {**good["env"], "id": "pixelpilot/Illumination-v0", "kwargs": {}, "eval_kwargs": {}}},
              "has no torch batch")]
    for i, (change, words) in enumerate(cases):
        path = tmp_path / f"c{i}.yaml"
        path.write_text(yaml.safe_dump({**good, **change}))
        assert main(["train", "--config", str(path), "--out", str(tmp_path / f"o{i}"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and words in err, err
        assert not (tmp_path / f"o{i}").exists()


def test_act_tensor_is_greedy_where_it_does_not_explore():
    from pixelpilot.agents.pqn import PQNLearner

    cfg = _torch_pqn()
    envs = TorchNavigationBatch(64, size=16, grid=8)
    torch.manual_seed(0)
    lr = PQNLearner(envs.single_observation_space, envs.single_action_space, cfg.agent, cfg.network)
    obs, _ = envs.reset(seed=0)
    greedy = lr.q_values(obs).argmax(dim=1)
    assert torch.equal(lr.act_tensor(obs, 0.0), greedy)
    assert lr.q_values(obs).argmax(dim=1).unique().numel() > 1  # the check below can tell a greedy row apart
    torch.manual_seed(1)
    mixed = torch.stack([lr.act_tensor(obs, 0.5) for _ in range(20)])
    agree = (mixed == greedy).float().mean().item()
    assert 0.5 < agree < 0.75 + 0.1  # half explore, a quarter of those pick the greedy move by chance: ~0.625
    wild = torch.stack([lr.act_tensor(obs, 1.0) for _ in range(20)])
    assert wild.min() >= 0 and wild.max() < envs.single_action_space.n and 0.1 < (wild == greedy).float().mean() < 0.4


def test_attack_and_defend_work_on_a_torch_batch_run(tmp_path):
    from pixelpilot.training.loop import train

    train(_torch_pqn(total=2048), tmp_path / "run", quiet=True)
    assert main(["attack", "--run", str(tmp_path / "run"), "--out", str(tmp_path / "att"), "--episodes", "2",
                 "--attack", "dos"]) == 0
    assert set(json.loads((tmp_path / "att" / "metrics.json").read_text())["attacks"]) == {"dos"}
    # the defense's hooks read numpy batches: it retrains on the world's numpy batch
    assert main(["defend", "--run", str(tmp_path / "run"), "--defense", "adversarial:steps=1",
                 "--out", str(tmp_path / "adv"), "--quiet"]) == 0
    cfg = yaml.safe_load((tmp_path / "adv" / "config.yaml").read_text())
    assert cfg["env"]["vectorization"] == "native" and cfg["agent"]["algo"] == "pqn"
