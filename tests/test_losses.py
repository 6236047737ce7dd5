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
