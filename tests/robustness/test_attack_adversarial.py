import gymnasium as gym
import numpy as np
import pytest
import torch

from pixelpilot.models import build_q_network
from pixelpilot.robustness.adversarial import PGD, Attacker, fgsm, perturb, q_margin
from pixelpilot.robustness.spec import parse_attack
from pixelpilot.config import NetworkConfig
from pixelpilot.core.errors import PixelpilotError

IMG = gym.spaces.Box(0, 255, (3, 16, 16), np.uint8)
DICT = gym.spaces.Dict({"camera": IMG, "speed": gym.spaces.Box(-2.0, 2.0, (4,), np.float32)})


def net_for(space, seed=0):
    torch.manual_seed(seed)
    net = build_q_network(
        space, gym.spaces.Discrete(4), NetworkConfig(name="illumination", filters=[8, 16], fc_size=32)
    )
    return net.eval()


def batch_for(space, n=16, seed=0):
    space.seed(seed)
    xs = [space.sample() for _ in range(n)]
    return (
        {k: np.stack([x[k] for x in xs]) for k in xs[0]}
        if isinstance(space, gym.spaces.Dict)
        else np.stack(xs)
    )


def q(net, batch):
    with torch.no_grad():
        t = (
            {k: torch.as_tensor(v) for k, v in batch.items()}
            if isinstance(batch, dict)
            else torch.as_tensor(batch)
        )
        return net(t).numpy()


def test_q_margin_by_hand():
    qv = np.array([[1.0, 3.0, 2.0], [0.5, 0.0, -1.0]])
    assert q_margin(qv, [1, 2]).tolist() == [1.0, -1.5]


@pytest.mark.parametrize("space", [IMG, DICT], ids=["image", "dict"])
@pytest.mark.parametrize("method", ["fgsm", "pgd"])
def test_untargeted_attacks_lower_the_margin_of_the_greedy_action(space, method):
    net, batch = net_for(space), batch_for(space)
    q0 = q(net, batch)
    greedy = q0.argmax(1)
    adv = (
        fgsm(net, batch, space, 4 / 255)
        if method == "fgsm"
        else perturb(net, batch, space, PGD(4 / 255, steps=10), rng=np.random.default_rng(0))
    )
    m0, m1 = q_margin(q0, greedy), q_margin(q(net, adv), greedy)
    assert (m1 < m0).all(), (m0, m1)


@pytest.mark.parametrize("method", ["fgsm", "pgd"])
def test_targeted_attacks_raise_the_margin_of_the_target(method):
    net, batch = net_for(IMG), batch_for(IMG)
    q0 = q(net, batch)
    target = int(np.bincount(q0.argmin(1), minlength=4).argmax())
    adv = (
        fgsm(net, batch, IMG, 8 / 255, target=target)
        if method == "fgsm"
        else perturb(net, batch, IMG, PGD(8 / 255, steps=10, target=target), rng=np.random.default_rng(1))
    )
    assert (q_margin(q(net, adv), target) > q_margin(q0, target)).all()


@pytest.mark.parametrize("eps_levels", [1, 4])
def test_perturbations_stay_within_eps_and_within_the_space(eps_levels):
    net, batch = net_for(DICT), batch_for(DICT)
    batch["camera"][:, :, :2] = 0  # pixels at the bounds must stay inside [0, 255]
    batch["camera"][:, :, -2:] = 255
    for steps in (1, 10):
        adv = perturb(net, batch, DICT, PGD(eps_levels / 255, steps=steps), rng=np.random.default_rng(0))
        cam = adv["camera"].astype(int) - batch["camera"]
        assert adv["camera"].dtype == np.uint8 and np.abs(cam).max() == eps_levels
        speed = adv["speed"] - batch["speed"]
        assert adv["speed"].dtype == np.float32
        assert np.abs(speed).max() <= eps_levels / 255 * 4 + 1e-6  # eps is a fraction of the 4-wide range
        assert adv["speed"].min() >= -2 and adv["speed"].max() <= 2
        assert all(DICT.contains({k: v[i] for k, v in adv.items()}) for i in range(len(cam)))


def test_zero_eps_changes_nothing_and_a_sensor_attack_only_its_sensor():
    net, batch = net_for(DICT), batch_for(DICT)
    for out in (fgsm(net, batch, DICT, 0.0), perturb(net, batch, DICT, PGD(0.0, steps=5))):
        assert all(np.array_equal(out[k], batch[k]) for k in batch)
    out = perturb(net, batch, DICT, PGD(4 / 255, steps=3, sensor="speed"), rng=np.random.default_rng(0))
    assert np.array_equal(out["camera"], batch["camera"]) and not np.array_equal(out["speed"], batch["speed"])
    with pytest.raises(PixelpilotError, match="target=9"):
        perturb(net, batch, DICT, PGD(4 / 255, target=9))


def test_transfer_attacker_uses_the_surrogate_only():
    victim, surrogate = net_for(IMG, seed=0), net_for(IMG, seed=1)
    batch = batch_for(IMG)
    spec = parse_attack("transfer:surrogate=unused,eps=4/255,steps=5")
    attacker = Attacker(surrogate, IMG, spec.params, "transfer", seed=0)
    adv = attacker(batch)
    s_greedy = q(surrogate, batch).argmax(1)
    # the surrogate's own margin drops (white-box on it); the victim is never queried
    assert (q_margin(q(surrogate, adv), s_greedy) < q_margin(q(surrogate, batch), s_greedy)).all()
    assert np.abs(adv.astype(int) - batch).max() == 4
    # computed from the surrogate alone: the same as PGD on the surrogate with the same random start
    same = perturb(surrogate, batch, IMG, PGD(4 / 255, steps=5), rng=np.random.default_rng(0))
    assert np.array_equal(adv, same)
    assert not np.array_equal(
        adv, perturb(victim, batch, IMG, PGD(4 / 255, steps=5), rng=np.random.default_rng(0))
    )


def test_the_wrapper_attacks_a_single_env_like_the_batch_function():
    from types import SimpleNamespace

    import pixelpilot.worlds  # noqa: F401
    from pixelpilot.robustness.wrappers import make_attacked_env

    env = gym.make("pixelpilot/PixelProbe-v0", size=16)
    net = net_for(env.observation_space)
    policy = SimpleNamespace(learner=SimpleNamespace(q=net))
    attacked = make_attacked_env(
        gym.make("pixelpilot/PixelProbe-v0", size=16), "fgsm:eps=8/255", policy=policy
    )
    clean, _ = env.reset(seed=3)
    adv, info = attacked.reset(seed=3)
    assert info["attack_active"] and np.abs(adv.astype(int) - clean).max() == 8
    assert np.array_equal(adv, fgsm(net, clean[None], env.observation_space, 8 / 255)[0])
    greedy = q(net, clean[None]).argmax(1)
    assert q_margin(q(net, adv[None]), greedy)[0] < q_margin(q(net, clean[None]), greedy)[0]
