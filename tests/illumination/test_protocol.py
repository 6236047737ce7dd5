import numpy as np

from pixelpilot.worlds.illumination.baselines import (no_action_policy, oracle_policy, random_policy,
                                                    reachable_distance)
from pixelpilot.worlds.illumination.env import DECREASE, INCREASE, NO_ACTION, IlluminationEnv
from pixelpilot.tasks.illumination.protocol import Trace, recovery_counts, run_protocol, trace_metrics

from illum_handmade import ZONE_QUALITY, zone_vehicle


def test_reachable_distance_by_hand():
    target = np.zeros(20, bool)
    target[10:15] = True
    d = reachable_distance(target, 3)
    # 0->3->6->9->12 ; 1->4->7->10 ; 19->16->13 ; 18->15->12 ; 9->12
    assert [d[0], d[1], d[19], d[18], d[9], d[12]] == [4, 3, 2, 2, 1, 0]


def test_recovery_counts_on_hand_made_sequence():
    in_zone = np.array([0, 1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0], bool)
    abrupt = np.zeros(12, bool)
    abrupt[[3, 8, 11]] = True   # the change at the last step has no time and is left out
    times, steps, ok = recovery_counts(in_zone, abrupt)
    assert times == [3, 8] and steps == [3, 4] and ok == [True, False]


def test_oracle_recovers_in_the_fewest_steps_on_hand_made_env():
    env = IlluminationEnv(vehicle_data=[zone_vehicle()], quality=ZONE_QUALITY, step_size=3,
                          episode_length=200, abrupt_interval=20, abrupt_band=0.1)
    (tr,) = run_protocol([env], oracle_policy(env.data, 3), seed=5)
    expected = {0: 4, 1: 3, 18: 2, 19: 2}   # counted by hand, see test_reachable_distance_by_hand
    times, steps, ok = recovery_counts(tr.in_zone, tr.abrupt)
    assert len(times) == 9 and all(ok)
    for t, k in zip(times, steps):
        assert k == expected[int(tr.level_index[t])]
        # then it stays: no action until the next change
        assert tr.in_zone[t + k: t + 20].all()
        assert (tr.actions[t + k: t + 19] == NO_ACTION).all()
    m = trace_metrics([tr])
    assert m.recovery_ratio == 1.0 and m.reversals_per_100_steps == 0.0 and m.unrecovered == 0


def test_same_sequence_for_every_policy():
    kw = dict(vehicle_data=[zone_vehicle()], quality=ZONE_QUALITY, step_size=3, episode_length=100,
              abrupt_interval=10)
    a = run_protocol([IlluminationEnv(**kw)], no_action_policy(), seed=2)[0]
    b = run_protocol([IlluminationEnv(**kw)], random_policy(0), seed=2)[0]
    # the abrupt jumps land on the same settings whatever the policy did
    assert (a.abrupt == b.abrupt).all()
    np.testing.assert_array_equal(a.level_index[a.abrupt], b.level_index[b.abrupt])
    # no action never moves between changes
    assert trace_metrics([a]).reversals_per_100_steps == 0.0


def test_reversals_count_flips_in_zone_only():
    T = 6
    tr = Trace("x", np.zeros(T + 1, np.int64), np.zeros(T + 1), np.zeros(T + 1),
               np.array([1, 1, 1, 0, 1, 1, 1], bool), np.zeros(T + 1, bool),
               np.array([INCREASE, DECREASE, INCREASE, DECREASE, NO_ACTION, DECREASE]),
               np.zeros(5, np.int64), np.zeros(5, bool), np.zeros(5))
    # flips at t=1 (obs 1 in zone), t=2 (in zone), t=3 (obs 3 out of zone: not counted)
    assert trace_metrics([tr]).reversals_per_100_steps == 100.0 * 2 / 6


def test_feedback_controller_acts_on_mean_lightness():
    from pixelpilot.worlds.illumination.baselines import feedback_policy
    from pixelpilot.worlds.illumination.quality import mean_lightness

    dark, mid, bright = (np.full((3, 4, 4), v, np.uint8) for v in (40, 128, 230))
    sp = mean_lightness(mid)
    act = feedback_policy(sp, 5.0)
    np.testing.assert_array_equal(act(np.stack([dark, mid, bright]), {}), [INCREASE, NO_ACTION, DECREASE])
