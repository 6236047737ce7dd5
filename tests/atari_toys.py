"""Test doubles for the Atari tests, used as a user's would be (``env.wrappers: [{name: atari_toys:...}]``):
a wrapper that widens the picture (so every env it reaches has a shape of its own) and counts the envs it
wraps, a training-only reward scaler, and a scripted game with lives (``atari_toys:LivesGame-v0``) that
EpisodicLife and SignReward wrap as they wrap an ALE game."""

import gymnasium as gym
import numpy as np


class PadObservation(gym.ObservationWrapper):
    """Adds ``width`` black columns on the right of a (C, H, W) image; counts the envs it wraps."""

    made = 0

    def __init__(self, env, width: int = 2):
        super().__init__(env)
        c, h, w = env.observation_space.shape
        self.width = width
        self.observation_space = gym.spaces.Box(0, 255, (c, h, w + width), np.uint8)
        PadObservation.made += 1

    def observation(self, obs):
        return np.pad(obs, ((0, 0), (0, 0), (0, self.width)))


class ScaleReward(gym.RewardWrapper):
    def __init__(self, env, factor: float = 10.0):
        super().__init__(env)
        self.factor = factor

    def reward(self, reward):
        return reward * self.factor


class _Ale:
    def __init__(self, game):
        self.game = game

    def lives(self):
        return self.game.lives


class LivesGame(gym.Env):
    """A scripted game of 3 lives: step t of a game pays REWARDS[t] and the life count drops after the
    steps in LOSSES; the game ends when the last life is lost. Observations count the game's steps."""

    metadata = {"render_modes": []}
    REWARDS = [0.0, 4.0, 0.0, 2.0, 7.0, 0.0, 1.0, 3.0]
    LOSSES = (2, 5, 7)   # the life is lost on these steps (0-based); the third loss ends the game

    def __init__(self):
        self.observation_space = gym.spaces.Box(0, 255, (1, 2, 2), np.uint8)
        self.action_space = gym.spaces.Discrete(2)
        self.ale = _Ale(self)
        self.t, self.lives, self.games = 0, 3, 0

    def _obs(self):
        return np.full((1, 2, 2), 10 * self.games + self.t, np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.lives = 0, 3
        self.games += 1
        return self._obs(), {}

    def step(self, action):
        reward = self.REWARDS[self.t]
        if self.t in self.LOSSES:
            self.lives -= 1
        self.t += 1
        return self._obs(), reward, self.lives == 0, False, {}





class ReshapeImage(gym.ObservationWrapper):
    """The uint8 picture reshaped to ``shape`` (a list, as YAML gives it)."""

    def __init__(self, env, shape):
        super().__init__(env)
        self.shape = tuple(shape)
        self.observation_space = gym.spaces.Box(0, 255, self.shape, np.uint8)

    def observation(self, obs):
        return obs.reshape(self.shape)
gym.register("LivesGame-v0", entry_point=LivesGame)
