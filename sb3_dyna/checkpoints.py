"""Writing what a run needs to go on: zips written atomically, and the recent real-state buffer."""

import io
import os
import pathlib
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.save_util import load_from_pkl

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec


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
