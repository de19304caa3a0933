"""Environment helpers: MinAtar with SB3-friendly observations, Atari as the paper preprocesses it."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.env_util import make_atari_env, make_vec_env
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, unwrap_vec_wrapper

MINATAR_GAMES = ("Asterix", "Breakout", "Freeway", "Seaquest", "SpaceInvaders")


def register_minatar() -> None:
    """Register the ``MinAtar/*-v0`` and ``MinAtar/*-v1`` ids with gymnasium (idempotent)."""
    if "MinAtar/Breakout-v1" not in gym.registry:
        import minatar.gym

        minatar.gym.register_envs()


class MinAtarWrapper(gym.ObservationWrapper):
    """
    MinAtar's (10, 10, C) boolean observations as channel-first uint8 0/1 arrays, shape (C, 10, 10):
    SB3 stores them compactly and the environment model treats each channel as a binary frame.

    :param env: a MinAtar environment
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        assert env.observation_space.shape is not None
        height, width, channels = env.observation_space.shape
        self.observation_space = spaces.Box(0, 1, shape=(channels, height, width), dtype=np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.transpose(observation, (2, 0, 1)), dtype=np.uint8)


MINATAR_MAX_EPISODE_STEPS = 10_000


def make_minatar_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    max_episode_steps: int | None = MINATAR_MAX_EPISODE_STEPS,
    **kwargs: Any,
) -> VecEnv:
    """
    :param env_id: e.g. ``"MinAtar/Breakout-v1"``
    :param n_envs: number of parallel environments
    :param seed: seed of the first environment
    :param max_episode_steps: episodes are truncated after this many steps (``None``: never). MinAtar itself has
        no time limit, and an agent that never dies (Seaquest's, resting at the surface) makes an episode, and so
        ``evaluate_policy``, endless. The limit sits inside SB3's ``Monitor``, so truncated episodes are counted.
    :param kwargs: passed on to SB3's ``make_vec_env`` (``env_kwargs`` go to ``gymnasium.make``)
    :return: a vectorised, monitored MinAtar environment for ``DynaDQN("MinAtarPolicy", env)``
    """
    if max_episode_steps is not None and (not isinstance(max_episode_steps, int) or max_episode_steps < 1):
        raise ValueError(f"max_episode_steps={max_episode_steps!r}: must be a positive integer or None (no time limit)")
    register_minatar()
    env_kwargs = dict(kwargs.pop("env_kwargs", None) or {})
    if "max_episode_steps" in env_kwargs:
        raise ValueError("env_kwargs['max_episode_steps']: pass max_episode_steps= to make_minatar_env itself")
    if max_episode_steps is not None:
        env_kwargs["max_episode_steps"] = max_episode_steps
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, wrapper_class=MinAtarWrapper, env_kwargs=env_kwargs, **kwargs)


def make_atari_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, n_stack: int = 4, **kwargs: Any) -> VecEnv:
    """
    The paper's Atari preprocessing: SB3's ``AtariWrapper`` (84 x 84 grey, frame skip 4) and 4 stacked frames.

    :param env_id: a ``*NoFrameskip-v4`` id, e.g. ``"PongNoFrameskip-v4"``
    :param n_envs: number of parallel environments
    :param seed: seed of the first environment
    :param n_stack: frames per observation
    """
    import ale_py

    gym.register_envs(ale_py)
    return VecFrameStack(make_atari_env(env_id, n_envs=n_envs, seed=seed, **kwargs), n_stack=n_stack)


def detect_frame_stack(env: VecEnv | None) -> int:
    """
    ``n_stack`` of a ``VecFrameStack`` inside ``env``, 1 when there is none.

    :raises ValueError: when the frames are stacked on the last axis of a non-image observation (MinAtar's
        channel-first frames): that axis is a spatial one, and nothing could tell frames from object channels
    """
    if env is None:
        return 1
    wrapper = unwrap_vec_wrapper(env, VecFrameStack)
    if wrapper is None:
        return 1
    stacked = wrapper.stacked_obs  # type: ignore[attr-defined]
    unstacked = stacked.observation_space
    assert unstacked.shape is not None
    # images stacked channel-last are made channel-first by SB3's VecTransposeImage, so the newest frame ends up
    # first on axis 0 as FrameSpec expects; any other multi-axis observation keeps the stack on its last axis
    if len(unstacked.shape) > 1 and not stacked.channels_first and not is_image_space(unstacked, check_channels=False):
        raise ValueError(
            f"VecFrameStack stacked observations of shape {unstacked.shape} on their last axis, giving "
            f"{stacked.stacked_observation_space.shape}: DynaDQN stacks frames on the first (channel) axis. "
            f"Use VecFrameStack(env, n_stack={stacked.n_stack}, channels_order='first')"
        )
    return int(stacked.n_stack)
