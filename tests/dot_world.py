"""A scripted moving dot, the world models' toy (issue 45), as an external env a user would write:
``env.id: dot_world:DotWorld-v0``. A 1x8x8 frame with one lit pixel; actions move it up, down, left,
right (walls hold it); reaching the top-left corner ends the episode with reward 1, every other
step costs 0.05; 16 steps at most."""

import gymnasium as gym
import numpy as np

MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
SIZE = 8


def draw(pos: np.ndarray) -> np.ndarray:
    """[B, 2] positions -> uint8 frames [B, 1, SIZE, SIZE]."""
    f = np.zeros((len(pos), 1, SIZE, SIZE), np.uint8)
    f[np.arange(len(pos)), 0, pos[:, 0], pos[:, 1]] = 255
    return f


def step_dots(pos: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The dynamics on a batch: next positions, rewards, terminations."""
    nxt = np.clip(pos + MOVES[actions], 0, SIZE - 1)
    term = (nxt == 0).all(1)
    return nxt, np.where(term, 1.0, -0.05).astype(np.float32), term


class DotWorldEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self):
        self.observation_space = gym.spaces.Box(0, 255, (1, SIZE, SIZE), np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        self.pos, self.t = np.zeros(2, np.int64), 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.integers(2, SIZE, 2)
        self.t = 0
        return draw(self.pos[None])[0], {}

    def step(self, action):
        nxt, reward, term = step_dots(self.pos[None], np.array([int(action)]))
        self.pos, self.t = nxt[0], self.t + 1
        return draw(nxt)[0], float(reward[0]), bool(term[0]), self.t >= 16, {}


if "DotWorld-v0" not in gym.registry:
    gym.register("DotWorld-v0", entry_point=DotWorldEnv)
