"""The generic conv tower, per-sensor encoders and network plug-ins; their bad input gives one line."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from pixelpilot.cli import main
from pixelpilot.config import NetworkConfig, config_from_dict
from pixelpilot.core.errors import ConfigError, PixelpilotError
from pixelpilot.models import build_q_network
from pixelpilot.training.loop import train


def img(c, h, w):
    return gym.spaces.Box(0, 255, (c, h, w), np.uint8)


def test_conv_network_from_layers_is_the_minatar_net():
    cfg = NetworkConfig(name="conv", layers=[[16, 3, 1]], fc_size=128)
    net = build_q_network(img(4, 10, 10), gym.spaces.Discrete(6), cfg)
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride) for c in convs] == [(4, 16, (3, 3), (1, 1))]
    fc = net.encoder.fc[0]
    assert (fc.in_features, fc.out_features) == (16 * 8 * 8, 128)  # 10 - 3 + 1 = 8
    assert net(torch.zeros(2, 4, 10, 10, dtype=torch.uint8)).shape == (2, 6)
    # optional padding and pooling: [filters, kernel, stride, padding, pool]
    net = build_q_network(img(1, 16, 16), gym.spaces.Discrete(2), NetworkConfig(name="conv", layers=[[8, 3, 1, 1, 2]]))
    assert net.encoder.fc[0].in_features == 8 * 8 * 8


def test_each_sensor_key_gets_its_own_encoder():
    space = gym.spaces.Dict({"camera": img(3, 84, 84), "lidar": img(1, 32, 32)})
    cfg = NetworkConfig(name="nature", encoders={"lidar": {"name": "conv", "layers": [[8, 5, 2], [16, 3, 2]]}})
    net = build_q_network(space, gym.spaces.Discrete(6), cfg)
    cam = [m.kernel_size[0] for m in net.encoder.towers["camera"].modules() if isinstance(m, torch.nn.Conv2d)]
    lid = [m.kernel_size[0] for m in net.encoder.towers["lidar"].modules() if isinstance(m, torch.nn.Conv2d)]
    assert cam == [8, 4, 3] and lid == [5, 3]
    # nature: 64*7*7 features; lidar: 32 -> 14 -> 6 with 16 filters
    assert net.encoder.fc[0].in_features == 64 * 7 * 7 + 16 * 6 * 6
    obs = {"camera": torch.zeros(2, 3, 84, 84, dtype=torch.uint8), "lidar": torch.zeros(2, 1, 32, 32, dtype=torch.uint8)}
    assert net(obs).shape == (2, 6)
    # a name alone is an encoder too
    net = build_q_network(space, gym.spaces.Discrete(6), NetworkConfig(name="nature", encoders={"lidar": "illumination"}))
    assert sum(isinstance(m, torch.nn.Conv2d) for m in net.encoder.towers["lidar"].modules()) == 4


def test_a_vector_key_named_in_encoders_gets_an_mlp_of_its_own():
    space = gym.spaces.Dict({"camera": img(3, 36, 36), "range": gym.spaces.Box(0, 5, (1,), np.float32)})
    plain = build_q_network(space, gym.spaces.Discrete(3), NetworkConfig(name="nature", fc_size=32))
    conv = plain.encoder.fc[0].in_features - 1            # unnamed, the vector joins as it is
    cfg = NetworkConfig(name="nature", fc_size=32, encoders={"range": {"name": "mlp", "hidden_sizes": [16, 8]}})
    torch.manual_seed(0)   # an unseeded init could leave every ReLU of the last layer dark (~0.4 % of draws)
    net = build_q_network(space, gym.spaces.Discrete(3), cfg)
    sizes = [(m.in_features, m.out_features) for m in net.encoder.towers["range"].modules()
             if isinstance(m, torch.nn.Linear)]
    assert sizes == [(1, 16), (16, 8)] and net.encoder.fc[0].in_features == conv + 8
    obs = {"camera": torch.zeros(2, 3, 36, 36, dtype=torch.uint8), "range": torch.tensor([[0.5], [2.0]])}
    feats = net.encoder.towers["range"](obs["range"])
    assert feats.shape == (2, 8) and not torch.equal(feats[0], feats[1])   # the reading changes the features
    with pytest.raises(ConfigError, match="network.encoders.range: 'range' is a vector \\(1,\\), not an image"):
        build_q_network(space, gym.spaces.Discrete(3), NetworkConfig(name="nature", encoders={"range": "nature"}))


def test_a_plugin_network_is_built_from_its_import_path():
    cfg = NetworkConfig(name="pixel_toy:TinyTower")
    net = build_q_network(img(1, 8, 8), gym.spaces.Discrete(2), cfg)
    assert net(torch.zeros(3, 1, 8, 8, dtype=torch.uint8)).shape == (3, 2)
    assert net.head.in_features == 16  # no FC unless fc_size: the plug-in's features go to the head


@pytest.mark.parametrize("cfg, match", [
    (NetworkConfig(name="nature", encoders={"radar": "conv"}), "network.encoders.radar: the env has no sensor 'radar'"),
    (NetworkConfig(name="conv", layers=[[16, 3, 1], [16, 5, 2], [16, 3, 1]]), "conv layer 2 .* shrinks the 1x1"),
    (NetworkConfig(name="conv"), "name conv needs layers"),
    (NetworkConfig(name="no_such_pkg.nets:Net"), "cannot import the network plug-in 'no_such_pkg.nets:Net'"),
    (NetworkConfig(name="pixel_toy:Missing"), "cannot import the network plug-in 'pixel_toy:Missing'"),
    (NetworkConfig(name="pixel_toy:WrongShape"), "output shape \\(1, 1, 8, 8\\); it must be an nn.Module returning"),
])
def test_bad_network_settings_name_the_key(cfg, match):
    space = gym.spaces.Dict({"camera": img(1, 8, 8)}) if cfg.encoders else img(1, 8, 8)
    with pytest.raises(ConfigError, match=match):
        build_q_network(space, gym.spaces.Discrete(2), cfg)


def test_bad_layer_specs_are_config_errors():
    with pytest.raises(ConfigError, match="network.layers.*filters, kernel, stride"):
        config_from_dict({"network": {"name": "conv", "layers": [[16, 3]]}})
    with pytest.raises(ConfigError, match="network.layers.*must be >= 1"):
        config_from_dict({"network": {"name": "conv", "layers": [[16, 0, 1]]}})
    with pytest.raises(ConfigError, match="network.hidden_sizes"):
        config_from_dict({"network": {"hidden_sizes": [64, -1]}})


def toy_config(**network):
    return config_from_dict({
        "name": "toy",
        "env": {"id": "pixel_toy:PixelToy-v0", "num_envs": 2},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 32, **network},
        "agent": {"learning_starts": 100, "batch_size": 32, "train_freq": 1, "target_update_interval": 100,
                  "learning_rate": 1e-3, "exploration_fraction": 0.3, "gamma": 0.0},
        "replay": {"capacity": 3000},
        "train": {"total_timesteps": 2500, "log_interval": 500, "checkpoint_interval": 2500, "torch_threads": 1},
        "eval": {"episodes": 4},
    })


def test_conv_network_learns_an_external_gymnasium_env_given_as_module_id(tmp_path):
    from pixelpilot.evaluation.evaluate import evaluate_run

    result = train(toy_config(), tmp_path / "toy", quiet=True)
    assert result.env_steps == 2500
    m = evaluate_run(tmp_path / "toy", episodes=10, write=False)
    assert m["mean_return"] >= 7.0  # 8 steps, +1 per right answer; chance is 4


def test_bad_network_on_the_cli_is_one_line_and_writes_nothing(tmp_path, capsys):
    import yaml

    cfg = toy_config(layers=[[8, 9, 1]]).model_dump(mode="json")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    assert main(["train", "--config", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "conv layer 0" in err and err.strip().count("\n") == 0
    assert not out.exists()
    with pytest.raises(PixelpilotError):
        train(config_from_dict({**cfg, "network": {"name": "pixel_toy:WrongShape"}}), tmp_path / "o2", quiet=True)
    assert not (tmp_path / "o2").exists()
