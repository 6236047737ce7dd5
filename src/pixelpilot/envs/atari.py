"""Atari training wrappers for ``env.wrappers`` (after gymnasium's AtariPreprocessing), as in the DQN
papers and CleanRL's ``dqn_atari.py`` (its ``cleanrl_utils.atari_wrappers``, from OpenAI Baselines):

- :class:`EpisodicLife` (``train_only``): a lost life ends the training "episode" (Mnih et al. 2015),
  the game goes on; ``info["game_over"]`` says whether the whole game ended.
- :class:`FireReset`: presses FIRE after a reset in games that wait for it (Breakout), so an agent
  that has not learnt to press it does not sit out 108k frames.
- :class:`SignReward` (``train_only``): the reward's sign (Mnih et al. 2015, "reward clipping");
  ``info["game_reward"]`` keeps the game's own.

Training logs count whole games in the game's own reward from those two info keys (core/metrics.py);
evaluations leave the ``train_only`` wrappers out and play whole games with unclipped scores.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from pixelpilot.core.metrics import GAME_OVER_KEY, GAME_REWARD_KEY


def _lives(env: gym.Env) -> int:
    return int(env.unwrapped.ale.lives())


class EpisodicLife(gym.Wrapper):
    """A lost life terminates the episode; ``reset`` then goes on with the same game from where it is
    (its last observation, no step taken, so no reward is lost) unless the game is over.
    ``info["game_over"]``: the game itself ended (or was truncated)."""

    ends_episode_at_life_loss = True   # envs/wrappers.py: must be train_only

    def __init__(self, env: gym.Env):
        super().__init__(env)
        if not hasattr(env.unwrapped, "ale"):
            raise ValueError("EpisodicLife needs an ALE game (env.unwrapped.ale)")
        self.lives = 0
        self.game_over = True
        self.last_obs = None

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.game_over = bool(terminated or truncated)
        lives = _lives(self.env)
        lost = 0 < lives < self.lives
        self.lives, self.last_obs = lives, obs
        return obs, reward, terminated or lost, truncated, {**info, GAME_OVER_KEY: self.game_over}

    def reset(self, *, seed=None, options=None):
        if self.game_over or seed is not None or self.last_obs is None:
            obs, info = self.env.reset(seed=seed, options=options)
        else:   # the life was lost, not the game: the next life starts where the game is
            obs, info = self.last_obs, {}
        self.game_over = False
        self.lives = _lives(self.env)
        return obs, info


class FireReset(gym.Wrapper):
    """After each reset, FIRE then action 2 (as Baselines' FireResetEnv) where the game has FIRE."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        meanings = env.unwrapped.get_action_meanings() if hasattr(env.unwrapped, "get_action_meanings") else []
        self.active = len(meanings) >= 3 and meanings[1] == "FIRE"

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if not self.active:
            return obs, info
        for action in (1, 2):
            obs, _, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                obs, info = self.env.reset(options=options)
        return obs, info


class SignReward(gym.RewardWrapper):
    """The reward's sign, -1, 0 or +1; ``info["game_reward"]`` keeps the game's reward."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(np.sign(reward)), terminated, truncated, {**info, GAME_REWARD_KEY: float(reward)}

    def reward(self, reward):
        return float(np.sign(reward))


__all__ = ["EpisodicLife", "FireReset", "SignReward"]
