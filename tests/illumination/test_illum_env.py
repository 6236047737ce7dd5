import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds  # noqa: F401  (registers pixelpilot/Illumination-v0)
from pixelpilot.worlds.illumination.env import IlluminationEnv, IlluminationVectorEnv

from illum_handmade import ZONE_QUALITY, zone_vehicle


def _kw(**over):
    kw = dict(vehicle_data=[zone_vehicle(), zone_vehicle(name="other", zone=range(4, 9))], quality=ZONE_QUALITY,
              step_size=3, episode_length=40)
    kw.update(over)
    return kw


def test_check_env():
    check_env(IlluminationEnv(**_kw(abrupt_interval=5)), skip_render_check=True)


def test_check_env_on_rendered_studio(tiny_studio):
    _, _, manifests = tiny_studio
    env = IlluminationEnv(manifests=[str(m) for m in manifests], step_size=2)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (3, 16, 16)
    # the hash-calibrated zone exists and rewards follow q >= 0
    obs, info = env.reset(seed=0)
    _, r, _, _, info = env.step(1)
    assert r == float(info["q"] >= 0)


def test_actions_move_a_fixed_step_and_clip():
    env = IlluminationEnv(**_kw())
    _, info = env.reset(seed=1)
    s = info["level_index"]
    for a, d in ((2, 3), (2, 3), (0, -3), (1, 0)):
        _, _, _, _, info = env.step(a)
        assert info["level_index"] == min(max(s + d, 0), 19)
        s = info["level_index"]
    for _ in range(10):
        _, _, term, _, info = env.step(0)
    assert info["level_index"] == 0 and info["invalid_action"] and not term


def test_reward_is_in_zone_and_terms_in_info():
    env = IlluminationEnv(**_kw())
    env.reset(seed=0)
    for _ in range(30):
        _, r, _, _, info = env.step(env.action_space.sample())
        zone = range(10, 15) if info["vehicle"] == 0 else range(4, 9)
        assert r == (1.0 if info["level_index"] in zone else 0.0)
        assert info["luminance"] in (0.0, 0.5)
        assert info["q"] == pytest.approx(info["luminance"] - 0.49)


def test_terminate_on_invalid_transition():
    env = IlluminationEnv(**_kw(terminate_on_invalid=True))
    env.reset(seed=0)
    term = False
    for i in range(10):
        _, _, term, trunc, info = env.step(0)
        if term:
            break
    assert term and info["invalid_action"] and info["level_index"] == 0


def test_truncation_after_episode_length():
    env = IlluminationEnv(**_kw(episode_length=7))
    env.reset(seed=0)
    flags = [env.step(1)[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


def test_abrupt_change_schedule():
    env = IlluminationEnv(**_kw(abrupt_interval=6, abrupt_band=0.1, episode_length=60))
    env.reset(seed=4)
    seen_high = seen_low = False
    for t in range(1, 61):
        _, _, _, _, info = env.step(1)  # no action: only abrupt changes move the setting
        assert info["abrupt_change"] == (t % 6 == 0)
        if info["abrupt_change"]:
            assert info["level_index"] in (0, 1, 18, 19)  # 10 % band of 20 settings at each end
            seen_low |= info["level_index"] <= 1
            seen_high |= info["level_index"] >= 18
    assert seen_high and seen_low


def _run_pair(vec, sync, steps, seed, rng):
    o1, _ = vec.reset(seed=seed)
    o2, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(steps):
        a = rng.integers(0, 3, size=vec.num_envs)
        r1 = vec.step(a)
        r2 = sync.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(x, y)
        for key in ("level_index", "q", "lamp1", "combined_level", "in_zone"):
            np.testing.assert_array_equal(r1[4][key], r2[4][key], err_msg=key)


@pytest.mark.parametrize("terminate", [False, True])
def test_vector_env_frames_equal_sync_vector_env(terminate):
    kw = _kw(episode_length=9, abrupt_interval=4, terminate_on_invalid=terminate)
    vec = IlluminationVectorEnv(num_envs=5, **kw)
    sync = gym.vector.SyncVectorEnv([lambda: IlluminationEnv(**kw) for _ in range(5)])
    _run_pair(vec, sync, 60, seed=11, rng=np.random.default_rng(0))
    # reset again without a seed continues the generators identically
    _run_pair(vec, sync, 0, seed=None, rng=np.random.default_rng(1))


def test_make_vec_uses_native_batch():
    kw = _kw()
    envs = gym.make_vec("pixelpilot/Illumination-v0", num_envs=3, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(envs, IlluminationVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 3, 8, 8) and obs.dtype == np.uint8
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    env = gym.make("pixelpilot/Illumination-v0", **kw)
    assert env.action_space.n == 3


def test_bad_settings_raise_user_errors():
    from pixelpilot.core.errors import PixelpilotError
    with pytest.raises(PixelpilotError, match="step_size"):
        IlluminationEnv(**_kw(step_size=0))
    with pytest.raises(PixelpilotError, match="quality settings"):
        IlluminationEnv(**_kw(quality={"w3": 1.0}))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"step_size": 400}, "Illumination-v0 argument step_size=400 is invalid; pass an integer from 1 to "),
    ({"episode_length": 0}, "Illumination-v0 argument episode_length=0 is invalid; pass an integer >= 1"),
    ({"split": "val"}, "Illumination-v0 argument split='val' is invalid; pass 'all', 'train' or 'test'"),
    ({"abrupt_band": 0.7}, "Illumination-v0 argument abrupt_band=0.7 is invalid; pass a share"),
    ({"action_cost": 1.0}, "Illumination-v0 argument action_cost=1.0 is invalid; pass a number in [0, 1)"),
    ({"step_sise": 3}, "Illumination-v0 has no argument 'step_sise'; did you mean 'step_size'?"),
])
def test_bad_kwargs_are_one_line_naming_the_argument(kwargs, message):
    from pixelpilot.core.errors import PixelpilotError
    for build in (IlluminationEnv, lambda **kw: IlluminationVectorEnv(num_envs=2, **kw)):
        with pytest.raises(PixelpilotError) as err:
            build(**_kw(**kwargs))
        assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_reward_margin_and_action_cost_change_the_reward_not_the_zone():
    env = IlluminationEnv(**_kw(reward_margin=0.05, action_cost=0.1, episode_length=100))
    env.reset(seed=0)
    env.action_space.seed(0)
    seen_zone = False
    for _ in range(60):
        a = env.action_space.sample()
        _, r, _, _, info = env.step(a)
        # hand-made zone images have q = 0.01: in the zone, but below the 0.05 training margin
        assert info["reward_quality"] == 0.0
        assert r == pytest.approx(-0.1 if a != 1 else 0.0)
        assert info["in_zone"] == (info["q"] >= 0)
        seen_zone |= info["in_zone"]
    assert seen_zone
