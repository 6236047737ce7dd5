"""Every registered pixelpilot env passes gymnasium's check_env, and its native batch (if any)
produces the same frames as gymnasium's SyncVectorEnv of the single env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds as pe


def _illumination_kwargs(tmp_path_factory):
    from pixelpilot.worlds.illumination.studio import StudioConfig, render_dataset
    cache = tmp_path_factory.mktemp("illum")
    manifests, _ = render_dataset(["white_sedan"], StudioConfig(width=16, height=16, levels=(0, 120, 254)),
                                  cache, quiet=True)
    return {"manifests": [str(m) for m in manifests], "step_size": 1, "episode_length": 30}


# env id -> function(tmp_path_factory) -> kwargs that make a small instance. A new env must be added
# here (test_every_env_is_covered fails otherwise).
KWARGS = {
    "pixelpilot/PixelProbe-v0": lambda f: {},
    "pixelpilot/Illumination-v0": _illumination_kwargs,
    "pixelpilot/Navigation-v0": lambda f: {"size": 36, "max_steps": 15},
    "pixelpilot/ActiveShooting-v0": lambda f: {"size": 32, "max_steps": 20},
    "pixelpilot/Driving-v0": lambda f: {"size": 32, "max_frames": 60},
    "pixelpilot/Robot-v0": lambda f: {"cameras": 2, "camera_width": 64, "camera_height": 32, "obs_width": 32,
                                      "obs_height": 16, "max_frames": 60},
}


def test_every_env_is_covered():
    assert set(KWARGS) == set(pe.ENVS)


@pytest.mark.parametrize("env_id", sorted(pe.ENVS))
def test_check_env(env_id, tmp_path_factory):
    env = gym.make(env_id, **KWARGS[env_id](tmp_path_factory))
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(k for k, (_, vec) in pe.ENVS.items() if vec))
def test_native_batch_matches_sync_vector_env(env_id, tmp_path_factory):
    kwargs = KWARGS[env_id](tmp_path_factory)
    native = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync", **kwargs)
    a, _ = native.reset(seed=11)
    b, _ = sync.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    for t in range(80):
        actions = rng.integers(0, native.single_action_space.n, size=3)
        x, y = native.step(actions), sync.step(actions)
        for i in range(4):
            np.testing.assert_array_equal(x[i], y[i], err_msg=f"step {t}, output {i}")
    native.close()
    sync.close()


@pytest.mark.parametrize("old", sorted(pe.ALIASES))
def test_old_id_warns_and_makes_the_same_env(old, tmp_path_factory):
    new = pe.ALIASES[old]
    kwargs = KWARGS[new](tmp_path_factory)
    with pytest.warns(FutureWarning, match=f"env id {old} is now {new}; use {new}"):
        before = gym.make(old, **kwargs)
    after = gym.make(new, **kwargs)
    assert type(before.unwrapped) is type(after.unwrapped)
    a, _ = before.reset(seed=5)
    b, _ = after.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    for t, action in enumerate([0, 1, 2, 3, 4, 0, 0, 3]):
        x, y = before.step(action), after.step(action)
        np.testing.assert_array_equal(x[0], y[0], err_msg=f"step {t}")
        assert x[1:4] == y[1:4], f"step {t}"
    assert a.any(), "a blank frame would match anything"
    before.close()
    after.close()
