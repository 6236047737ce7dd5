"""The scripted controller (knows the face pose) reaches and holds the shot from the paper's start
poses; the stay baseline keeps its start error."""

import numpy as np

from pixelpilot.worlds.active_shooting.baselines import ScriptedController, run_episode, stay_policy
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv


def _backward(truth):
    return 1


def test_scripted_controller_succeeds_on_most_train_episodes():
    env = ActiveShootingEnv(size=32, max_steps=60)
    ctrl = ScriptedController(env.settings)
    scripted = [run_episode(env, ctrl, seed=100 + k) for k in range(12)]
    stay = [run_episode(env, stay_policy, seed=100 + k) for k in range(12)]
    away = [run_episode(env, _backward, seed=100 + k) for k in range(12)]
    env.close()
    assert sum(r["is_success"] for r in scripted) >= 11
    assert not any(r["collision"] for r in scripted)
    assert np.mean([r["distance_error"] for r in scripted]) < 0.1
    # stay never moves: its final error is the start error, ~0.6 m (paper Table 2: 0.60)
    assert 0.3 < np.mean([r["distance_error"] for r in stay]) < 0.9
    assert not any(r["is_success"] for r in stay)
    # walking toward the shot earns more than staying, which earns more than walking away
    runs = {"scripted": scripted, "stay": stay, "away": away}
    ret = {k: np.mean([r["return"] for r in v]) for k, v in runs.items()}
    assert ret["scripted"] > 2000 > ret["stay"] > 0 > ret["away"], ret
    assert all(r["terminated"] for r in away)


def test_ground_truth_policy_drives_native_and_sync_batches_alike():
    import gymnasium as gym

    import pixelpilot.worlds  # noqa: F401
    from pixelpilot.worlds.active_shooting.baselines import GroundTruthPolicy

    kwargs = {"size": 16, "max_steps": 25}
    native = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          **kwargs)
    sync = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="sync", **kwargs)
    single = ActiveShootingEnv(**kwargs)
    ctrl = ScriptedController(single.settings)
    pn, ps = GroundTruthPolicy(native, ctrl), GroundTruthPolicy(sync, ctrl)
    on, _ = native.reset(seed=4)
    os_, _ = sync.reset(seed=4)
    single.reset(seed=4)
    assert GroundTruthPolicy(single, ctrl)(None) == ctrl(single.ground_truth())
    success = np.zeros(2, dtype=bool)
    for _ in range(25):
        an, as_ = pn(on), ps(os_)
        np.testing.assert_array_equal(an, as_)
        on, _, _, _, info_n = native.step(an)
        os_, _, _, _, info_s = sync.step(as_)
        np.testing.assert_array_equal(on, os_)
        np.testing.assert_array_equal(info_n["is_success"], info_s["is_success"])
        success |= info_n["is_success"]
    assert success.all()  # both episodes end (truncated at 25 steps) holding the shot
    for e in (native, sync, single):
        e.close()
