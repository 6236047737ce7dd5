"""Training defenses: attack augmentation, PGD adversarial training, `pixelpilot defend` and the
vanilla-vs-defended comparison (tiny PixelProbe runs: a few seconds of training each)."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from probe_runs import probe_config

import pixelpilot.worlds  # noqa: F401
from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.robustness.compare import compare_grids, render_comparison
from pixelpilot.cli import main
from pixelpilot.config import config_from_dict, config_to_yaml, load_config
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.replay.buffer import Batch
from pixelpilot.robustness.defenses import (
    AUGMENT_PRESETS,
    AdversarialBatches,
    AdversarialTrainingConfig,
    adversarial_batch,
    parse_defense_specs,
)
from pixelpilot.tasks.common import train_config as train

PROBE_COLOURS = {0, 40, 220, 250}  # a clean PixelProbe frame: black, and the cue's three channels


def probe_with(defense: dict | None, total=600):
    data = probe_config(1, total=total).model_dump(mode="json")
    data["agent"]["learning_starts"] = 100
    data["eval"]["interval"] = 300  # periodic evaluations during training
    data["eval"]["episodes"] = 2
    if defense is not None:
        data["defense"] = defense
    return config_from_dict(data)


# --------------------------------------------------------------------------- config
def test_configs_without_a_defense_load_and_save_as_before():
    for f in ("configs/cartpole.yaml", "configs/illumination.yaml", "configs/navigation.yaml"):
        cfg = load_config(f)
        assert cfg.defense is None and "defense" not in yaml.safe_load(config_to_yaml(cfg))
    cfg = probe_with({"adversarial": {"eps": "4/255"}, "augment": [AUGMENT_PRESETS["dos"]]})
    again = config_from_dict(yaml.safe_load(config_to_yaml(cfg)))
    assert again == cfg and again.defense.adversarial.eps == "4/255"  # the spec's form is kept
    assert again.defense.adversarial.eps_value == pytest.approx(4 / 255)
    assert config_from_dict({"defense": {"adversarial": {"eps": 0.0157}}}).defense.adversarial.eps_value == 0.0157


# --------------------------------------------------------------------------- augmentation
def test_augmentation_attacks_what_replay_stores_and_never_the_evaluation_env(tmp_path, monkeypatch):
    import pixelpilot.evaluation.evaluate as ev
    from pixelpilot.training import dqn

    stored, evaluated = [], []

    class Recording(dqn.ReplayBuffer):
        def add(self, obs, *args, **kwargs):
            stored.append(np.array(obs))
            return super().add(obs, *args, **kwargs)

    real_make_env = ev.make_env

    def recording_make_env(cfg, evaluation=False, **kw):
        env = real_make_env(cfg, evaluation=evaluation, **kw)
        return gym.wrappers.TransformObservation(env, lambda o: evaluated.append(o.copy()) or o,
                                                 env.observation_space)

    monkeypatch.setattr(dqn, "ReplayBuffer", Recording)
    monkeypatch.setattr(ev, "make_env", recording_make_env)
    train(probe_with({"augment": ["noise:std=40"]}), tmp_path / "aug", quiet=True)
    assert stored and evaluated
    # every stored training reading carries the noise (a clean probe frame has 4 grey levels)...
    assert all(len(set(np.unique(o).tolist()) - PROBE_COLOURS) > 10 for o in stored[:50])
    # ...and every reading the periodic evaluation played on is clean
    assert all(set(np.unique(o).tolist()) <= PROBE_COLOURS for o in evaluated)

    stored.clear()
    train(probe_with(None), tmp_path / "clean", quiet=True)  # no defense: replay holds clean frames
    assert all(set(np.unique(o).tolist()) <= PROBE_COLOURS for o in stored)


def test_random_dos_augmentation_blanks_about_its_share_of_training_frames(tmp_path, monkeypatch):
    from pixelpilot.training import dqn

    stored = []

    class Recording(dqn.ReplayBuffer):
        def add(self, obs, *args, **kwargs):
            stored.append(np.array(obs))
            return super().add(obs, *args, **kwargs)

    monkeypatch.setattr(dqn, "ReplayBuffer", Recording)
    # bursts of 5 starting with probability 0.05: on a share 5*0.05/(1+5*0.05) = 0.2 of the steps
    train(probe_with({"augment": ["dos:frequency=0.05,duration=5"]}, total=2000), tmp_path / "dos", quiet=True)
    frames = np.concatenate(stored)
    blank = (frames.reshape(len(frames), -1).max(axis=1) == 0).mean()
    assert 0.1 < blank < 0.3, blank


# --------------------------------------------------------------------------- adversarial training
def probe_learner(seed=0):
    space = gym.spaces.Box(0, 255, (3, 16, 16), np.uint8)
    cfg = probe_config(1)
    torch.manual_seed(seed)
    return DQNLearner(space, gym.spaces.Discrete(4), cfg.agent, cfg.network, "cpu"), space


def probe_batch(n=32, seed=0):
    from pixelpilot.worlds.probe import render_cue

    rng = np.random.default_rng(seed)
    obs = render_cue(rng.integers(0, 4, n), 16, 4, noise=rng.integers(0, 60, (n, 3, 16, 16)).astype(np.uint8))
    nxt = render_cue(rng.integers(0, 4, n), 16, 4)
    return Batch(obs, rng.integers(0, 4, n).astype(np.int64), rng.random(n).astype(np.float32),
                 np.full(n, 0.9, np.float32), nxt, np.ones(n, np.float32), np.arange(n))


def test_adversarial_batch_perturbs_its_share_within_eps_and_stays_uint8():
    learner, space = probe_learner()
    b = probe_batch()
    before = b.obs.copy()
    adv, k = adversarial_batch(learner.q, b.obs, space, 8 / 255, steps=3, fraction=0.5,
                               rng=np.random.default_rng(0))
    assert k == 16 and adv.dtype == np.uint8 and adv.shape == b.obs.shape
    np.testing.assert_array_equal(b.obs, before)  # the replay's batch is not modified
    diff = adv.astype(int) - b.obs.astype(int)
    assert np.abs(diff).max() == 8  # the whole budget is used, never more
    assert all(np.abs(diff[i]).sum() > 0 for i in range(k))  # every row of the share is perturbed
    np.testing.assert_array_equal(adv[k:], b.obs[k:])  # the rest is clean
    # the PGD rows move the Q-values away from the greedy action: its softmax probability drops
    with torch.no_grad():
        q0, q1 = learner.q(torch.as_tensor(b.obs[:k])), learner.q(torch.as_tensor(adv[:k]))
    g = q0.argmax(1)
    p0 = q0.softmax(1).gather(1, g[:, None]).mean()
    p1 = q1.softmax(1).gather(1, g[:, None]).mean()
    assert p1 < p0
    assert adversarial_batch(learner.q, b.obs, space, 8 / 255, 3, 0.01, np.random.default_rng(0))[1] == 0


def test_adversarial_update_changes_weights_and_keeps_clean_td_targets():
    adv = AdversarialBatches(AdversarialTrainingConfig(eps="8/255", steps=2, fraction=0.5))
    learner, _ = probe_learner()
    plain, _ = probe_learner()
    w0 = [p.detach().clone() for p in learner.q.parameters()]
    seen = []
    learner.q_target.register_forward_hook(lambda m, inp, out: seen.append(inp[0].numpy().copy()))
    b = probe_batch()
    learner.update(b, transform=adv)
    plain.update(b)
    changed = [not torch.equal(a, p) for a, p in zip(w0, learner.q.parameters())]
    assert all(changed)
    # the TD target was computed from the clean next observations
    np.testing.assert_array_equal(seen[0], b.next_obs)
    # and the update differs from the clean one from the same weights (the PGD rows count)
    assert any(not torch.equal(a, p) for a, p in zip(learner.q.parameters(), plain.q.parameters()))
    # no transform is the plain update
    l2, _ = probe_learner()
    l2.update(b)
    assert all(torch.equal(a, p) for a, p in zip(l2.q.parameters(), plain.q.parameters()))


# --------------------------------------------------------------------------- defend + compare
def test_defend_end_to_end_then_attack_compare(image_run, tmp_path, capsys):
    out = tmp_path / "defended"
    argv = ["defend", "--run", str(image_run), "--out", str(out), "--quiet",
            "--defense", "adversarial:eps=16/255,steps=2", "--defense", "augment:noise"]
    assert main(argv) == 0, capsys.readouterr().err
    v = yaml.safe_load((image_run / "config.yaml").read_text())
    d = yaml.safe_load((out / "config.yaml").read_text())
    assert d.pop("defense") == {
        "augment": [AUGMENT_PRESETS["noise"]],
        "adversarial": {"eps": "16/255", "steps": 2, "alpha": None, "fraction": 0.5, "start_step": 0},
        "fail_safe_action": None,
    }
    assert d == v  # same env, agent, budget and seed: the runs compare

    cmp_out = tmp_path / "cmp"
    specs = ["dos:frequency=0.2,duration=3", "pgd:eps=16/255,steps=3"]
    argv = ["attack", "--run", str(out), "--compare", str(image_run), "--out", str(cmp_out), "--episodes", "3"]
    for s in specs:
        argv += ["--attack", s]
    assert main(argv) == 0, capsys.readouterr().err
    c = json.loads((cmp_out / "comparison.json").read_text())
    dm = json.loads((cmp_out / "metrics.json").read_text())
    vm = json.loads((cmp_out / "vanilla" / "metrics.json").read_text())
    assert dm["seeds"] == vm["seeds"] == [1_000_000, 1_000_001, 1_000_002]
    assert set(dm["attacks"]) == set(vm["attacks"]) == set(specs)
    rows = {r["attack"]: r for r in c["rows"]}
    assert set(rows) == {"clean", *specs}
    pgd = rows["pgd:eps=16/255,steps=3"]
    assert pgd["vanilla"]["mean_return"] == vm["attacks"]["pgd:eps=16/255,steps=3"]["mean_return"]
    kept = dm["attacks"]["pgd:eps=16/255,steps=3"]["mean_return"] / dm["clean"]["mean_return"]
    assert pgd["defended"]["defended"]["kept"] == pytest.approx(kept)
    assert pgd["defended"]["defended"]["goal_met"] == (kept >= 0.8)
    assert c["train_s"]["vanilla"] > 0 and c["train_s"]["defended"] > 0
    md = (cmp_out / "comparison.md").read_text()
    assert "| `pgd:eps=16/255,steps=3` |" in md and "goal" in md and "x vanilla" in md
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # nothing staged is left

    # reusing the vanilla grid: the defended run compares without rerunning it
    again = tmp_path / "cmp2"
    assert main(["attack", "--run", str(out), "--compare", str(cmp_out / "vanilla"), "--out", str(again)]) == 0
    c2 = json.loads((again / "comparison.json").read_text())
    assert c2["rows"] == c["rows"] and not (again / "vanilla").exists()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--defense", "firewall"], ["unknown defense 'firewall'"]),
        (["--defense", "augment:wat"], ["unknown augmentation 'wat'", "noise"]),
        (["--defense", "adversarial:eps=4"], ["eps=4", "fraction of the observation's range"]),
        (["--defense", "adversarial:steps=0"], ["adversarial.steps"]),
        (["--defense", "adversarial", "--defense", "adversarial"], ["given twice"]),
        ([], ["needs --defense"]),
        (["--defense", "augment", "--set", "train.seed=3"], ["only defense.*"]),
        (["--defense", "augment", "--set", "defense.augment=[dos]"], ["full-time DoS"]),
        (["--defense", "augment", "--set", "defense.augment=[pgd]"], ["use defense.adversarial"]),
        (["--defense", "augment", "--set", "defense.augment=['noise:sensor=lidar']"], ["sensor"]),
    ],
)
def test_defend_errors_are_one_line_exit_2_and_write_nothing(image_run, tmp_path, capsys, argv, words):
    out = tmp_path / "defended"
    assert main(["defend", "--run", str(image_run), "--out", str(out), "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and all(w in err for w in words), err
    assert not out.exists()


def test_defend_refuses_a_defended_run_and_a_missing_one(image_run, tmp_path, capsys):
    run = tmp_path / "d"
    (run).mkdir()
    cfg = probe_config(1).model_dump(mode="json")
    cfg["defense"] = {"augment": ["noise:std=8"]}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["defend", "--run", str(run), "--out", str(tmp_path / "o"), "--defense", "adversarial"]) == 2
    assert "already trained with a defense" in capsys.readouterr().err
    assert main(["defend", "--run", str(tmp_path / "nope"), "--out", str(tmp_path / "o"), "--defense", "augment"]) == 2
    assert "no such run folder" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_parse_defense_specs_presets():
    assert parse_defense_specs(["augment"]) == {"augment": [AUGMENT_PRESETS["dos"]]}
    assert parse_defense_specs(["augment:dos,noise"]) == {"augment": [AUGMENT_PRESETS["dos"], AUGMENT_PRESETS["noise"]]}
    assert parse_defense_specs(["adversarial"]) == {"adversarial": {}}
    with pytest.raises(PixelpilotError, match="augment:dos"):
        parse_defense_specs(["augment:dos,dos"])


# --------------------------------------------------------------------------- the comparison table
def _grid(clean, attacks, seeds=(1, 2)):
    return {
        "run": "r", "episodes": len(seeds), "seeds": list(seeds), "task_metric": None,
        "clean": {"mean_return": clean},
        "attacks": {k: {"mean_return": v} for k, v in attacks.items()},
        "ranking": list(attacks),
    }


def test_compare_grids_kept_goal_and_gap_by_hand():
    vanilla = _grid(100.0, {"pgd": 50.0, "dos": 20.0})
    defended = _grid(90.0, {"pgd": 81.0, "dos": 63.0})
    c = compare_grids(vanilla, {"adv": defended}, train_s={"vanilla": 100.0, "adv": 180.0})
    rows = {r["attack"]: r for r in c["rows"]}
    assert rows["pgd"]["vanilla"]["kept"] == pytest.approx(0.5)
    d = rows["pgd"]["defended"]["adv"]
    assert d["kept"] == pytest.approx(0.9) and d["goal_met"] and d["gap_points"] == 0
    assert d["vs_vanilla_clean"] == pytest.approx(0.81)
    d = rows["dos"]["defended"]["adv"]
    assert d["kept"] == pytest.approx(0.7) and not d["goal_met"] and d["gap_points"] == pytest.approx(10.0)
    assert rows["clean"]["defended"]["adv"]["vs_vanilla_clean"] == pytest.approx(0.9)
    assert c["summary"]["adv"] == {"goal_met": 1, "attacks": 2, "undefined": 0, "misses": ["dos"]}
    md = render_comparison(c)
    assert "**miss by 10 pts**" in md and "| `pgd` | 50 | 50 % | 81 | 90 % | met |" in md
    assert "adv: 180 s (1.80x vanilla)" in md
    # a non-positive clean return has no share: undefined, not a pass
    c = compare_grids(_grid(-5.0, {"pgd": -9.0}), {"adv": _grid(-4.0, {"pgd": -3.0})})
    assert c["rows"][1]["defended"]["adv"]["goal_met"] is None and c["summary"]["adv"]["undefined"] == 1
    with pytest.raises(PixelpilotError, match="same --attack"):
        compare_grids(vanilla, {"adv": _grid(90.0, {"pgd": 81.0}, seeds=(1, 2))})
