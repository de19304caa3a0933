"""
Replay that stores each frame once (as Dopamine's circular replay does), for observations that are stacks of
frames: SB3's ``ReplayBuffer`` keeps two full stacks per transition (56 KB for an Atari 4 x 84 x 84 pair), this
one keeps one 84 x 84 frame (7 KB) and rebuilds both stacks when it samples.

Why it can: with ``VecFrameStack``, the observation of step t is the previous one shifted by one frame plus the
newest frame, and an episode start is zeros plus the first frame. So a row needs only its newest frame, how many
earlier frames of its episode its stack holds, and, where the episode ended there, the newest frame of the
terminal observation (the next row starts a new episode). An episode also ends without ``done`` when the
environment is reset (a second ``learn()``, ``set_env``, an evaluation on the training env): the next
observation is then an episode start, and the last next frame of the broken episode is kept the same way. The next observation of any other row is the next
row's observation of the same env; for the newest row it is kept until the next step arrives.
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dyna.buffers import DynaReplayBuffer


class FrameStackReplayBuffer(ReplayBuffer):
    """
    SB3's ``ReplayBuffer`` for stacked-frame observations (channel-first, frames along the first axis, newest
    last, as ``VecFrameStack`` + ``VecTransposeImage`` give them), storing each frame once. ``sample`` returns
    what SB3's ``ReplayBuffer`` returns for the same transitions, with the same draws from NumPy's global
    generator, so training with it is training with SB3's buffer. Use it with any SB3 off-policy algorithm:
    ``DQN(..., replay_buffer_class=FrameStackReplayBuffer, replay_buffer_kwargs={"n_stack": 4})``.

    Each ``add`` checks that the observation is the previous one shifted by one frame (or an episode start),
    and raises a ValueError naming the mismatch otherwise (a stack this buffer could not rebuild).

    :param buffer_size: max number of rows (each of ``n_envs`` transitions)
    :param observation_space: observation space, ``(n_stack * channels, height, width)``
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: must be False (this buffer already stores each frame once)
    :param handle_timeout_termination: handle timeout termination separately (see ``ReplayBuffer``)
    :param n_stack: frames per observation (``VecFrameStack``'s ``n_stack``)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: Any = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_stack: int = 4,
    ) -> None:
        # BaseBuffer only: ReplayBuffer.__init__ would allocate the two full observation arrays this buffer avoids
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if optimize_memory_usage:
            raise ValueError("optimize_memory_usage=True: FrameStackReplayBuffer already stores each frame once; set it to False")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 3:
            raise ValueError(f"FrameStackReplayBuffer needs image observations (C, H, W), got {observation_space}")
        if not isinstance(n_stack, int) or n_stack < 1 or observation_space.shape[0] % n_stack:
            raise ValueError(f"n_stack={n_stack!r} must be a positive integer dividing the {observation_space.shape[0]} channels")
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.n_stack = n_stack
        self.frame_channels = observation_space.shape[0] // n_stack
        frame_shape = (self.frame_channels, *observation_space.shape[1:])
        # a frame slot per step, n_stack - 1 more than rows: the oldest row's history is never overwritten
        self.frame_capacity = self.buffer_size + n_stack - 1
        self.frames = np.zeros((self.frame_capacity, n_envs, *frame_shape), dtype=observation_space.dtype)
        self.steps = np.zeros(self.buffer_size, dtype=np.int64)  # the step (number of adds before it) of each row
        self.history = np.zeros((self.buffer_size, n_envs), dtype=np.int8)  # earlier frames of its episode in the stack
        # row -> env -> newest frame of the next observation, for rows where the episode ended (done or a reset)
        self.terminal_frames: dict[int, dict[int, np.ndarray]] = {}
        self.ended = np.zeros((self.buffer_size, n_envs), dtype=bool)  # which (row, env) have one
        self.actions = np.zeros((self.buffer_size, n_envs, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype))
        self.rewards = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.dones = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.timeouts = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self._n_added = 0
        self._episode_frames = np.zeros(n_envs, dtype=np.int8)  # frames of the running episode before the next obs
        self._newest_next = np.zeros((n_envs, *frame_shape), dtype=observation_space.dtype)  # the newest row's next frame
        self._previous_done = np.ones(n_envs, dtype=bool)

    @property
    def nbytes(self) -> int:
        """Bytes held by the stored frames, actions, rewards and flags (the dominant arrays)."""
        terminal = sum(frame.nbytes for row in self.terminal_frames.values() for frame in row.values())
        arrays = (self.frames, self.steps, self.history, self.ended, self.actions, self.rewards, self.dones, self.timeouts)
        return sum(a.nbytes for a in arrays) + terminal

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:  # type: ignore[override]
        obs = np.asarray(obs).reshape(self.n_envs, *self.obs_shape)
        next_obs = np.asarray(next_obs).reshape(self.n_envs, *self.obs_shape)
        done = np.asarray(done, dtype=bool).reshape(self.n_envs)
        c = self.frame_channels
        self.frames[self._n_added % self.frame_capacity] = obs[:, -c:]
        self.steps[self.pos] = self._n_added
        self.history[self.pos] = self._episode_frames
        rebuilt = self._stacks(np.full(self.n_envs, self.pos), np.arange(self.n_envs))
        chained = ~(rebuilt != obs).reshape(self.n_envs, -1).any(1)
        # an episode that goes on must start this step from the frame the last step's next observation ended on
        chained &= self._previous_done | ~(self._newest_next != obs[:, -c:]).reshape(self.n_envs, -1).any(1)
        # not chained but an episode start (zeros, then one frame): the environment was reset without a done
        restarted = ~chained & ~obs[:, :-c].reshape(self.n_envs, -1).any(1)
        if restarted.any():
            previous = (self.pos - 1) % self.buffer_size  # exists: a first add is always an episode start
            for e in np.flatnonzero(restarted):
                self.terminal_frames.setdefault(previous, {})[int(e)] = self._newest_next[e].copy()
            self.ended[previous, restarted] = True
            self.history[self.pos, restarted] = 0
        wrong = ~chained & ~restarted
        if wrong.any():
            env = int(np.flatnonzero(wrong)[0])
            raise ValueError(
                f"FrameStackReplayBuffer: the observation of env {env} is not the previous one shifted by one frame "
                f"(nor an episode start: zeros plus one frame), so its stack cannot be rebuilt from single frames. "
                f"Use it with VecFrameStack(n_stack={self.n_stack}) observations, or SB3's ReplayBuffer."
            )
        self.terminal_frames.pop(self.pos, None)  # the row's previous occupant
        self.ended[self.pos] = done
        if done.any():
            self.terminal_frames[self.pos] = {int(e): next_obs[e, -c:].copy() for e in np.flatnonzero(done)}
        self._newest_next = next_obs[:, -c:].copy()
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs, self.action_dim)
        self.rewards[self.pos] = np.asarray(reward)
        self.dones[self.pos] = done
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array([info.get("TimeLimit.truncated", False) for info in infos])
        self._previous_done = done
        self._episode_frames = np.where(done, 0, np.minimum(self.history[self.pos] + 1, self.n_stack - 1)).astype(np.int8)
        self._n_added += 1
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def stored_row(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """The observations and next observations of every env at ``row``, rebuilt, ``(n_envs, *obs_shape)`` each."""
        window = self._transition_window(np.full(self.n_envs, row), np.arange(self.n_envs))
        return window[:, :-1].reshape(self.n_envs, *self.obs_shape), window[:, 1:].reshape(self.n_envs, *self.obs_shape)

    def _window(self, rows: np.ndarray, envs: np.ndarray, extra: int) -> np.ndarray:
        """
        The frames of (row, env) stacks, ``(B, n_stack + extra, *frame_shape)``, newest last: the stack's frames (zeros
        before its episode's start), then the ``extra`` frame slots after it as stored. One gather for the batch.
        """
        steps, history = self.steps[rows], self.history[rows, envs]
        offsets = np.arange(1 - self.n_stack, 1 + extra)
        window = self.frames[(steps[:, None] + offsets) % self.frame_capacity, envs[:, None]]
        before_start = (self.n_stack - 1 - np.arange(self.n_stack))[None, :] > history[:, None]  # (B, n_stack)
        if before_start.any():  # only stacks that reach back past an episode start
            window[:, : self.n_stack][before_start] = 0
        return window

    def _stacks(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """The observations of (row, env) pairs, rebuilt: older frames of the same episode, zeros before its start."""
        return self._window(rows, envs, 0).reshape(len(rows), *self.obs_shape)

    def _transition_window(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """
        The ``n_stack + 1`` frames of (row, env) transitions: the observation is the first ``n_stack``, the next
        observation the last ``n_stack``, whose newest frame is the next step's, or the terminal one, or the pending one.
        """
        window = self._window(rows, envs, 1)
        newest = self.steps[rows] == self._n_added - 1
        window[newest, -1] = self._newest_next[envs[newest]]
        for i in np.flatnonzero(self.ended[rows, envs]):  # episode ends only: a few rows of a batch
            window[i, -1] = self.terminal_frames[int(rows[i])][int(envs[i])]
        return window

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:  # type: ignore[override]
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # the draw SB3 makes
        window = self._transition_window(batch_inds, env_indices)
        shape = (len(batch_inds), *self.obs_shape)
        rest = (
            self.actions[batch_inds, env_indices, :],
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        actions, dones, rewards = map(self.to_torch, rest)
        if env is None:  # one transfer of n_stack + 1 frames; both stacks are views of it (read-only for Q-learning)
            frames = th.as_tensor(window, device=self.device)
            obs, next_obs = frames[:, :-1].reshape(shape), frames[:, 1:].reshape(shape)
        else:  # VecNormalize works on arrays
            obs = self.to_torch(np.asarray(self._normalize_obs(window[:, :-1].reshape(shape), env)))
            next_obs = self.to_torch(np.asarray(self._normalize_obs(window[:, 1:].reshape(shape), env)))
        return ReplayBufferSamples(obs, actions, next_obs, dones, rewards)


class FrameStackDynaReplayBuffer(FrameStackReplayBuffer, DynaReplayBuffer):
    """
    ``FrameStackReplayBuffer`` for planning: real frames stored once, imagined transitions in their own
    ``ImaginedBuffer`` (full stacks: they are not chains of real frames), mixed into every batch as
    ``imagined_batch_fraction`` says.

    :param imagined_buffer_size: transitions the imagined buffer keeps
    :param imagined_batch_fraction: the imagined share of every sampled batch, or ``"proportional"`` (see
        ``DynaReplayBuffer``)
    (the other parameters are ``FrameStackReplayBuffer``'s)
    """

    def __init__(
        self, *args: Any, imagined_buffer_size: int = 10_000, imagined_batch_fraction: float | str = "proportional", **kwargs: Any
    ) -> None:
        FrameStackReplayBuffer.__init__(self, *args, **kwargs)
        self.imagined = np.zeros(self.buffer_size, dtype=bool)  # no real row is ever imagined here
        self.sampled_rows = self.sampled_imagined_rows = 0
        self.use_imagined_buffer(imagined_buffer_size, imagined_batch_fraction)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:  # type: ignore[override]
        self.sampled_rows += len(batch_inds)  # real rows; DynaReplayBuffer.sample counts the imagined ones
        return FrameStackReplayBuffer._get_samples(self, batch_inds, env)


def default_replay_buffer(
    space: spaces.Space | None,
    frame_stack: int,
    stacked_by_vec_env: bool,
    planning: bool,
    imagined_apart: bool,
    optimize_memory_usage: bool,
    n_steps: int,
) -> tuple[type[ReplayBuffer] | None, int]:
    """
    DynaDQN's replay buffer when none is given, and the ``n_stack`` a frame-once buffer needs (0 for the others).
    Image observations that a ``VecFrameStack`` stacks get frame-once storage (7 KB instead of 56 KB per Atari
    transition), with planning when imagined transitions are kept apart (``imagined_apart``); imagined rows that
    share the buffer (the paper's) need full stacks, as does ``optimize_memory_usage``; n-step returns keep SB3's own
    n-step buffer. Without a space (``load`` builds the model before it has one) the saved choice is restored later.
    """
    if space is None:
        return (DynaReplayBuffer if planning else None), 0
    frame_once = (
        stacked_by_vec_env
        and frame_stack > 1
        and isinstance(space, spaces.Box)
        and len(space.shape) == 3
        and space.shape[0] % frame_stack == 0
        and not optimize_memory_usage
        and n_steps == 1
    )
    if not planning:
        return (FrameStackReplayBuffer, frame_stack) if frame_once else (None, 0)
    if frame_once and imagined_apart:
        return FrameStackDynaReplayBuffer, frame_stack
    return DynaReplayBuffer, 0


def stored_transition(buffer: ReplayBuffer, row: int) -> tuple[np.ndarray, np.ndarray]:
    """The observations and next observations of ``row``, ``(n_envs, *obs_shape)``, in any of the three layouts."""
    if isinstance(buffer, FrameStackReplayBuffer):  # rebuilt from the frames stored once
        return buffer.stored_row(row)
    if buffer.optimize_memory_usage:  # the next observation sits in the following row until the next step
        return buffer.observations[row], buffer.observations[(row + 1) % buffer.buffer_size]
    return buffer.observations[row], buffer.next_observations[row]
