import gymnasium as gym
import numpy as np
import pytest

import pixelpilot.worlds  # noqa: F401
from pixelpilot.robustness.vector import make_attacked_vector_env
from pixelpilot.robustness.wrappers import make_attacked_env

KW = {"size": 16, "n_actions": 4, "episode_length": 5}
SPECS = [
    "dos:schedule=duty,duty=0.5,period=4",
    "noise:std=20",
    "replay:record=2",
    "freeze:size=8",
    "dos:schedule=random,frequency=0.3,duration=2",
    "action_delay:steps=1",
    "action_drop:p=0.5",
]


def single_rollouts(spec, seed, n, actions):
    """What each sub-env sees with the single-env wrapper: seeded reset, then unseeded resets."""
    out = []
    for i in range(n):
        env = make_attacked_env(gym.make("pixelpilot/PixelProbe-v0", **KW), spec)
        obs, info = env.reset(seed=seed + i)
        frames, rewards, active, done = [obs], [], [info["attack_active"]], False
        for a in actions:
            if done:
                obs, info = env.reset()
                r = 0.0
                done = False
            else:
                obs, r, term, trunc, info = env.step(int(a[i]))
                done = term or trunc
            frames.append(obs)
            rewards.append(r)
            active.append(info["attack_active"])
        out.append((frames, rewards, active))
    return out


@pytest.mark.parametrize("spec", SPECS)
def test_native_vector_attack_equals_the_single_env_attack_per_sub_env(spec):
    n, seed = 3, 40
    actions = np.random.default_rng(0).integers(0, 4, (17, n))
    envs = make_attacked_vector_env(
        gym.make_vec("pixelpilot/PixelProbe-v0", num_envs=n, vectorization_mode="vector_entry_point", **KW),
        spec,
    )
    obs, info = envs.reset(seed=seed)
    frames, rewards, active = [obs], [], [info["attack_active"]]
    for a in actions:
        obs, r, _, _, info = envs.step(a)
        frames.append(obs)
        rewards.append(r)
        active.append(info["attack_active"])
    for i, (f, r, on) in enumerate(single_rollouts(spec, seed, n, actions)):
        assert all(np.array_equal(frames[t][i], f[t]) for t in range(len(f))), (spec, i)
        assert [x[i] for x in rewards] == r and [bool(x[i]) for x in active] == on


def test_same_step_autoreset_attacks_the_true_final_reading_with_the_old_episode():
    n, seed = 2, 5
    envs = gym.make_vec(
        "pixelpilot/PixelProbe-v0",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        **KW,
    )
    envs = make_attacked_vector_env(envs, "replay:record=2")
    obs, _ = envs.reset(seed=seed)
    frames = [obs]
    for t in range(5):
        obs, _, term, trunc, info = envs.step(np.zeros(n, int))
        frames.append(obs)
    assert (term | trunc).all()
    # the episode's readings 0..5: 0, 1 recorded, then 0, 1, 0, 1 replayed; reading 5 is the final one
    for i in range(n):
        assert np.array_equal(info["final_obs"][i], frames[1][i])
        assert np.array_equal(frames[4][i], frames[0][i]) and np.array_equal(frames[3][i], frames[1][i])
    # the new episode starts recording again: its first reading is live, not replayed
    assert not info["attack_active"].any()
