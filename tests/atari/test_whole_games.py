"""Whole games in the logs: a lost life ends a training episode (EpisodicLife, EnvPool's episodic_life)
and rewards are clipped for training (SignReward, reward_clip), but the returns the collector reports are
whole games in the game's own score. And EnvPool's batch gives the same transitions as gymnasium's game
at the same settings."""

import gymnasium as gym
import numpy as np
import pytest
from atari_toys import LivesGame

from pixelpilot.config import config_from_dict
from pixelpilot.core.metrics import GAME_OVER_KEY, GAME_REWARD_KEY
from pixelpilot.envs import make_vector_env
from pixelpilot.training.collector import Collector
from pixelpilot.training.pqn import Rollout

LIVES_WRAPPERS = [{"name": "pixelpilot.envs.atari:EpisodicLife", "train_only": True},
                  {"name": "pixelpilot.envs.atari:SignReward", "train_only": True}]


def _collect(envs, steps: int, actions=None):
    ro = Rollout()
    col = Collector(envs, ro)
    col.reset(seed=0)
    results = []
    for t in range(steps):
        a = np.zeros(envs.num_envs, np.int64) if actions is None else actions[t]
        results.append(col.step(a))
    return ro, results


def test_lives_are_training_episodes_and_the_logs_count_whole_unclipped_games():
    cfg = config_from_dict({"env": {"id": "atari_toys:LivesGame-v0", "wrappers": LIVES_WRAPPERS}})
    envs = make_vector_env(cfg.env)
    # 8 game steps, 3 lives lost (steps 2, 5, 7); each loss's next vector step is the reset step of
    # gymnasium's next-step autoreset (no transition): 11 vector steps hold the first game
    ro, results = _collect(envs, 11)
    envs.close()
    valid = np.concatenate(ro.valid)
    assert valid.tolist() == [1, 1, 1, 0, 1, 1, 1, 0, 1, 1, 0]
    rows = np.flatnonzero(valid)
    # the learner's episodes end at each lost life, with clipped rewards
    assert np.concatenate(ro.terminated)[rows].tolist() == [0, 0, 1, 0, 0, 1, 0, 1]
    assert np.concatenate(ro.rewards)[rows].tolist() == [0, 1, 0, 1, 1, 0, 1, 1]
    # the next life goes on from where the game is: no step (and no reward) is lost between lives
    frames = np.concatenate([o[:, 0, 0, 0] for o in ro.obs])[rows]
    assert frames.tolist() == [10, 11, 12, 13, 14, 15, 16, 17]
    finished = [(r.finished_returns, r.finished_lengths) for r in results if r.finished_returns]
    assert finished == [([sum(LivesGame.REWARDS)], [8])]   # one game, 17 points, 8 steps


class _ScriptedPool(gym.vector.VectorEnv):
    """EnvPool's infos on a scripted sequence: 2 envs, next-step autoreset, clipped rewards with the
    game's own in info["reward"] and the game's end in info["terminated"]."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}
    # per step: (raw rewards, terminated (a life or the game), game over)
    SCRIPT = [((3, 0), (0, 0), (0, 0)), ((0, 5), (1, 0), (0, 0)), ((0, 0), (0, 1), (0, 0)),
              ((2, 0), (0, 0), (0, 0)), ((4, 1), (1, 1), (1, 1)), ((0, 0), (0, 0), (0, 0))]

    def __init__(self):
        self.num_envs = 2
        self.single_observation_space = gym.spaces.Box(0, 255, (1, 2, 2), np.uint8)
        self.single_action_space = gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros((2, 1, 2, 2), np.uint8), {}

    def step(self, actions):
        raw, term, over = (np.array(x) for x in self.SCRIPT[self.t])
        self.t += 1
        info = {GAME_REWARD_KEY: raw.astype(float), GAME_OVER_KEY: over.astype(bool)}
        return (np.full((2, 1, 2, 2), self.t, np.uint8), np.sign(raw).astype(np.float32), term.astype(bool),
                np.zeros(2, bool), info)


def test_envpool_style_infos_give_whole_game_returns():
    ro, results = _collect(_ScriptedPool(), 6)
    # env 0: 3, 0 (life lost), reset step, 2, 4 (game over) = 9 in 4 real steps; env 1: 0, 5, 0 (life
    # lost), reset step, 1 (game over) = 6 in 4 real steps (a reset step is no transition and no score)
    got = [(r.finished_returns, r.finished_lengths) for r in results if r.finished_returns]
    assert got == [([9.0, 6.0], [4, 4])]
    assert np.concatenate(ro.rewards)[np.flatnonzero(np.concatenate(ro.valid))].tolist() == [1, 0, 0, 1, 0, 1, 1, 1]


@pytest.fixture
def envpool():
    return pytest.importorskip("envpool")


def test_envpool_gives_the_transitions_gymnasium_gives_on_the_same_game(envpool):
    """Breakout stepped by EnvPool's batch and by gymnasium's SyncVectorEnv (ale-py, AtariPreprocessing)
    with the same scripted actions, through two whole games and the autoreset between them: the same
    stored transitions, frame for frame, but for two documented differences. The no-op start: each draws
    its count (1 to noop_max raw frames) from its own random numbers, so both are set to exactly one here
    (FIRE on reset and sticky actions are off on both; EnvPool's defaults are FIRE on, sticky off). And
    the last frame of a game: AtariPreprocessing stops its frame skip when the game ends and max-pools
    with an older frame, EnvPool does not, so the final frame of each game over differs; a terminated
    transition's next frame is never bootstrapped from, so the learner's targets are the same."""
    pytest.importorskip("ale_py")
    base = {"id": "ALE/Breakout-v5", "num_envs": 2, "kwargs": {"frameskip": 1, "repeat_action_probability": 0.0},
            "wrappers": [{"name": "gymnasium.wrappers:AtariPreprocessing",
                          "kwargs": {"noop_max": 1, "frame_skip": 4, "screen_size": 84}}]}
    pool_env = {**base, "vectorization": "envpool",
                "envpool_kwargs": {"noop_max": 1, "use_fire_reset": False, "repeat_action_probability": 0.0,
                                   "num_threads": 1}}
    actions = np.random.default_rng(3).integers(0, 4, (400, 2))
    got = {}
    for name, env in (("gymnasium", base), ("envpool", pool_env)):
        envs = make_vector_env(config_from_dict({"env": env, "replay": {"frame_stack": 2}}).env)
        ro, results = _collect(envs, 400, actions)
        envs.close()
        got[name] = (ro, [r.finished_returns for r in results])
    (g, g_ends), (p, p_ends) = got["gymnasium"], got["envpool"]
    assert sum(len(x) for x in g_ends) >= 2            # whole games ended and were reset within the script
    assert g_ends == p_ends
    for key in ("valid", "actions", "rewards", "terminated", "truncated"):
        assert np.array_equal(np.stack(getattr(g, key)), np.stack(getattr(p, key))), key
    # the final frames of the games (the terminated steps' next frames, which are also the observations
    # the following reset steps start from): the only ones that may differ (where the game ended before
    # the skip's last frame)
    final = np.stack(g.terminated)
    after = np.roll(final, 1, axis=0)
    differs = lambda a, b: (np.stack(a) != np.stack(b)).reshape(final.shape + (-1,)).any(-1)  # noqa: E731
    assert not (differs(g.next_obs, p.next_obs) & ~final).any()
    assert not (differs(g.obs, p.obs) & ~after).any()
    assert np.stack(g.valid).sum() > 700                # and the frames compared are most of the script
