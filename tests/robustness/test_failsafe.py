"""The fail-safe defense (robustness/failsafe.py, issue 43's finding (a)): where a whole-state DoS
augmentation blanked the reading, the training step executes the rest action and reports it on the
world's shield keys; elsewhere the agent's action goes through untouched."""

import gymnasium as gym
import numpy as np
import pytest

import pixelpilot.worlds  # noqa: F401
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import SHIELD_KEY, ShieldInfo
from pixelpilot.robustness.defenses import DefenseConfig, augment_training_env, defense_hooks
from pixelpilot.robustness.failsafe import FAIL_SAFE_KEY, FailSafeVectorEnv

KW = {"size": 16, "n_actions": 4, "episode_length": 6}
KEYS = ShieldInfo(intervened="shield", agent_action="agent_action", executed_action="executed_action",
                  cost="shield_cost", switch="shield")
DOS = "dos:schedule=random,frequency=0.3,duration=3"


class ShieldedProbe(gym.Wrapper):
    """The probe world with a shield's info keys, as a world with a shield reports them (Driving-v0's
    AEB): it never intervenes itself, and records the action it executed."""

    def __init__(self, env):
        super().__init__(env)
        self.metadata = {**env.metadata, SHIELD_KEY: KEYS}

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        info.update(shield=False, agent_action=int(action), executed_action=int(action), shield_cost=0.0)
        return obs, r, term, trunc, info


def _envs(n=3):
    envs = gym.vector.SyncVectorEnv([lambda: ShieldedProbe(gym.make("pixelpilot/PixelProbe-v0", **KW))
                                     for _ in range(n)])
    envs.metadata = {**envs.metadata, SHIELD_KEY: KEYS}
    return envs


def test_blank_readings_are_met_with_the_rest_action_and_reported_as_overrides():
    n, rest = 3, 0
    envs = FailSafeVectorEnv(augment_training_env(_envs(n), [DOS]), rest)
    obs, info = envs.reset(seed=5)
    blank = np.array([not np.any(obs[i]) for i in range(n)])
    rng = np.random.default_rng(0)
    overrides = passed = 0
    done = np.zeros(n, bool)
    for _ in range(60):
        agent = rng.integers(1, 4, n)   # never the rest action: an override is visible
        obs, _, term, trunc, info = envs.step(agent)
        acted = ~done                    # NEXT_STEP autoreset: the step after an end only resets
        over = blank & acted
        executed = np.asarray(info["executed_action"])
        np.testing.assert_array_equal(info[FAIL_SAFE_KEY], over)
        np.testing.assert_array_equal(np.asarray(info["shield"], bool)[acted], over[acted])
        assert (executed[over] == rest).all()
        np.testing.assert_array_equal(np.asarray(info["agent_action"])[over], agent[over])
        np.testing.assert_array_equal(executed[acted & ~blank], agent[acted & ~blank])
        overrides, passed = overrides + int(over.sum()), passed + int((acted & ~blank).sum())
        done = np.asarray(term) | np.asarray(trunc)
        blank = np.array([not np.any(obs[i]) for i in range(n)])
    assert overrides > 10 and passed > 10, (overrides, passed)


def test_a_fail_safe_without_a_whole_state_dos_or_a_shield_is_refused():
    with pytest.raises(ValueError, match="blanks the whole state"):
        DefenseConfig(augment=["noise:std=8,schedule=random,frequency=0.1,duration=10"], fail_safe_action=0)
    with pytest.raises(ValueError, match="blanks the whole state"):
        DefenseConfig(augment=["dos:sensor=lidar,schedule=random,frequency=0.1,duration=5"], fail_safe_action=0)
    plain = gym.make_vec("pixelpilot/PixelProbe-v0", num_envs=2, vectorization_mode="vector_entry_point", **KW)
    with pytest.raises(PixelpilotError, match="declares no shield"):
        FailSafeVectorEnv(augment_training_env(plain, [DOS]), 0)
    with pytest.raises(PixelpilotError, match="actions 0-3"):
        FailSafeVectorEnv(augment_training_env(_envs(2), [DOS]), 4)


def test_the_hooks_ask_for_the_shield_section_that_stores_the_executed_action():
    from pixelpilot.config import config_from_dict

    data = {"env": {"id": "pixelpilot/PixelProbe-v0", "kwargs": KW},
            "defense": {"augment": [DOS], "fail_safe_action": 0}}
    with pytest.raises(PixelpilotError, match=r"shield: \{store: executed"):
        defense_hooks(config_from_dict(data, source="test"))


def test_a_defended_run_saved_before_the_fail_safe_existed_keeps_its_identity():
    from pixelpilot.runs.checkpoints import config_digest, config_identity

    old = {"defense": {"augment": [DOS], "adversarial": None}}
    now = {"defense": {"augment": [DOS], "adversarial": None, "fail_safe_action": None}}
    assert config_digest(config_identity(now)) == config_digest(config_identity(old))
    on = {"defense": {"augment": [DOS], "adversarial": None, "fail_safe_action": 0}}
    assert config_digest(config_identity(on)) != config_digest(config_identity(old))


def test_an_override_the_world_does_not_report_is_stored_as_the_action_sent():
    from pixelpilot.robustness.failsafe import report

    info = {"shield": np.array([False, False]), "_shield": np.array([True, True])}   # no action keys reported
    over, agent, sent = np.array([True, False]), np.array([3, 2]), np.array([0, 2])
    report(info, KEYS, over, agent, sent)
    np.testing.assert_array_equal(info["executed_action"], [0, 2])
    np.testing.assert_array_equal(info["shield"], [True, False])
    assert info["agent_action"][0] == 3


def test_the_hooks_wrap_the_augmented_training_env_in_the_fail_safe():
    from pixelpilot.config import config_from_dict

    data = {"env": {"id": "pixelpilot/PixelProbe-v0", "kwargs": KW}, "shield": {"store": "executed", "margin": False},
            "defense": {"augment": [DOS], "fail_safe_action": 0}}
    envs = defense_hooks(config_from_dict(data, source="test")).wrap_env(_envs(2))
    assert isinstance(envs, FailSafeVectorEnv) and envs.action == 0 and len(envs.layers) == 1
    data["defense"].pop("fail_safe_action")
    assert not isinstance(defense_hooks(config_from_dict(data, source="test")).wrap_env(_envs(2)), FailSafeVectorEnv)
