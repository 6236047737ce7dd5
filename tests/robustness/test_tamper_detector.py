import math

import gymnasium as gym
import numpy as np

import pixelpilot.worlds  # noqa: F401
from pixelpilot.robustness.tamper_detector import GuardedPolicy, ReplayFreezeDetector, parse_defense
from pixelpilot.robustness.wrappers import make_attacked_env
from pixelpilot.core.errors import PixelpilotError


def random_frames(n, seed=0, shape=(3, 16, 16)):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def flags(det, stream, actions=None):
    det.reset()
    out, prev = [], None
    for t, x in enumerate(stream):
        out.append(det.update(x, prev))
        prev = None if actions is None else actions[t]
    return np.array(out)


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
    # in clean operation every block changed at every step (87 of 87): P(unchanged) = 1/89, so a
    # frozen block gains log(0.95 * 89) = 4.4 nats a step and crosses log(1000) on its 2nd step
    t = det.tables[None]
    assert t.p_changed[-1, 0, 0] == 88 / 89
    assert math.isclose(t.freeze_unchanged[-1, 0, 0], math.log(0.95 * 89))
    f = flags(det, region)
    assert not f[:12].any() and f[12:].all()


def episode_with_a_lamp(seed, actions):
    """A scene that changes only after action 0 (the lamp is moved) and holds still after action 1,
    with a static black corner."""
    frames = [random_frames(1, seed=seed * 1000)[0]]
    for t, a in enumerate(actions[:-1]):
        frames.append(frames[-1] if a == 1 else random_frames(1, seed=seed * 1000 + t + 1)[0])
    for x in frames:
        x[:, :8, :8] = 0
    return frames


def test_calibration_learns_still_scenes_and_flags_what_does_not_answer_the_actions():
    pattern = ([0] * 5 + [1] * 30) * 2
    calib_actions = [list(np.roll(pattern, s)) for s in range(8)]
    det = ReplayFreezeDetector().fit(
        [episode_with_a_lamp(s, a) for s, a in enumerate(calib_actions)], calib_actions
    )
    t = det.tables[None]
    # the static corner: staying unchanged is evidence for neither alternative
    assert (t.freeze_unchanged[:, 0, 0] < 0).all() and np.allclose(t.replay_unchanged[:, 0, 0], 0, atol=0.02)
    assert t.p_changed[1, 1, 1] < 0.05 and t.p_changed[0, 1, 1] > 0.95  # moved after 0, still after 1
    assert det.still_threshold == 31  # clean operation holds still for up to 30 readings
    # held out: the agent leaves the lamp alone for 25 steps: a still scene, not an attack
    still = [0] * 5 + [1] * 25 + [0] * 5
    assert not flags(det, episode_with_a_lamp(99, still), still).any()
    # frozen while the agent keeps moving the lamp: flagged on the 2nd frozen reading
    busy = [0] * 45
    frames = episode_with_a_lamp(98, busy)
    f = flags(det, frames[:10] + [frames[9]] * 35, busy)
    assert not f[:11].any() and f[11:].all()
    # a recording replayed whatever the agent does: the picture changes while it holds still
    acting = [0] * 6 + [1] * 39
    live = episode_with_a_lamp(97, acting)
    replayed = live[:6] + (live[:6] * 7)[:39]
    f = flags(det, replayed, acting)
    assert not f[:7].any() and f[8:].mean() > 0.9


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

    acts = [[t % 4 for t in range(61)] for _ in range(20)]
    det = ReplayFreezeDetector().fit([stream(None, s)[0] for s in range(20)], acts)
    fp = np.concatenate([flags(det, stream(None, s)[0], acts[0]) for s in range(100, 110)])
    assert fp.mean() < 0.02
    frames, on = stream("dos:fill=hold,start=20", 200)
    f = flags(det, frames, acts[0])
    assert not f[:20].any() and f[on].mean() > 0.7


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
