"""Small deterministic environments with known dynamics for the tests."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class MovingBlockEnv(gym.Env):
    """
    A 4x4 white block on a black ``size x size`` grey image; action 0 moves it left, 1 right, 2 stays
    (it wraps around). Reward +1 when it reaches the left edge. Observations (size, size, 1) uint8.
    """

    def __init__(self, size: int = 24, episode_length: int = 50) -> None:
        self.size = size
        self.episode_length = episode_length
        self.observation_space = spaces.Box(0, 255, (size, size, 1), dtype=np.uint8)
        self.action_space = spaces.Discrete(3)
        self.x = 0
        self.t = 0

    def _frame(self) -> np.ndarray:
        frame = np.zeros((self.size, self.size, 1), dtype=np.uint8)
        row = self.size // 2 - 2
        frame[row : row + 4, self.x : self.x + 4] = 255
        return frame

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x = int(self.np_random.integers(0, self.size - 4))
        self.t = 0
        return self._frame(), {}

    def step(self, action):
        self.x = int(np.clip(self.x + (-2 if action == 0 else 2 if action == 1 else 0), 0, self.size - 4))
        self.t += 1
        reward = 1.0 if self.x == 0 else 0.0
        return self._frame(), reward, False, self.t >= self.episode_length, {}
