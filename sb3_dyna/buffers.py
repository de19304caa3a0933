"""
The buffers of paper 2.2:

- ``DynaReplayBuffer``: SB3's replay buffer holding real experience plus accepted imagined transitions; it feeds
  the Q-learning. With an ``ImaginedBuffer`` attached (DynaDQN's default) imagined transitions live apart and each
  batch mixes them in; without one they share the circular buffer, marked, as in the paper.
- ``RecentRealBuffer``: the most recent real transitions (frames, actions, rewards, episode boundaries, and with
  an emulator the emulator state of each start observation); it trains the environment model and the validator
  and provides planning start states.
"""

import warnings
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dyna.frames import FrameSpec


class ImaginedBuffer:
    """
    Accepted imagined transitions kept apart from real experience: a short-lived circular store of ``capacity``
    transitions (the newest replace the oldest), so imagined data never pushes real rows out of the replay buffer.

    :param capacity: transitions kept
    :param obs_shape: the observation shape, as the replay buffer stores it
    :param obs_dtype: the replay buffer's observation dtype
    :param action_dim: the replay buffer's action dimension
    """

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], obs_dtype: np.dtype, action_dim: int) -> None:
        self.capacity = capacity
        self.observations = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.next_observations = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.actions = np.zeros((capacity, action_dim), dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.dones = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def add(self, obs: np.ndarray, next_obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, dones: np.ndarray | None) -> int:
        """Store a batch (the newest ``capacity`` of it when it is larger); returns how many were stored."""
        n = min(len(obs), self.capacity)
        if n == 0:
            return 0
        take = slice(len(obs) - n, len(obs))
        rows = (self.pos + np.arange(n)) % self.capacity
        self.observations[rows] = obs[take]
        self.next_observations[rows] = next_obs[take]
        self.actions[rows] = np.asarray(actions[take]).reshape(n, -1)
        self.rewards[rows] = rewards[take]
        self.dones[rows] = 0.0 if dones is None else np.asarray(dones[take], dtype=np.float32)
        self.pos = (self.pos + n) % self.capacity
        self.count = min(self.count + n, self.capacity)
        return n


class StoredImagined(NamedTuple):
    """Every imagined transition a replay buffer holds, whichever layout it uses (in storage order)."""

    obs: np.ndarray  # (N, *obs_shape)
    next_obs: np.ndarray
    actions: np.ndarray  # (N, action_dim)
    rewards: np.ndarray  # (N,)
    dones: np.ndarray  # (N,)


class DynaReplayBuffer(ReplayBuffer):
    """
    A ``ReplayBuffer`` that also accepts batches of imagined transitions (``add_imagined``).

    Until ``use_imagined_buffer`` is called imagined transitions share the circular buffer with real ones (the
    paper's Dyna-Q buffer): they fill whole rows of ``n_envs`` cells, so the imagined mark is kept per row, and they
    push out the oldest real rows. After it they live in an ``ImaginedBuffer`` of their own, and every sampled batch
    holds either a set fraction of them (MBPO's real ratio) or, ``"proportional"``, the share they have among all
    stored transitions (each stored transition equally likely, as in the shared buffer, without pushing out real
    ones; the imagined buffer's capacity caps that share). ``optimize_memory_usage`` (each next observation stored
    in the following row) works only apart: a shared imagined row would overwrite the next observation of the real
    row before it.

    :param buffer_size: max number of rows (each of ``n_envs`` transitions)
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: SB3's memory-efficient layout (needs imagined transitions kept apart)
    :param handle_timeout_termination: handle timeout termination separately (see ``ReplayBuffer``)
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
    ) -> None:
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, optimize_memory_usage, handle_timeout_termination)
        self.imagined = np.zeros(self.buffer_size, dtype=bool)
        self.imagined_store: ImaginedBuffer | None = None
        self.imagined_batch_fraction: float | str = 0.0
        self.sampled_rows = 0
        self.sampled_imagined_rows = 0

    def use_imagined_buffer(self, capacity: int, batch_fraction: float | str) -> None:
        """
        Keep imagined transitions apart, in an ``ImaginedBuffer`` of ``capacity``, and make ``batch_fraction`` of
        every sampled batch imagined (rounded; real rows only while it is empty), or with ``"proportional"`` a
        binomial draw at their share of the stored transitions.
        """
        self.imagined_store = ImaginedBuffer(capacity, self.obs_shape, np.dtype(self.observation_space.dtype), self.action_dim)
        self.imagined_batch_fraction = batch_fraction

    def add(self, obs, next_obs, action, reward, done, infos) -> None:  # type: ignore[override]
        self.imagined[self.pos] = False
        super().add(obs, next_obs, action, reward, done, infos)

    def add_imagined(
        self, obs: np.ndarray, next_obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, dones: np.ndarray | None = None
    ) -> int:
        """
        Insert a batch of imagined transitions with one slice write, wrapping around the circular buffer.
        Whole rows of ``n_envs`` transitions are written; the last ``len(obs) % n_envs`` transitions are dropped.

        :param obs: observations, ``(N, *obs_shape)`` in the buffer's dtype
        :param next_obs: next observations, ``(N, *obs_shape)``
        :param actions: actions, ``(N,)``
        :param rewards: predicted clipped rewards (the emulator's own rewards when it plans), ``(N,)``
        :param dones: terminations, ``(N,)``; None: none (the learned model predicts no termination)
        :return: the number of transitions inserted
        """
        if self.imagined_store is not None:
            return self.imagined_store.add(obs, next_obs, actions, rewards, dones)
        if self.optimize_memory_usage:
            raise ValueError(
                "imagined rows in an optimize_memory_usage buffer would overwrite next observations: call use_imagined_buffer first"
            )
        n_rows = len(obs) // self.n_envs
        if n_rows == 0:
            return 0
        count = n_rows * self.n_envs
        if n_rows > self.buffer_size:  # more than fits: keep the newest
            obs, next_obs = obs[count - self.buffer_size * self.n_envs : count], next_obs[count - self.buffer_size * self.n_envs : count]
            actions, rewards = (
                actions[count - self.buffer_size * self.n_envs : count],
                rewards[count - self.buffer_size * self.n_envs : count],
            )
            dones = None if dones is None else dones[count - self.buffer_size * self.n_envs : count]
            n_rows, count = self.buffer_size, self.buffer_size * self.n_envs
        rows = (self.pos + np.arange(n_rows)) % self.buffer_size
        shape = (n_rows, self.n_envs)
        self.observations[rows] = obs[:count].reshape(*shape, *self.obs_shape)
        self.next_observations[rows] = next_obs[:count].reshape(*shape, *self.obs_shape)
        self.actions[rows] = actions[:count].reshape(*shape, self.action_dim)
        self.rewards[rows] = rewards[:count].reshape(shape)
        self.dones[rows] = 0.0 if dones is None else np.asarray(dones[:count], dtype=np.float32).reshape(shape)
        if self.handle_timeout_termination:
            self.timeouts[rows] = 0.0
        self.imagined[rows] = True
        self.full = self.full or self.pos + n_rows >= self.buffer_size
        self.pos = (self.pos + n_rows) % self.buffer_size
        return count

    def add_imagined_round(self, imagined: Any) -> tuple[int, np.ndarray]:
        """
        Store a planning round's ``ImaginedTransitions``, leaving out the rows that are not finite (a diverging model's).

        :return: how many were stored, and which of the round's rows were finite
        """
        finite = np.isfinite(imagined.rewards)
        if imagined.next_obs.dtype.kind == "f":
            finite &= np.isfinite(imagined.next_obs.reshape(len(finite), -1 if len(finite) else 0)).all(axis=1)
        rows = (imagined.obs[finite], imagined.next_obs[finite], imagined.actions[finite], imagined.rewards[finite], imagined.dones[finite])
        return self.add_imagined(*rows), finite

    def stored_imagined(self) -> StoredImagined:
        """
        The imagined transitions held now: the imagined buffer's (views of its arrays: read, do not write), or copies
        of the marked rows of the shared buffer.
        """
        store = self.imagined_store
        if store is not None:
            n = len(store)
            return StoredImagined(
                store.observations[:n], store.next_observations[:n], store.actions[:n], store.rewards[:n], store.dones[:n]
            )
        rows = np.flatnonzero(self.imagined[: self.size()])

        def cells(array: np.ndarray, *shape: int) -> np.ndarray:  # rows of n_envs transitions, one per transition
            return array[rows].reshape(len(rows) * self.n_envs, *shape)

        return StoredImagined(
            cells(self.observations, *self.obs_shape),
            cells(self.next_observations, *self.obs_shape),
            cells(self.actions, self.action_dim),
            cells(self.rewards),
            cells(self.dones),
        )

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """A batch of real rows, plus ``imagined_batch_fraction`` of imagined ones when they are kept apart."""
        store = self.imagined_store
        if store is None or not len(store):
            n_imagined = 0
        elif self.imagined_batch_fraction == "proportional":  # uniform over every stored transition
            n_imagined = np.random.binomial(batch_size, len(store) / (len(store) + self.size() * self.n_envs))
        else:
            n_imagined = round(batch_size * float(self.imagined_batch_fraction))
        if n_imagined == 0:
            return super().sample(batch_size, env)
        assert store is not None
        real = super().sample(batch_size - n_imagined, env) if n_imagined < batch_size else None
        rows = np.random.randint(0, len(store), size=n_imagined)  # type: ignore[arg-type]  # SB3 samples with np.random too
        imagined = ReplayBufferSamples(
            *(
                self.to_torch(np.asarray(column))
                for column in (
                    self._normalize_obs(store.observations[rows], env),
                    store.actions[rows],
                    self._normalize_obs(store.next_observations[rows], env),
                    store.dones[rows].reshape(-1, 1),
                    self._normalize_reward(store.rewards[rows].reshape(-1, 1), env),
                )
            )
        )
        self.sampled_rows += n_imagined
        self.sampled_imagined_rows += n_imagined
        if real is None:
            return imagined
        return ReplayBufferSamples(*(th.cat([a, b]) for a, b in zip(real[:5], imagined[:5], strict=True)))

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None):  # type: ignore[override]
        self.sampled_rows += len(batch_inds)
        self.sampled_imagined_rows += int(self.imagined[batch_inds].sum())
        return super()._get_samples(batch_inds, env)

    def pop_imagined_fraction(self) -> float | None:
        """The imagined share of the transitions sampled since the last call (None if nothing was sampled)."""
        if self.sampled_rows == 0:
            return None
        fraction = self.sampled_imagined_rows / self.sampled_rows
        self.sampled_rows = self.sampled_imagined_rows = 0
        return fraction


class Windows(NamedTuple):
    """``length`` consecutive real transitions of one episode, from start observation ``obs``."""

    obs: np.ndarray  # (B, *obs_shape), storage dtype
    reward_history: np.ndarray  # (B, n_stack - 1), clipped rewards of the transitions inside the start stack
    previous_actions: np.ndarray  # (B,), the action taken before the start state (for sticky actions)
    actions: np.ndarray  # (B, length)
    rewards: np.ndarray  # (B, length), clipped to [-1, 1]
    next_frames: np.ndarray  # (B, length, *frame_shape), storage dtype
    terminations: np.ndarray  # (B, length), the transition ended the episode (not by a time limit)
    # what a model with memory asks for (``WorldModel.context_frames``), None otherwise:
    history: np.ndarray | None = None  # (B, n, *frame_shape), the n frames before the start's newest, oldest first,
    # from the same episode (at its start the earliest frame repeats)
    episode_steps: np.ndarray | None = None  # (B,), real steps since the episode began, at the start observation

    def to(self, device: th.device | str) -> "Windows":
        """The same windows as tensors on ``device`` (absent fields stay None)."""
        tensors = {k: th.as_tensor(v, device=device) for k, v in self._asdict().items() if v is not None}
        return self._replace(**tensors)  # type: ignore[arg-type]  # the same layout, torch instead of numpy


class RecentRealBuffer:
    """
    A circular buffer of the most recent real transitions, laid out ``(capacity, n_envs)`` like SB3's.

    Each row keeps the observation, the action, the reward, the newest frame of the next observation
    (the terminal one at an episode end), whether the episode terminated there, an episode id and the global step, so windows of consecutive
    transitions can be sampled without ever straddling an episode boundary or the write position.

    :param buffer_size: total number of transitions kept (split over ``n_envs``)
    :param spec: the frame layout
    :param n_envs: number of parallel environments
    :param keep_snapshots: also keep, per row, the emulator snapshot of the start observation (``add(snapshots=)``)
    """

    HELD_OUT_EVERY = 10  # every 10th real step is held out of the validator's training (``subset="held_out"``)

    def __init__(self, buffer_size: int, spec: FrameSpec, n_envs: int, keep_snapshots: bool = False) -> None:
        self.capacity = max(buffer_size // n_envs, 1)
        self.n_envs = n_envs
        self.spec = spec
        history = max(spec.n_stack - 1, 0)
        dtype = np.int64 if spec.kind == "discrete" else spec.dtype
        self.obs = np.zeros((self.capacity, n_envs, *spec.obs_shape), dtype=dtype)
        self.next_frames = np.zeros((self.capacity, n_envs, *spec.frame_shape), dtype=dtype)
        self.actions = np.zeros((self.capacity, n_envs), dtype=np.int64)
        self.rewards = np.zeros((self.capacity, n_envs), dtype=np.float32)
        self.terminations = np.zeros((self.capacity, n_envs), dtype=bool)
        self.reward_history = np.zeros((self.capacity, n_envs, history), dtype=np.float32)
        self.previous_actions = np.zeros((self.capacity, n_envs), dtype=np.int64)
        self.episode_ids = np.zeros((self.capacity, n_envs), dtype=np.int64)
        self.steps = np.full((self.capacity, n_envs), -1, dtype=np.int64)  # -1: never written
        self.episode_steps = np.zeros((self.capacity, n_envs), dtype=np.int64)  # steps since the episode began
        self.snapshots = np.empty((self.capacity, n_envs), dtype=object) if keep_snapshots else None
        # running per-env state of the episode being recorded
        self._episode = np.arange(n_envs, dtype=np.int64)
        self._history = np.zeros((n_envs, history), dtype=np.float32)
        self._previous = np.zeros(n_envs, dtype=np.int64)
        self._step = 0
        self._episode_step = np.zeros(n_envs, dtype=np.int64)
        self.pos = 0
        self._warned_reward_scale = False  # rewards outside [-1, 1] are clipped here: said once

    def __len__(self) -> int:
        return int((self.steps[:, 0] >= 0).sum()) * self.n_envs

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        snapshots: list[bytes] | None = None,
        terminations: np.ndarray | None = None,
    ) -> None:
        """
        Record one vectorised step (``n_envs`` transitions).

        :param obs: observations, ``(n_envs, *obs_shape)``
        :param next_obs: next observations (terminal ones at episode ends), ``(n_envs, *obs_shape)``
        :param actions: actions, ``(n_envs,)``
        :param rewards: rewards, ``(n_envs,)``
        :param dones: episode ends (termination or truncation), ``(n_envs,)``
        :param snapshots: the emulator states that produced ``obs``, one per env (only with ``keep_snapshots``)
        :param terminations: which of the ``dones`` are terminations rather than time-limit truncations,
            ``(n_envs,)``; None counts every done as a termination
        """
        raw = np.asarray(rewards, dtype=np.float32).reshape(-1)
        if not getattr(self, "_warned_reward_scale", False) and raw.size and np.abs(raw).max() > 1.0:  # (older pickles lack it)
            self._warned_reward_scale = True
            warnings.warn(
                f"DynaDQN: a real reward of {float(np.abs(raw).max()):g} reached the replay buffer, but the model "
                "predicts clipped rewards in [-1, 1]: imagined rows are on another scale than real ones. "
                "Clip rewards in the environment (AtariWrapper does, as does gymnasium.wrappers.ClipReward).",
                stacklevel=3,
            )
        clipped = np.clip(raw, -1.0, 1.0)
        actions = np.asarray(actions).reshape(-1)
        dones = np.asarray(dones, dtype=bool).reshape(-1)
        terminations = dones if terminations is None else np.asarray(terminations, dtype=bool).reshape(-1) & dones
        p = self.pos
        self.obs[p] = np.asarray(obs).reshape(self.n_envs, *self.spec.obs_shape)
        self.next_frames[p] = self.spec.newest(np.asarray(next_obs).reshape(self.n_envs, *self.spec.obs_shape))
        self.actions[p] = actions
        self.rewards[p] = clipped
        self.terminations[p] = terminations
        self.reward_history[p] = self._history
        self.previous_actions[p] = self._previous
        self.episode_ids[p] = self._episode
        self.steps[p] = self._step
        self.episode_steps[p] = self._episode_step
        if self.snapshots is not None:
            self.snapshots[p] = snapshots
        # advance the per-env episode state: the reward joins the history, an episode end resets it
        if self._history.shape[1]:
            self._history = np.concatenate([self._history[:, 1:], clipped[:, None]], axis=1)
        self._previous = actions.copy()
        self._history[dones] = 0.0
        self._previous[dones] = 0
        self._episode[dones] += self.n_envs  # ids stay unique across envs
        self._episode_step += 1
        self._episode_step[dones] = 0
        self._step += 1
        self.pos = (p + 1) % self.capacity

    def end_episodes(self) -> None:
        """
        The episodes being recorded end without a last transition: the environment was reset under them (SB3's
        ``learn`` resets it when it starts afresh or after ``load``). The next rows start new episodes, so no training
        window and no reward history runs from the cut episode into the new one.
        """
        self._episode += self.n_envs
        self._history[:] = 0.0
        self._previous[:] = 0
        self._episode_step[:] = 0

    def fill_with_random_play(self, env, steps: int, rng: np.random.Generator) -> None:
        """
        Record ``steps`` vectorised steps of uniformly random actions in ``env`` (a VecEnv), as DynaDQN records real
        steps: the true last observation of each episode, clipped rewards, time-limit ends kept apart from
        terminations. For training and checking environment models offline.
        """
        obs = env.reset()
        for _ in range(steps):
            actions = rng.integers(env.action_space.n, size=env.num_envs)
            next_obs, rewards, dones, infos = env.step(actions)
            real_next = next_obs.copy()
            for i in np.flatnonzero(dones):
                real_next[i] = infos[i]["terminal_observation"]
            truncated = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
            self.add(obs, real_next, actions, rewards, dones, terminations=dones & ~truncated)  # add() clips the rewards
            obs = next_obs

    def valid_starts(self, length: int, subset: str = "all") -> tuple[np.ndarray, np.ndarray]:
        """
        Rows and envs from which ``length`` consecutive transitions of one episode are stored.

        :param subset: ``"all"``, ``"train"`` (every row but the held-out ones) or ``"held_out"`` (every
            ``HELD_OUT_EVERY``-th real step: frames the validator never trains on, to calibrate its threshold)
        """
        if length > self.capacity:
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        end = (np.arange(self.capacity) + length - 1) % self.capacity
        valid = (
            (self.steps >= 0)
            & (self.steps[end] - self.steps == length - 1)  # contiguous in time, not across the write position
            & (self.episode_ids[end] == self.episode_ids)  # one episode
        )
        if subset != "all":
            held_out = self.steps % self.HELD_OUT_EVERY == self.HELD_OUT_EVERY - 1
            valid &= held_out if subset == "held_out" else ~held_out
        rows, envs = np.nonzero(valid)
        return rows, envs

    def snapshot_bytes(self) -> int:
        """Bytes held by the stored emulator snapshots (0 without them)."""
        if self.snapshots is None:
            return 0
        return sum(len(snapshot) for snapshot in self.snapshots.reshape(-1) if snapshot is not None)

    def sample(
        self,
        batch_size: int,
        length: int,
        rng: np.random.Generator,
        subset: str = "all",
        replace: bool = True,
        context_frames: int | None = None,
    ) -> Windows | None:
        """
        Sample ``batch_size`` windows of ``length`` consecutive transitions.

        :param subset: which rows may start a window (see ``valid_starts``)
        :param replace: with replacement; False gives distinct windows, at most as many as are stored
        :param context_frames: also give each window this many frames before its start and its episode step
            (``Windows.history``, ``Windows.episode_steps``), for a model with memory; None: neither
        :return: the windows, or None when no window of that length is stored yet
        """
        picked = self._pick(batch_size, length, rng, subset, replace)
        return None if picked is None else self._windows(*picked, length, context_frames)

    def sample_starts(
        self, batch_size: int, rng: np.random.Generator, context_frames: int | None = None
    ) -> tuple[Windows, list[bytes] | None] | None:
        """
        Planning start states: one-transition windows and, with ``keep_snapshots``, their emulator snapshots.

        :return: the windows and the snapshots (None without them), or None when the buffer is empty
        """
        picked = self._pick(batch_size, 1, rng)
        if picked is None:
            return None
        snapshots = None if self.snapshots is None else list(self.snapshots[picked])
        return self._windows(*picked, 1, context_frames), snapshots

    def _pick(
        self, batch_size: int, length: int, rng: np.random.Generator, subset: str = "all", replace: bool = True
    ) -> tuple[np.ndarray, np.ndarray] | None:
        rows, envs = self.valid_starts(length, subset)
        if len(rows) == 0:
            return None
        pick = rng.integers(0, len(rows), size=batch_size) if replace else rng.permutation(len(rows))[:batch_size]
        return rows[pick], envs[pick]

    def _windows(self, rows: np.ndarray, envs: np.ndarray, length: int, context_frames: int | None = None) -> Windows:
        span = (rows[:, None] + np.arange(length)) % self.capacity
        history = episode_steps = None
        if context_frames is not None:
            history, episode_steps = self._history_frames(rows, envs, context_frames), self.episode_steps[rows, envs]
        return Windows(
            obs=self.obs[rows, envs],
            reward_history=self.reward_history[rows, envs],
            previous_actions=self.previous_actions[rows, envs],
            actions=self.actions[span, envs[:, None]],
            rewards=self.rewards[span, envs[:, None]],
            next_frames=self.next_frames[span, envs[:, None]],
            terminations=self.terminations[span, envs[:, None]],
            history=history,
            episode_steps=episode_steps,
        )

    def _history_frames(self, rows: np.ndarray, envs: np.ndarray, n: int) -> np.ndarray:
        """The ``n`` frames before each row's newest one, oldest first; before the episode's first row it repeats."""
        frames = [self.spec.newest(self.obs[rows, envs])]
        reach = np.minimum(self.episode_steps[rows, envs], self.capacity - 1)  # rows of this episode still stored
        for back in range(1, n + 1):
            earlier = (rows - back) % self.capacity
            inside = (back <= reach) & (self.steps[earlier, envs] == self.steps[rows, envs] - back)
            frame = self.spec.newest(self.obs[earlier, envs])
            frames.append(np.where(inside.reshape(-1, *[1] * (frame.ndim - 1)), frame, frames[-1]))
        return np.stack(frames[:0:-1], axis=1) if n else np.empty((len(rows), 0, *self.spec.frame_shape), self.obs.dtype)
