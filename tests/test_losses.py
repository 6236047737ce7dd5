import pytest
import torch

from pixelpilot.agents.losses import n_step_return, td_loss, td_targets
from pixelpilot.agents.schedules import linear_schedule


def test_double_dqn_target_uses_online_argmax_and_target_values():
    rewards = torch.tensor([1.0, 1.0])
    discounts = torch.tensor([0.5, 0.5])
    next_q_online = torch.tensor([[1.0, 3.0], [2.0, 0.0]])   # argmax: 1, 0
    next_q_target = torch.tensor([[10.0, 20.0], [30.0, 40.0]])
    double = td_targets(rewards, discounts, next_q_target, next_q_online)
    vanilla = td_targets(rewards, discounts, next_q_target)
    # by hand: double 1 + 0.5*20 = 11, 1 + 0.5*30 = 16; vanilla takes the target max: 11, 1 + 0.5*40 = 21
    assert double.tolist() == [11.0, 16.0]
    assert vanilla.tolist() == [11.0, 21.0]


def test_terminal_targets_do_not_bootstrap():
    y = td_targets(torch.tensor([2.0]), torch.tensor([0.0]), torch.tensor([[100.0, 200.0]]),
                   torch.tensor([[0.0, 1.0]]))
    assert y.tolist() == [2.0]


def test_huber_and_mse_losses_and_weights():
    q = torch.tensor([0.0, 0.0], requires_grad=True)
    y = torch.tensor([0.5, 3.0])
    loss, td = td_loss(q, y, kind="huber", delta=1.0)
    # huber: 0.5*0.5^2 = 0.125 ; |3| > 1: 1*(3 - 0.5) = 2.5 -> mean 1.3125
    assert loss.item() == pytest.approx(1.3125)
    assert td.tolist() == [0.5, 3.0]
    loss, _ = td_loss(q, y, kind="mse")
    assert loss.item() == pytest.approx((0.25 + 9.0) / 2)
    loss, _ = td_loss(q, y, weights=torch.tensor([1.0, 0.0]), kind="mse")
    assert loss.item() == pytest.approx(0.25 / 2)
    loss, _ = td_loss(q, y, kind="huber", delta=4.0)
    assert loss.item() == pytest.approx((0.125 + 4.5) / 2)


def test_n_step_return_and_linear_schedule():
    assert n_step_return([1.0, 2.0, 3.0], 0.5) == pytest.approx(1 + 1.0 + 0.75)
    assert linear_schedule(1.0, 0.1, 100, 0) == 1.0
    assert linear_schedule(1.0, 0.1, 100, 50) == pytest.approx(0.55)
    assert linear_schedule(1.0, 0.1, 100, 1000) == pytest.approx(0.1)


def test_margin_loss_by_hand():
    from pixelpilot.agents.losses import margin_loss

    q = torch.tensor([[1.0, 2.0, 0.5], [0.0, 3.0, 1.0], [4.0, 0.0, 0.0]])
    a = torch.tensor([0, 1, 0])
    demo = torch.tensor([True, True, False])
    # row 0: max(1 + 0, 2 + 0.8, 0.5 + 0.8) - 1 = 1.8; row 1: max(0.8, 3, 1.8) - 3 = 0; row 2 is no demonstration
    assert float(margin_loss(q, a, demo, 0.8)) == pytest.approx((1.8 + 0.0 + 0.0) / 3)
    assert float(margin_loss(q, a, torch.zeros(3, dtype=torch.bool), 0.8)) == 0.0


def test_the_margin_loss_makes_the_guides_actions_greedy():
    import gymnasium as gym
    import numpy as np

    from pixelpilot.agents.dqn import DQNLearner
    from pixelpilot.config import AgentConfig, NetworkConfig
    from pixelpilot.replay.buffer import Batch

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    space = gym.spaces.Box(-1, 1, (6,), np.float32)
    obs = rng.uniform(-1, 1, (64, 6)).astype(np.float32)
    acts = rng.integers(0, 4, 64)
    z = np.zeros(64, np.float32)
    batch = Batch(obs, acts, z, z, obs, np.ones(64, np.float32), np.arange(64), np.ones(64, bool))
    matches = {}
    for weight in (0.0, 1.0):
        learner = DQNLearner(space, gym.spaces.Discrete(4), AgentConfig(demo_loss_weight=weight, learning_rate=3e-3),
                             NetworkConfig(name="mlp", hidden_sizes=[64]), "cpu")
        for _ in range(300):
            learner.update(batch)
        with torch.no_grad():
            greedy = learner.q(torch.from_numpy(obs)).argmax(1).numpy()
        matches[weight] = float(np.mean(greedy == acts))
    assert matches[1.0] >= 0.95 and matches[0.0] < 0.6                 # rewards are all 0: only J_E picks actions
