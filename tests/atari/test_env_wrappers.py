"""env.wrappers from the config: the list reaches every env a run makes (training, periodic and final
evaluation, attack, export), train_only entries stay out of evaluations, frames are stacked by
replay.frame_stack after the list, and every bad list is one line with exit status 2."""

import json

import numpy as np
import pytest
import yaml
from atari_toys import PadObservation

from pixelpilot.cli import main
from pixelpilot.config import config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.deploy.onnx import export_onnx
from pixelpilot.envs import make_env, make_vector_env
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.training.loop import train

PAD = {"name": "atari_toys:PadObservation", "kwargs": {"width": 2}}
SCALE = {"name": "atari_toys:ScaleReward", "kwargs": {"factor": 10.0}, "train_only": True}


def toy_config(wrappers, **sections) -> dict:
    cfg = {"name": "wrapped", "env": {"id": "pixel_toy:PixelToy-v0", "wrappers": wrappers},
           "network": {"name": "conv", "layers": [[4, 3, 1]], "fc_size": 16},
           "agent": {"learning_starts": 64, "batch_size": 16, "target_update_interval": 64},
           "replay": {"capacity": 1000},
           "train": {"total_timesteps": 192, "device": "cpu", "torch_threads": 1, "log_interval": 64,
                     "checkpoint_interval": 1000},
           "eval": {"episodes": 2, "interval": 96}}
    for key, value in sections.items():
        cfg[key] = {**cfg.get(key, {}), **value}
    return cfg


def test_the_wrapper_list_reaches_training_evaluation_attack_and_export(tmp_path, capsys):
    cfg = config_from_dict(toy_config([PAD, SCALE]))
    made = PadObservation.made
    result = train(cfg, tmp_path / "run", quiet=True)
    # the training env and the two periodic evaluations' envs were all wrapped: the network's FC layer
    # takes 4 maps of 6x8 (8x10 through a 3x3 conv), not 6x6 (8x8)
    assert result.learner.q.encoder.fc[0].in_features == 4 * 6 * 8
    assert PadObservation.made - made >= 3
    assert len((tmp_path / "run" / "evaluations.jsonl").read_text().splitlines()) == 2
    # train_only: training games pay 10 per right answer (8 steps), evaluations the env's own 1
    episodes = [json.loads(x) for x in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    assert all(e["return"] % 10 == 0 for e in episodes) and max(e["return"] for e in episodes) > 8
    made = PadObservation.made
    m = evaluate_run(tmp_path / "run", write=False)
    assert PadObservation.made > made and all(r <= 8 for r in m["returns"])
    made = PadObservation.made
    meta = export_onnx(tmp_path / "run", tmp_path / "model.onnx")
    assert meta["observation"][0]["shape"] == [1, 8, 10] and PadObservation.made > made
    assert meta["wrappers"] == [{"name": "atari_toys:PadObservation", "kwargs": {"width": 2}}]
    made = PadObservation.made
    code = main(["attack", "--run", str(tmp_path / "run"), "--out", str(tmp_path / "attack"), "--episodes", "2",
                 "--attack", "dos"])
    assert code == 0, capsys.readouterr().err
    assert PadObservation.made > made


def test_train_only_wrappers_stay_out_of_evaluation_envs_and_the_stack_comes_last():
    cfg = config_from_dict(toy_config([PAD, SCALE], replay={"frame_stack": 3}))
    train_env, eval_env = make_env(cfg.env), make_env(cfg.env, evaluation=True)
    assert train_env.observation_space.shape == (3, 1, 8, 10) == eval_env.observation_space.shape
    names = []
    env = train_env
    while hasattr(env, "env"):
        names.append(type(env).__name__)
        env = env.env
    assert names[:3] == ["FrameStackObservation", "ScaleReward", "PadObservation"]
    assert "ScaleReward" not in repr(eval_env)
    obs, _ = train_env.reset(seed=0)
    assert obs.shape == (3, 1, 8, 10) and not obs[..., 8:].any()   # the padded columns, stacked
    vec = make_vector_env(cfg.env, num_envs=2)
    assert vec.single_observation_space.shape == (3, 1, 8, 10)
    for e in (train_env, eval_env, vec):
        e.close()


def _train_cli(tmp_path, capsys, wrappers, sets=()) -> tuple[int, str]:
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(toy_config(wrappers)))
    argv = ["train", "--config", str(path), "--out", str(tmp_path / "out"), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize("wrappers, sets, words", [
    ([{"name": "gymnasium.wrappers:FrameStackObservation", "kwargs": {"stack_size": 4}}], ["replay.frame_stack=4"],
     "replay.frame_stack stacks them as well"),
    ([{"name": "nowrapper"}], [], "is not a 'module:Class' path"),
    ([{"name": "no_such_module_xyz:Wrap"}], [], "cannot import 'no_such_module_xyz'"),
    ([{"name": "gymnasium.wrappers:NoSuchWrapper"}], [], "has no 'NoSuchWrapper'"),
    ([{"name": "gymnasium.spaces:Box"}], [], "is not a gymnasium.Wrapper subclass"),
    ([{"name": "atari_toys:PadObservation", "kwargs": {"bogus": 1}}], [], "rejects its kwargs {'bogus': 1}"),
    ([{"name": "gymnasium.wrappers:DtypeObservation", "kwargs": {"dtype": "float32"}}], [],
     "pixels stay uint8 until the network"),
    ([{"name": "atari_toys:ReshapeImage", "kwargs": {"shape": [8, 8]}}], [], "without a channel axis"),
    ([{"name": "atari_toys:ReshapeImage", "kwargs": {"shape": [8, 8, 1]}}], [], "is channels-last"),
    ([{"name": "pixelpilot.envs.atari:EpisodicLife"}], [], "mark it train_only: true"),
])
def test_bad_wrapper_lists_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, wrappers, sets, words):
    code, err = _train_cli(tmp_path, capsys, wrappers, sets)
    assert code == 2 and len(err.splitlines()) == 1 and words in err, err
    assert not (tmp_path / "out").exists()


def test_wrappers_cannot_wrap_a_native_batch():
    cfg = config_from_dict(toy_config([PAD], env={"id": "CartPole-v1", "vectorization": "native"}))
    with pytest.raises(PixelpilotError, match="use env.vectorization=sync or async"):
        make_vector_env(cfg.env)


def test_configs_without_wrappers_save_as_before():
    cfg = config_from_dict({"env": {"id": "CartPole-v1"}})
    dumped = cfg.model_dump(mode="json")["env"]
    assert "wrappers" not in dumped and "envpool_kwargs" not in dumped
    env = make_env(cfg.env)
    assert type(env).__name__ != "FrameStackObservation" and np.shape(env.reset(seed=0)[0]) == (4,)
    env.close()


def test_a_loaded_run_imports_a_wrapper_module_only_when_trusted(tmp_path, monkeypatch):
    from pixelpilot.config import code_modules
    from pixelpilot.core.trust import ALLOW_VAR, TRUST_ALL_VAR, check_module

    cfg = config_from_dict(toy_config([PAD, {"name": "pixelpilot.envs.atari:FireReset"}]))
    assert ("env.wrappers[0].name", "atari_toys") in code_modules(cfg)
    assert ("env.wrappers[1].name", "pixelpilot.envs.atari") in code_modules(cfg)
    monkeypatch.delenv(ALLOW_VAR, raising=False)
    monkeypatch.delenv(TRUST_ALL_VAR, raising=False)
    with pytest.raises(PixelpilotError, match="--trust-code"):
        check_module("atari_toys", "env.wrappers[0].name", "run/config.yaml")
    check_module("pixelpilot.envs.atari", "env.wrappers[1].name", "run/config.yaml")
