import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.replay import ReplayBuffer, ReplaySettings, SumTree
from pixelpilot.training.collector import Collector


def vec_space():
    return gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)


def add(buf, obs, a, r, nxt, term=False, trunc=False):
    buf.add(np.array([[obs]], np.float32), np.array([a]), np.array([r]), np.array([[nxt]], np.float32),
            np.array([term]), np.array([trunc]))


def scripted_buffer(n_step, gamma=0.5):
    """Episode 1 (frames 10,11,12 -> final 13) terminates; episode 2 (20,21 -> 22) is truncated;
    episode 3 (30,31 -> 32) is still running. Rewards 1..7 in order."""
    buf = ReplayBuffer(vec_space(), ReplaySettings(100, n_step=n_step, gamma=gamma), verbose=False)
    add(buf, 10, 0, 1.0, 11); add(buf, 11, 1, 2.0, 12); add(buf, 12, 0, 3.0, 13, term=True)
    add(buf, 20, 1, 4.0, 21); add(buf, 21, 0, 5.0, 22, trunc=True)
    add(buf, 30, 1, 6.0, 31); add(buf, 31, 0, 7.0, 32)
    return buf


def transitions(buf):
    b = buf.batch_at(buf.valid_indices())
    return {float(o[0]): (float(r), float(d), float(n[0]), int(a))
            for o, r, d, n, a in zip(b.obs, b.rewards, b.discounts, b.next_obs, b.actions)}


def test_one_step_transitions_keep_true_final_observations():
    t = transitions(scripted_buffer(n_step=1))
    assert len(t) == 7
    assert t[12.0] == (3.0, 0.0, 13.0, 0)   # terminated: no bootstrap, true final frame
    assert t[21.0] == (5.0, 0.5, 22.0, 0)   # truncated: bootstraps from the final frame
    assert t[31.0] == (7.0, 0.5, 32.0, 0)   # mid-episode


def test_n_step_targets_by_hand():
    t = transitions(scripted_buffer(n_step=3, gamma=0.5))
    # episode 1 terminates: 1 + .5*2 + .25*3 = 2.75, no bootstrap; shorter returns near the end
    assert t[10.0] == (2.75, 0.0, 13.0, 0)
    assert t[11.0] == (3.5, 0.0, 13.0, 1)
    assert t[12.0] == (3.0, 0.0, 13.0, 0)
    # episode 2 is truncated after 2 steps: bootstrap from the final frame with gamma^2, gamma^1
    assert t[20.0] == (6.5, 0.25, 22.0, 1)
    assert t[21.0] == (5.0, 0.5, 22.0, 0)
    # episode 3 is mid-episode: the newest frame bounds the return (6 + .5*7, gamma^2 from frame 32)
    assert t[30.0] == (9.5, 0.25, 32.0, 1)
    assert t[31.0] == (7.0, 0.5, 32.0, 0)


def test_ring_overwrite_drops_old_transitions_and_stays_consistent():
    buf = ReplayBuffer(vec_space(), ReplaySettings(5), verbose=False)
    for i in range(50):
        end = i % 7 == 6
        add(buf, float(i), 0, float(i), float(i) + 0.5 if end else float(i + 1), term=end)
    t = transitions(buf)
    assert 0 < len(t) <= 5
    assert min(t) >= 40  # only the newest transitions remain
    for o, (r, d, n, _) in t.items():
        assert r == o
        assert n == (o + 0.5 if int(o) % 7 == 6 else o + 1)


def test_image_replay_stores_about_one_frame_per_transition(counter_env_cls):
    space = gym.spaces.Box(0, 255, (3, 84, 84), np.uint8)
    buf = ReplayBuffer(space, ReplaySettings(1000), verbose=False)
    frame = 3 * 84 * 84
    assert buf.frames[""].shape == (1, buf.L, 3, 84, 84)
    assert buf.L <= 1000 + 2
    assert buf.nbytes / 1000 == pytest.approx(frame, rel=0.01)  # no second copy for next_obs
    assert "replay: 1,000 transitions" in buf.summary


def test_frame_stacks_are_rebuilt_from_single_frames(counter_env_cls):
    # Stacks sampled from replay must equal the stacks the env produced, frame for frame.
    env3 = gym.wrappers.FrameStackObservation(counter_env_cls(lengths=(3, 6, 2, 5)), 4)
    envs3 = gym.vector.SyncVectorEnv([lambda: env3])
    buf3 = ReplayBuffer(envs3.single_observation_space, ReplaySettings(200, frame_stack=4), verbose=False)
    assert buf3.frames[""].shape[2:] == (1, 4, 4)  # one frame per slot, not a stack
    col3 = Collector(envs3, buf3)
    col3.reset(seed=0)
    pairs = []
    for _ in range(80):
        before = col3.obs.copy()
        real = ~col3.prev_done
        col3.step(np.array([0]))
        if real[0]:
            pairs.append(before[0])
    b = buf3.batch_at(buf3.valid_indices())
    assert len(b.obs) == len(pairs) and len(pairs) > 40
    for stored, expected in zip(b.obs, pairs):
        np.testing.assert_array_equal(stored, expected)
    # next stacks: shifted by one frame, newest frame = oldest + 1 (the true final frame at ends)
    np.testing.assert_array_equal(b.next_obs[:, :-1], b.obs[:, 1:])
    np.testing.assert_array_equal(b.next_obs[:, -1].astype(int), b.obs[:, -1].astype(int) + 1)
    np.testing.assert_array_equal(b.rewards, b.obs[:, -1, 0, 0, 0].astype(np.float32))


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP])
def test_collector_stores_true_final_obs_under_both_autoreset_modes(counter_env_cls, mode):
    envs = gym.vector.SyncVectorEnv([lambda: counter_env_cls((3, 5)), lambda: counter_env_cls((4, 2, 6))],
                                    autoreset_mode=mode)
    buf = ReplayBuffer(envs.single_observation_space, ReplaySettings(500, 2), verbose=False)
    col = Collector(envs, buf)
    col.reset(seed=0)
    n_real = sum(col.step(np.array([0, 1])).n_real for _ in range(100))
    assert len(buf) == n_real
    b = buf.batch_at(buf.valid_indices())
    frame = b.obs[:, 0, 0, 0].astype(int)
    nxt = b.next_obs[:, 0, 0, 0].astype(int)
    # every stored next frame is the env's real next frame (frame + 1), never a reset frame (+100)
    np.testing.assert_array_equal(nxt, (frame + 1) % 256)
    np.testing.assert_array_equal(b.rewards, frame.astype(np.float32))
    # terminated episodes (even episodes of each env) have discount 0, truncated ones bootstrap
    assert (b.discounts == 0).sum() > 0 and (b.discounts == 0.99).sum() > 0
    if mode == gym.vector.AutoresetMode.NEXT_STEP:
        assert n_real < 200  # reset steps are not transitions
    else:
        assert n_real == 200


def test_dict_observations_are_stored_per_sensor():
    space = gym.spaces.Dict({"camera": gym.spaces.Box(0, 255, (3, 8, 8), np.uint8),
                             "lidar": gym.spaces.Box(0, 255, (1, 8, 8), np.uint8)})
    buf = ReplayBuffer(space, ReplaySettings(10), verbose=False)
    for i in range(4):
        o = {"camera": np.full((1, 3, 8, 8), i, np.uint8), "lidar": np.full((1, 1, 8, 8), 10 + i, np.uint8)}
        n = {"camera": np.full((1, 3, 8, 8), i + 1, np.uint8), "lidar": np.full((1, 1, 8, 8), 11 + i, np.uint8)}
        buf.add(o, np.array([1]), np.array([0.0]), n, np.array([False]), np.array([False]))
    b = buf.batch_at(buf.valid_indices())
    assert b.obs["camera"].shape == (4, 3, 8, 8) and b.obs["lidar"].shape == (4, 1, 8, 8)
    np.testing.assert_array_equal(b.next_obs["lidar"][:, 0, 0, 0], [11, 12, 13, 14])
    np.testing.assert_array_equal(b.obs["camera"][:, 0, 0, 0], [0, 1, 2, 3])


def test_capacity_that_does_not_fit_in_memory_is_refused():
    space = gym.spaces.Box(0, 255, (3, 224, 224), np.uint8)
    with pytest.raises(PixelpilotError, match="replay.capacity=.*lower replay.capacity"):
        ReplayBuffer(space, ReplaySettings(10_000_000), verbose=False)


def test_sum_tree_totals_and_find():
    tree = SumTree(5)
    tree.update(np.arange(5), np.array([1.0, 2.0, 3.0, 4.0, 0.0]))
    assert tree.total == 10.0
    tree.update(np.array([1]), np.array([5.0]))
    assert tree.total == 13.0
    # cumulative intervals: [0,1) -> 0, [1,6) -> 1, [6,9) -> 2, [9,13) -> 3
    np.testing.assert_array_equal(tree.find(np.array([0.0, 0.99, 1.0, 5.99, 6.0, 12.99])), [0, 0, 1, 1, 2, 3])


def test_sum_tree_proportional_sampling_chi_square():
    tree = SumTree(6)
    p = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 10.0])
    tree.update(np.arange(6), p)
    rng = np.random.default_rng(0)
    draws = np.concatenate([tree.sample_stratified(100, rng) for _ in range(400)])
    counts = np.bincount(draws, minlength=6)
    assert counts[4] == 0  # zero priority is never drawn
    expected = p / p.sum() * draws.size
    nz = expected > 0
    chi2 = (((counts[nz] - expected[nz]) ** 2) / expected[nz]).sum()
    assert chi2 < 18.47  # chi-square critical value, 4 degrees of freedom, p = 0.001


def test_prioritized_importance_weights():
    buf = ReplayBuffer(vec_space(), ReplaySettings(10, prioritized=True, alpha=1.0, priority_eps=0.0), verbose=False)
    for i in range(4):
        add(buf, float(i), 0, 0.0, float(i + 1))
    idx = buf.valid_indices()
    # new transitions enter at max priority (1.0): uniform weights
    b = buf.sample(64, beta=0.5)
    np.testing.assert_allclose(b.weights, 1.0)
    buf.update_priorities(idx, np.array([1.0, 2.0, 3.0, 4.0]))
    b = buf.sample(256, beta=0.5)
    P = buf.tree.get(b.indices) / buf.tree.total
    w = (4 * P) ** -0.5
    np.testing.assert_allclose(b.weights, w / w.max(), rtol=1e-6)
    # with priorities 1:2:3:4, P = p/10 and the largest weight belongs to the smallest priority
    assert set(np.round(P * 10).astype(int)) <= {1, 2, 3, 4}
    assert buf.max_priority == 4.0
    # a newly added transition gets the maximum priority seen so far
    add(buf, 9.0, 0, 0.0, 10.0)
    assert buf.tree.get(buf.valid_indices()[-1:])[0] == 4.0


def test_save_and_load_roundtrip(tmp_path):
    buf = scripted_buffer(n_step=2)
    buf.save(tmp_path / "r")
    other = ReplayBuffer(vec_space(), ReplaySettings(100, n_step=2, gamma=0.5), verbose=False)
    other.load(tmp_path / "r")
    assert transitions(other) == transitions(buf)


def test_end_episodes_closes_running_episodes_at_their_newest_frame():
    # as after a resume: episode 3 (30, 31 -> 32) is cut, then a new episode starts at frame 50
    buf = scripted_buffer(n_step=3, gamma=0.5)
    buf.end_episodes()
    add(buf, 50, 1, 8.0, 51)
    add(buf, 51, 0, 9.0, 52)
    t = transitions(buf)
    # the cut episode truncates: it bootstraps from its true next frame and never reaches frame 50
    assert t[30.0] == (9.5, 0.25, 32.0, 1)
    assert t[31.0] == (7.0, 0.5, 32.0, 0)
    # the new episode is stored from its own first frame
    assert t[50.0] == (8.0 + 0.5 * 9.0, 0.25, 52.0, 1)
    assert t[51.0] == (9.0, 0.5, 52.0, 0)
    buf.end_episodes()
    buf.end_episodes()  # idempotent
    assert len(transitions(buf)) == 9


def test_guide_flags_are_stored_batched_saved_and_default_to_false(tmp_path):
    buf = ReplayBuffer(vec_space(), ReplaySettings(100), verbose=False)
    for i, demo in enumerate([True, False, True]):
        buf.add(np.array([[i]], np.float32), np.array([0]), np.array([0.0]), np.array([[i + 1]], np.float32),
                np.array([False]), np.array([False]), demo=np.array([demo]))
    add(buf, 3, 0, 0.0, 4)                                             # no flags given: not a demonstration
    b = buf.batch_at(buf.valid_indices())
    assert {float(o[0]): bool(d) for o, d in zip(b.obs, b.demo)} == {0.0: True, 1.0: False, 2.0: True, 3.0: False}
    assert list(b.slice(slice(1, 3)).demo) == list(b.demo[1:3])
    buf.save(tmp_path / "r")
    again = ReplayBuffer(vec_space(), ReplaySettings(100), verbose=False)
    again.load(tmp_path / "r")
    assert list(again.batch_at(again.valid_indices()).demo) == list(b.demo)
    (tmp_path / "r" / "demo.npy").unlink()                             # a replay saved before the flags existed
    old = ReplayBuffer(vec_space(), ReplaySettings(100), verbose=False)
    old.load(tmp_path / "r")
    assert not old.batch_at(old.valid_indices()).demo.any() and len(old) == 4


def test_replay_settings_from_a_run_config_take_the_replay_section_and_the_agents_return():
    from pixelpilot.config import config_from_dict

    cfg = config_from_dict({"agent": {"n_step": 3, "gamma": 0.9, "prioritized": True},
                            "replay": {"capacity": 500, "alpha": 0.5, "priority_eps": 0.01, "frame_stack": 2,
                                       "max_memory_fraction": 0.5}})
    s = ReplaySettings.from_config(cfg.replay, cfg.agent, num_envs=4, seed=11)
    assert s == ReplaySettings(500, 4, frame_stack=2, n_step=3, gamma=0.9, prioritized=True, alpha=0.5,
                               priority_eps=0.01, seed=11, max_memory_fraction=0.5)
    buf = ReplayBuffer(gym.spaces.Box(0, 1, (2, 3), np.float32), s, verbose=False)
    assert (buf.capacity, buf.num_envs, buf.k, buf.n_step, buf.gamma, buf.alpha) == (500, 4, 2, 3, 0.9, 0.5)
    assert buf.L == 125 + 2 + 1 and buf.frame_shapes[""] == (3,)      # 500 / 4 per stream, stack padding, next frame
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.capacity = 10
