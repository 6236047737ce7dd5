import gymnasium as gym
import numpy as np

import pixelpilot.envs  # noqa: F401
from pixelpilot.attacks.detector import GuardedPolicy, ReplayFreezeDetector, parse_defense
from pixelpilot.attacks.wrappers import make_attacked_env
from pixelpilot.errors import PixelpilotError


def random_frames(n, seed=0, shape=(3, 16, 16)):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def flags(det, stream):
    det.reset()
    return np.array([det.update(x) for x in stream])


def test_a_frozen_stream_is_flagged_from_the_min_run_th_repeat_and_a_live_one_never():
    det = ReplayFreezeDetector(min_run=3)
    live = random_frames(40)
    assert not flags(det, live).any()
    frozen = live[:10] + [live[9]] * 20
    f = flags(det, frozen)
    assert not f[:12].any() and f[12:].all()  # readings 10, 11 repeat once, twice; the third repeat fires


def test_a_replayed_recording_is_flagged_and_a_frozen_region_too():
    det = ReplayFreezeDetector(window=32, min_run=3)
    live = random_frames(60, seed=1)
    replay = live[:10] + live[:10] * 5  # record 10, loop them
    f = flags(det, replay)
    assert not f[:12].any() and f[12:].all()
    region = [x.copy() for x in random_frames(30, seed=2)]
    for x in region[10:]:
        x[:, :8, :8] = region[10][:, :8, :8]  # the top-left block stops changing
    det.fit([random_frames(30, seed=s) for s in range(3)])
    f = flags(det, region)
    assert not f[:13].any() and f[13:].all()


def test_calibration_ignores_blocks_that_never_change_and_repeats_seen_in_clean_operation():
    def with_static_corner(frames):
        for x in frames:
            x[:, :8, :8] = 0
        return frames

    # clean operation: a few readings repeat up to 4 times in a row (a dataset shows the same capture)
    rng = np.random.default_rng(0)
    clean = []
    for s in range(4):
        base = with_static_corner(random_frames(40, seed=10 + s))
        ep = []
        for x in base:
            ep += [x] * int(rng.integers(1, 5))
        clean.append(ep)
    det = ReplayFreezeDetector(min_run=2).fit(clean)
    assert det.frame_threshold == 4  # longest clean run of repeats is 3, so 4 fires
    assert not np.isfinite(det.tile_thresholds[None][0, 0]) and np.isfinite(det.tile_thresholds[None][1, 1])
    assert not any(flags(det, ep).any() for ep in clean)
    held = clean[0][:5] + [clean[0][5]] * 10
    assert flags(det, held)[-5:].all()


def test_detector_on_an_env_stream_flags_held_frames_not_clean_ones():
    def stream(spec, seed):
        env = gym.make("pixelpilot/PixelProbe-v0", size=16, episode_length=60)
        env = make_attacked_env(env, spec) if spec else env
        obs, info = env.reset(seed=seed)
        out, on = [obs], [info.get("attack_active", False)]
        for t in range(60):
            obs, _, _, _, info = env.step(t % 4)
            out.append(obs)
            on.append(info.get("attack_active", False))
        return out, np.array(on)

    det = ReplayFreezeDetector().fit([stream(None, s)[0] for s in range(20)])
    fp = np.concatenate([flags(det, stream(None, s)[0]) for s in range(100, 110)])
    assert fp.mean() < 0.02
    frames, on = stream("dos:fill=hold,start=20", 200)
    f = flags(det, frames)
    assert not f[:20].any() and f[on].mean() > 0.8


def test_guarded_policy_falls_back_when_the_detector_fires():
    g = GuardedPolicy(None, ReplayFreezeDetector(), n_envs=2, fallback=3)
    assert g.apply([0, 1], np.array([1, 2]), np.array([False, True])).tolist() == [1, 3]
    h = GuardedPolicy(None, ReplayFreezeDetector(), n_envs=2, fallback="hold")
    h.apply([0, 1], np.array([1, 2]), np.array([False, False]))
    assert h.apply([0, 1], np.array([0, 0]), np.array([True, False])).tolist() == [1, 0]
    assert parse_defense("detector:fallback=2,window=64") == {
        "fallback": 2,
        "window": 64,
        "tile": 8,
        "min_run": 3,
    }
    for bad in ("firewall", "detector:fallback=brake", "detector:window=0"):
        try:
            parse_defense(bad)
        except PixelpilotError as exc:
            assert "\n" not in str(exc)
        else:
            raise AssertionError(bad)
