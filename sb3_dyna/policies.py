"""Q-network policies: SB3's DQN policies plus the MinAtar reference network."""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.dqn.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from torch import nn


class MinAtarCNN(BaseFeaturesExtractor):
    """
    The Q-network body of the MinAtar reference agents (Young & Tian 2019): one 3x3 convolution of
    16 channels, then a fully connected layer of 128 units, on (C, 10, 10) observations in 0..1.

    :param observation_space: a channel-first Box observation space
    :param features_dim: width of the fully connected layer
    """

    def __init__(self, observation_space: spaces.Box, features_dim: int = 128) -> None:
        super().__init__(observation_space, features_dim)
        channels, height, width = observation_space.shape
        self.net = nn.Sequential(
            nn.Conv2d(channels, 16, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(16 * (height - 2) * (width - 2), features_dim),
            nn.ReLU(),
        )

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.net(observations)


class MinAtarPolicy(CnnPolicy):
    """``CnnPolicy`` with the MinAtar reference network (``MinAtarCNN``, no extra hidden layer)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("features_extractor_class", MinAtarCNN)
        kwargs.setdefault("net_arch", [])
        kwargs.setdefault("normalize_images", False)
        super().__init__(*args, **kwargs)


__all__ = ["CnnPolicy", "MinAtarCNN", "MinAtarPolicy", "MlpPolicy", "MultiInputPolicy"]
