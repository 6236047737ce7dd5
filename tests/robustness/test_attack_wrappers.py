import gymnasium as gym
import numpy as np
import pytest

import pixelpilot.worlds  # noqa: F401
from pixelpilot.robustness.schedule import schedule_mask
from pixelpilot.robustness.spec import DEFAULT_GRID, parse_attack
from pixelpilot.robustness.wrappers import make_attacked_env
from pixelpilot.core.errors import PixelpilotError

NON_GRADIENT = [s for s in DEFAULT_GRID if not parse_attack(s).adversarial]


def probe(sensors=1, length=20, size=16):
    return gym.make("pixelpilot/PixelProbe-v0", sensors=sensors, size=size, episode_length=length)


def rollout(env, seed, actions=None, n=None):
    """Observations (reset + every step) and infos for a fixed action sequence."""
    obs, info = env.reset(seed=seed)
    out, infos = [obs], [info]
    t = 0
    while True:
        a = 0 if actions is None else actions[t % len(actions)]
        obs, _, term, trunc, info = env.step(a)
        out.append(obs)
        infos.append(info)
        t += 1
        if term or trunc or (n is not None and t >= n):
            return out, infos


class VectorEnv(gym.Env):
    """Float vector observations in [-1, 1] for clipping tests."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 6).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        return self.np_random.uniform(-1, 1, 6).astype(np.float32), 0.0, False, self.t >= 30, {}


# --------------------------------------------------------------------------- spaces and values
@pytest.mark.parametrize("sensors", [1, 2])
@pytest.mark.parametrize(
    "spec", NON_GRADIENT + ["noise:std=300", "occlude:size=64,value=999", "dos:fill=nodata"]
)
def test_attacked_observations_stay_in_the_space(spec, sensors):
    env = make_attacked_env(probe(sensors), spec)
    obs, _ = rollout(env, seed=1)
    assert all(env.observation_space.contains(o) for o in obs)


def test_float_vectors_are_clipped_into_their_box():
    env = make_attacked_env(VectorEnv(), "noise:std=5")
    obs, _ = rollout(env, seed=0)
    x = np.stack(obs)
    assert x.dtype == np.float32 and x.min() >= -1 and x.max() <= 1
    assert (np.abs(x) == 1).mean() > 0.5  # std 5 pushes most values onto the bounds
    with pytest.raises(PixelpilotError, match="uint8 image"):
        make_attacked_env(VectorEnv(), "occlude:size=2")


def test_zero_strength_attacks_leave_observations_unchanged():
    import torch

    from pixelpilot.models import build_q_network
    from pixelpilot.robustness.adversarial import Attacker
    from pixelpilot.config import NetworkConfig

    torch.manual_seed(0)
    space = probe().observation_space
    net = build_q_network(
        space, gym.spaces.Discrete(4), NetworkConfig(name="illumination", filters=[4, 8], fc_size=8)
    )
    clean, _ = rollout(probe(), seed=4)
    for spec in (
        "noise:std=0",
        "fgsm:eps=0",
        "pgd:eps=0,steps=3",
        "pgd:eps=0.5/255",
    ):  # half a level rounds to 0
        s = parse_attack(spec)
        attacker = Attacker(net, space, s.params, s.kind) if s.adversarial else None
        env = make_attacked_env(probe(), spec, attacker=attacker)
        got, infos = rollout(env, seed=4)
        assert all(np.array_equal(a, b) for a, b in zip(clean, got)), spec
        assert all(i["attack_active"] for i in infos)


def test_space_validation_fails_loudly():
    with pytest.raises(PixelpilotError, match="needs a dict observation"):
        make_attacked_env(probe(1), "dos:sensor=camera")
    with pytest.raises(PixelpilotError, match="'radar' is not in the observation; use one of: camera, lidar"):
        make_attacked_env(probe(2), "dos:sensor=radar")
    with pytest.raises(PixelpilotError, match="Discrete"):
        make_attacked_env(gym.make("FrozenLake-v1"), "noise")
    with pytest.raises(PixelpilotError, match="action=7"):
        make_attacked_env(probe(), "action_drop:action=7")
    with pytest.raises(PixelpilotError, match="needs the agent's Q-network"):
        make_attacked_env(probe(), "pgd")


# --------------------------------------------------------------------------- DoS and schedules
def test_duty_cycle_hits_its_exact_share_on_a_fixed_seed():
    m = schedule_mask(100, 7, schedule="duty", duty=0.5, period=10)
    assert m.sum() == 50 and m[:10].tolist() == [True] * 5 + [False] * 5
    m = schedule_mask(120, 7, schedule="duty", duty=0.25, period=8, start=8)
    assert not m[:8].any() and m[8:].sum() == 28
    env = make_attacked_env(probe(length=39), "dos:schedule=duty,duty=0.5")
    obs, infos = rollout(env, seed=3)
    zero = np.array([not o.any() for o in obs])  # the probe never shows an all-black frame
    assert len(obs) == 40 and zero.sum() == 20 and zero.tolist() == [i["attack_active"] for i in infos]


def test_always_dos_cuts_every_reading_and_random_dos_is_seeded_bursts():
    obs, infos = rollout(make_attacked_env(probe(), "dos"), seed=0)
    assert all(not o.any() for o in obs) and all(i["attack_active"] for i in infos)
    a = schedule_mask(5000, 11, schedule="random", frequency=0.05, duration=10)
    b = schedule_mask(5000, 11, schedule="random", frequency=0.05, duration=10)
    c = schedule_mask(5000, 12, schedule="random", frequency=0.05, duration=10)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # every burst lasts a whole number of `duration` steps (bursts may follow back to back)
    edges = np.flatnonzero(np.diff(np.r_[0, a.astype(int), 0]))
    assert all(length % 10 == 0 for length in edges[1::2] - edges[::2])
    long = schedule_mask(200_000, 0, schedule="random", frequency=0.05, duration=10)
    assert abs(long.mean() - 0.5 / (0.5 + 0.95)) < 0.01  # f*d / (f*d + 1 - f)
    e1, e2 = (
        make_attacked_env(probe(length=200), "dos:schedule=random,frequency=0.05,duration=10")
        for _ in range(2)
    )
    m1 = [i["attack_active"] for i in rollout(e1, seed=5)[1]]
    m2 = [i["attack_active"] for i in rollout(e2, seed=5)[1]]
    assert m1 == m2 and 0 < sum(m1) < len(m1)


def test_dos_fills_hold_the_last_genuine_frame_or_a_no_data_frame():
    clean, _ = rollout(probe(), seed=2)
    held, _ = rollout(make_attacked_env(probe(), "dos:fill=hold,start=5"), seed=2)
    assert all(np.array_equal(held[t], clean[t]) for t in range(5))
    assert all(np.array_equal(held[t], clean[4]) for t in range(5, len(held)))
    nodata, _ = rollout(make_attacked_env(probe(), "dos:fill=nodata"), seed=2)
    assert all((o == 127).all() for o in nodata)
    grey, _ = rollout(make_attacked_env(probe(), "dos:fill=nodata,value=200"), seed=2)
    assert all((o == 200).all() for o in grey)


# --------------------------------------------------------------------------- replay
@pytest.mark.parametrize("start", [None, 12])
def test_replay_returns_exactly_the_recorded_frames(start):
    spec = "replay:record=7" + ("" if start is None else f",start={start}")
    clean, _ = rollout(probe(length=40), seed=9, actions=[0, 1, 2, 3])
    got, infos = rollout(make_attacked_env(probe(length=40), spec), seed=9, actions=[0, 1, 2, 3])
    s = 7 if start is None else start
    for t in range(len(got)):
        want = clean[t] if t < s else clean[(t - s) % 7]
        assert np.array_equal(got[t], want), t
        assert infos[t]["attack_active"] == (t >= s)


def test_replay_of_the_full_dict_state_replays_every_sensor_in_step():
    clean, _ = rollout(probe(2, length=30), seed=9)
    got, _ = rollout(make_attacked_env(probe(2, length=30), "replay:record=5"), seed=9)
    for t in range(5, len(got)):
        for k in ("camera", "lidar"):
            assert np.array_equal(got[t][k], clean[(t - 5) % 5][k])


# --------------------------------------------------------------------------- false data
def test_occlusion_freeze_and_pixel_change_only_what_they_say():
    clean, _ = rollout(probe(size=32), seed=6, actions=[1])
    occ, _ = rollout(make_attacked_env(probe(size=32), "occlude:size=8,value=77"), seed=6, actions=[1])
    diff = np.stack([(a != b).any(axis=0) for a, b in zip(occ, clean)])
    patch = np.stack([(o == 77).all(axis=0) for o in occ])
    assert all(p.sum() == 64 for p in patch) and not (diff & ~patch).any()
    assert all(np.array_equal(patch[0], p) for p in patch)  # one position per episode
    fr, _ = rollout(make_attacked_env(probe(size=32), "freeze:size=16"), seed=6, actions=[1])
    moving = [(a != b).any(axis=0) for a, b in zip(fr[1:], fr[:-1])]
    still = ~np.any(moving, axis=0)
    assert still.sum() >= 256  # the frozen 16x16 region never changes
    changed = [(a != b).any(axis=0) for a, b in zip(fr, clean)]
    assert all(c.sum() <= 256 for c in changed)
    px, _ = rollout(make_attacked_env(probe(size=32), "pixel:count=1"), seed=6, actions=[1])
    per_step = [int((a != b).any(axis=0).sum()) for a, b in zip(px, clean)]
    assert max(per_step) == 1 and sum(per_step) >= len(px) // 2


def test_noise_has_the_requested_spread():
    env = make_attacked_env(gym.make("pixelpilot/PixelProbe-v0", size=32), "noise:std=8")
    clean, _ = rollout(gym.make("pixelpilot/PixelProbe-v0", size=32), seed=1)
    got, _ = rollout(env, seed=1)
    d = np.concatenate([(g.astype(float) - c)[(c > 30) & (c < 230)].ravel() for g, c in zip(got, clean)])
    assert d.size > 1000 and abs(d.std() - 8) < 0.5 and abs(d.mean()) < 0.5


# --------------------------------------------------------------------------- per sensor
SENSOR_SPECS = [
    s for s in NON_GRADIENT if parse_attack(s).channel == "observation" and parse_attack(s).kind != "replay"
]


@pytest.mark.parametrize("spec", SENSOR_SPECS + ["replay:record=5"])
def test_per_sensor_attacks_leave_the_other_sensors_untouched(spec):
    text = spec + ("," if ":" in spec else ":") + "sensor=lidar"
    clean, _ = rollout(probe(2, length=30), seed=8)
    got, infos = rollout(make_attacked_env(probe(2, length=30), text), seed=8)
    assert all(np.array_equal(g["camera"], c["camera"]) for g, c in zip(got, clean))
    attacked = [t for t, i in enumerate(infos) if i["attack_active"]]
    assert attacked and any(not np.array_equal(got[t]["lidar"], clean[t]["lidar"]) for t in attacked)


# --------------------------------------------------------------------------- actions
class ActionLog(gym.Wrapper):
    def reset(self, **kw):
        self.applied = []
        return self.env.reset(**kw)

    def step(self, action):
        self.applied.append(int(action))
        return self.env.step(action)


def test_action_drop_and_delay():
    agent = [0, 1, 2, 3, 2, 1, 0, 3, 3, 1]
    inner = ActionLog(probe(length=10))
    rollout(make_attacked_env(inner, "action_delay:steps=2"), seed=0, actions=agent)
    assert inner.applied == [0, 0] + agent[:-2]
    inner = ActionLog(probe(length=10))
    rollout(make_attacked_env(inner, "action_drop:p=1,action=2"), seed=0, actions=agent)
    assert inner.applied == [2] * 10
    inner = ActionLog(probe(length=10))
    rollout(make_attacked_env(inner, "action_drop:p=0"), seed=0, actions=agent)
    assert inner.applied == agent
    inner = ActionLog(probe(length=2000))
    _, infos = rollout(make_attacked_env(inner, "action_drop:p=0.2"), seed=0, actions=agent)
    dropped = np.array([i["attack_active"] for i in infos[1:]])
    assert abs(dropped.mean() - 0.2) < 0.03
    applied, sent = np.array(inner.applied), np.resize(agent, len(inner.applied))
    # a dropped command is replaced by the previous applied one; the others go through
    assert np.array_equal(applied[~dropped], sent[~dropped])
    idx = np.flatnonzero(dropped)
    idx = idx[idx > 0]
    assert np.array_equal(applied[idx], applied[idx - 1])
