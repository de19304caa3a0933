"""Writing what a run needs to go on: zips written atomically, the networks beside the Q-network, and the recent
real-state buffer (``CheckpointedDQN``, DynaDQN's save and load)."""

import io
import os
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec
from sb3_dyna.legacy import regroup_optimizer_state

# rebuilt at setup, not saved: the networks go into the zip as state dicts; settings is derived from the *_kwargs
NOT_SAVED: tuple[str, ...] = ("env_model", "validator", "env_model_optimizer", "validator_optimizer", "recent_buffer", "trainer")
NOT_SAVED += ("planner", "frame_spec", "sa_schedule", "_start_snapshots", "settings")


def save_atomically(write: Callable[[io.BufferedIOBase], None], path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """
    ``write`` a zip into ``path`` under a temporary name, flushed to disk, then renamed: a crash never leaves a
    half-written file in place of the previous one. A file object is written as it is.

    :param write: writes the zip into a file object (SB3's ``save`` with a file)
    :param path: the file (".zip" is added when missing; missing folders are made, as SB3's ``save`` does)
    """
    if isinstance(path, io.BufferedIOBase):
        write(path)
        return
    target = pathlib.Path(path)
    if target.suffix == "":
        target = target.with_suffix(".zip")
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f"{target.name}.tmp-{os.getpid()}")
    try:
        with open(temporary, "wb") as file:
            write(file)  # type: ignore[arg-type]
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, target)
    finally:
        if temporary.exists():
            temporary.unlink()


def load_recent_buffer(path: str | pathlib.Path, spec: FrameSpec, verbose: int = 0) -> RecentRealBuffer:
    """A recent buffer saved by ``DynaDQN.save_recent_buffer``, checked against the observations of ``spec``."""
    buffer = load_from_pkl(path, verbose)
    if not isinstance(buffer, RecentRealBuffer) or buffer.spec.obs_shape != spec.obs_shape:
        raise ValueError(f"{path} does not hold a recent buffer for observations of shape {spec.obs_shape}")
    if not hasattr(buffer, "episode_steps"):  # saved before the buffer counted steps within episodes: count from here
        buffer.episode_steps = np.zeros_like(buffer.steps)
        buffer._episode_step = np.zeros(buffer.n_envs, dtype=np.int64)
    return buffer


class CheckpointedDQN(DQN):
    """
    SB3's DQN with DynaDQN's checkpoints: the zip holds the world model and the validator (and their optimizers)
    as state dicts beside the Q-network, is written atomically, and loads zips of older versions
    (``legacy.regroup_optimizer_state``); the recent real buffer is saved apart, as SB3 saves its replay buffer.
    """

    recent_buffer: RecentRealBuffer
    frame_spec: FrameSpec
    validator: Any
    planner: Any
    trainer: Any

    @property
    def uses_learned_model(self) -> bool:
        """Whether the zip holds a world model (the subclass says)."""
        raise NotImplementedError

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *NOT_SAVED]

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto") -> None:
        if isinstance(load_path_or_dict, dict):  # load(): the state dicts of the zip
            regroup_optimizer_state(self, load_path_or_dict)
        super().set_parameters(load_path_or_dict, exact_match, device)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        if self.uses_learned_model:
            state_dicts += ["env_model", "env_model_optimizer"]
            if self.validator is not None:
                state_dicts += ["validator", "validator_optimizer"]
        return state_dicts, tensors

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude=None, include=None) -> None:  # type: ignore[override]
        """SB3's ``save``, written atomically (``sb3_dyna.checkpoints.save_atomically``): a crash never leaves half a file."""
        save_atomically(lambda file: super(CheckpointedDQN, self).save(file, exclude=exclude, include=include), path)

    def save_recent_buffer(self, path: str | pathlib.Path) -> None:
        """Save the recent real-state buffer (model training data and planning start states) as a pickle file."""
        save_to_pkl(path, self.recent_buffer, self.verbose)

    def load_recent_buffer(self, path: str | pathlib.Path) -> None:
        """Load a recent real-state buffer saved by ``save_recent_buffer``."""
        self.recent_buffer = load_recent_buffer(path, self.frame_spec, self.verbose)
        self.planner.recent_buffer = self.recent_buffer
        if self.trainer is not None:
            self.trainer.recent_buffer = self.recent_buffer
