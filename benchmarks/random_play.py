"""Offline data for the model benchmarks: real MinAtar transitions of uniformly random play, split train / held out."""

from typing import NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

from sb3_dyna import make_minatar_env
from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.frames import FrameSpec
from sb3_dyna.trainer import DynamicsTrainer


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


def fresh_trainer(play: RandomPlay, arch: str, seed: int = 0) -> DynamicsTrainer:
    """A new environment model of preset ``arch`` (with the termination head), initialised from ``seed``, and its
    trainer on ``play.train``: fused Adam, no validator, on the CPU."""
    th.manual_seed(seed)
    model = EnvironmentModel(play.spec, play.env.action_space.n, arch, predict_termination=True)
    return DynamicsTrainer(model, None, th.optim.Adam(model.parameters(), fused=True), None, play.train, th.device("cpu"))


@th.no_grad()
def held_out_exact(model: EnvironmentModel, windows) -> float:
    """The share of 1-step windows (``RecentRealBuffer.sample(n, 1, ...)``) whose next frame the model draws exactly."""
    step = model.step(model.start(th.as_tensor(windows.obs), th.as_tensor(windows.reward_history)), th.as_tensor(windows.actions[:, 0]))
    return float(model.spec.frames_match(step.frame, th.as_tensor(windows.next_frames[:, 0])).float().mean())
