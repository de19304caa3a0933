"""Offline data for the model benchmarks: real MinAtar transitions of uniformly random play, split train / held out."""

from typing import NamedTuple

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

from sb3_dyna import make_minatar_env
from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec


class RandomPlay(NamedTuple):
    env: VecEnv
    spec: FrameSpec
    train: RecentRealBuffer
    held_out: RecentRealBuffer


def random_play(env_id: str, n_train: int, n_held_out: int, seed: int = 0, frame_stack: int = 1) -> RandomPlay:
    """
    ``n_train`` then ``n_held_out`` random-action steps of ``env_id`` (no time limit), recorded as DynaDQN records
    them; ``frame_stack > 1`` stacks that many frames on the channel axis, as a zoo entry's ``frame_stack`` does.
    """
    env = make_minatar_env(env_id, seed=seed, max_episode_steps=None)
    if frame_stack > 1:
        env = VecFrameStack(env, frame_stack, channels_order="first")
    spec = FrameSpec(env.observation_space, frame_stack)
    rng = np.random.default_rng(seed)
    train, held_out = RecentRealBuffer(n_train, spec, 1), RecentRealBuffer(n_held_out, spec, 1)
    train.fill_with_random_play(env, n_train, rng)
    held_out.fill_with_random_play(env, n_held_out, rng)
    return RandomPlay(env, spec, train, held_out)
