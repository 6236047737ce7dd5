import gymnasium as gym
import numpy as np
import pytest
import torch

from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.models import DuelingHead, build_q_network
from pixelpilot.config import AgentConfig, NetworkConfig
from pixelpilot.core.errors import ConfigError
from pixelpilot.replay import ReplayBuffer, ReplaySettings


def img(c, h, w):
    return gym.spaces.Box(0, 255, (c, h, w), np.uint8)


def conv_shapes(net, x):
    shapes = []
    h = net.encoder.towers["obs"][0](x)
    for layer in net.encoder.towers["obs"][1]:
        h = layer(h)
        if isinstance(layer, torch.nn.Conv2d):
            shapes.append(tuple(h.shape[1:]))
    return shapes


def test_nature_network_matches_mnih_2015_and_paper_002_table_1():
    net = build_q_network(img(4, 84, 84), gym.spaces.Discrete(6), NetworkConfig(name="nature"))
    assert conv_shapes(net, torch.zeros(1, 4, 84, 84, dtype=torch.uint8)) == [(32, 20, 20), (64, 9, 9), (64, 7, 7)]
    cfg = NetworkConfig(name="nature", conv_padding=[0, 1, 0])
    net = build_q_network(img(3, 200, 200), gym.spaces.Discrete(9), cfg)
    x = torch.zeros(1, 3, 200, 200, dtype=torch.uint8)
    assert conv_shapes(net, x) == [(32, 49, 49), (64, 24, 24), (64, 22, 22)]
    assert net.encoder.fc[0].out_features == 512
    assert net(x).shape == (1, 9)


def test_strided_network_matches_paper_000_table_2():
    net = build_q_network(img(3, 224, 224), gym.spaces.Discrete(3), NetworkConfig(name="strided"))
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [16, 32, 64, 128]
    assert net.encoder.fc[0].out_features == 128
    assert net(torch.zeros(2, 3, 224, 224, dtype=torch.uint8)).shape == (2, 3)


def test_conv_pool_network_is_two_conv_relu_pool_dropout_modules():
    net = build_q_network(img(3, 84, 84), gym.spaces.Discrete(4), NetworkConfig(name="conv_pool"))
    kinds = [type(m).__name__ for m in net.encoder.towers["obs"][1] if not isinstance(m, torch.nn.Flatten)]
    assert kinds == ["Conv2d", "ReLU", "MaxPool2d", "Dropout"] * 2
    assert net(torch.zeros(1, 3, 84, 84, dtype=torch.uint8)).shape == (1, 4)


@pytest.mark.parametrize(("paper", "structural"), [("illumination", "strided"), ("navigation", "conv_pool")])
def test_paper_tower_names_are_aliases_of_the_structural_ones(paper, structural):
    nets = []
    for name in (paper, structural):
        torch.manual_seed(3)
        nets.append(build_q_network(img(3, 64, 64), gym.spaces.Discrete(4), NetworkConfig(name=name)))
    assert repr(nets[0]) == repr(nets[1])
    a, b = nets[0].state_dict(), nets[1].state_dict()
    assert list(a) == list(b) and len(a) > 4
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


def test_two_branch_network_has_one_tower_per_sensor():
    space = gym.spaces.Dict({"lidar": img(3, 150, 150), "camera": img(9, 150, 150)})
    net = build_q_network(space, gym.spaces.Discrete(6), NetworkConfig(name="two_branch"))
    assert set(net.encoder.towers) == {"lidar", "camera"}
    for tower in net.encoder.towers.values():
        convs = [m for m in tower.modules() if isinstance(m, torch.nn.Conv2d)]
        assert [c.out_channels for c in convs] == [64, 64, 64]
        assert [c.kernel_size[0] for c in convs] == [8, 4, 3]
    obs = {"lidar": torch.zeros(2, 3, 150, 150, dtype=torch.uint8),
           "camera": torch.zeros(2, 9, 150, 150, dtype=torch.uint8)}
    assert net(obs).shape == (2, 6)


def test_uint8_images_are_scaled_inside_the_network():
    net = build_q_network(img(3, 32, 32), gym.spaces.Discrete(2), NetworkConfig(name="strided"))
    x = torch.randint(0, 256, (4, 3, 32, 32), dtype=torch.uint8)
    torch.testing.assert_close(net(x), net(x.float() / 255.0))


def test_mlp_rejects_images_and_unknown_names_are_rejected():
    with pytest.raises(ConfigError, match="mlp"):
        build_q_network(img(3, 8, 8), gym.spaces.Discrete(2), NetworkConfig(name="mlp"))
    with pytest.raises(ConfigError, match="unknown network 'resnet'"):
        build_q_network(img(3, 8, 8), gym.spaces.Discrete(2), NetworkConfig(name="resnet"))


def test_dueling_head_is_identifiable():
    torch.manual_seed(0)
    head = DuelingHead(16, 5)
    x = torch.randn(8, 16)
    q = head(x)
    v = head.value(x).squeeze(1)
    # mean-subtracted advantages: the mean over actions of Q is exactly V
    torch.testing.assert_close(q.mean(dim=1), v)
    # shifting every advantage by a constant leaves Q unchanged (V and A can't trade a constant)
    with torch.no_grad():
        head.advantage.bias += 3.0
    torch.testing.assert_close(head(x), q)


def _learner(**agent):
    space = gym.spaces.Box(-1, 1, (4,), np.float32)
    return DQNLearner(space, gym.spaces.Discrete(2), AgentConfig(**agent),
                      NetworkConfig(name="mlp", hidden_sizes=[32]), "cpu"), space


def _filled_replay(space, n=64):
    buf = ReplayBuffer(space, ReplaySettings(256), verbose=False)
    rng = np.random.default_rng(0)
    for _ in range(n):
        o = rng.standard_normal((1, 4)).astype(np.float32)
        buf.add(o, rng.integers(0, 2, 1), rng.standard_normal(1), o + 0.1, np.array([False]), np.array([False]))
    return buf


def test_update_changes_online_net_but_not_target_until_synced():
    torch.manual_seed(0)
    learner, space = _learner(double=True, learning_rate=1e-2)
    buf = _filled_replay(space)
    before_t = {k: v.clone() for k, v in learner.q_target.state_dict().items()}
    before_q = {k: v.clone() for k, v in learner.q.state_dict().items()}
    for _ in range(3):
        learner.update(buf.sample(32))
    for k, v in learner.q_target.state_dict().items():
        torch.testing.assert_close(v, before_t[k])
    assert any(not torch.equal(v, before_q[k]) for k, v in learner.q.state_dict().items())
    learner.update_target()
    for k, v in learner.q_target.state_dict().items():
        torch.testing.assert_close(v, learner.q.state_dict()[k])


def test_soft_target_update_is_polyak_average():
    torch.manual_seed(0)
    learner, space = _learner(tau=0.25)
    buf = _filled_replay(space)
    learner.update(buf.sample(32))
    old_t = {k: v.clone() for k, v in learner.q_target.state_dict().items()}
    learner.update_target()
    for k, v in learner.q_target.state_dict().items():
        torch.testing.assert_close(v, 0.75 * old_t[k] + 0.25 * learner.q.state_dict()[k])


def test_act_is_epsilon_greedy_over_the_batch():
    learner, _ = _learner()
    obs = np.random.default_rng(1).standard_normal((500, 4)).astype(np.float32)
    greedy = learner.greedy(obs)
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(learner.act(obs, 0.0, rng), greedy)
    a = learner.act(obs, 0.5, rng)
    agree = (a == greedy).mean()
    assert 0.65 < agree < 0.85  # 0.5 greedy + 0.5 * 1/2 random agreement = 0.75
    # the network sees only the envs that do not explore; those get exactly the greedy action
    draw = np.random.default_rng(7)
    explore = draw.random(500) < 0.5
    random_actions = draw.integers(0, learner.n_actions, size=500)
    a = learner.act(obs, 0.5, np.random.default_rng(7))
    np.testing.assert_array_equal(a[~explore], greedy[~explore])
    np.testing.assert_array_equal(a[explore], random_actions[explore])


def test_channels_last_feeds_the_convs_nhwc_with_the_same_q_values_and_is_off_by_default():
    space = gym.spaces.Box(0, 255, (4, 1, 36, 36), np.uint8)   # a replay's stack: [B, K, C, H, W]
    seen = {}

    def build(**kw):
        torch.manual_seed(0)
        net = build_q_network(space, gym.spaces.Discrete(3), NetworkConfig(name="nature", layer_norm=True, **kw))
        conv = next(m for m in net.modules() if isinstance(m, torch.nn.Conv2d))
        conv.register_forward_pre_hook(lambda m, a: seen.__setitem__(
            len(seen), a[0].is_contiguous(memory_format=torch.channels_last)))
        return net

    assert NetworkConfig(name="nature").channels_last is False
    nchw, nhwc = build(), build(channels_last=True)
    x = torch.randint(0, 256, (8, 4, 1, 36, 36), dtype=torch.uint8)
    q0, q1 = nchw(x), nhwc(x)
    assert list(seen.values()) == [False, True]
    torch.testing.assert_close(q1, q0, rtol=1e-5, atol=1e-5)   # the same function, summed in another order
    q0.pow(2).mean().backward()
    q1.pow(2).mean().backward()
    for a, b in zip(nchw.parameters(), nhwc.parameters()):
        assert a.grad.is_contiguous() and b.grad.is_contiguous()   # the weights keep torch's layout
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-4, atol=1e-6)
    # a sensor named by a bare tower name takes the network's setting
    cfg = NetworkConfig(name="nature", channels_last=True, encoders={"camera": "nature"})
    assert cfg.encoder_for("camera").channels_last is True


def test_only_the_atari_configs_lay_images_out_channels_last():
    from pathlib import Path

    from pixelpilot.config import load_config

    configs = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))
    assert len(configs) > 10
    on = {p.stem for p in configs if load_config(p, []).network.channels_last}
    assert on == {"atari-dqn", "atari-pqn"}   # every other config's numbers stay NCHW's, to the bit
