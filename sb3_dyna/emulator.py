"""
Planning with the real environment: the emulator restored to a recorded state takes the imagined steps.

Two uses, both against the same planner as the learned model:

- the perfect-model ceiling (``DynaDQN(planning_model="emulator")``): how much Dyna planning can buy at a
  budget when the model makes no error at all;
- ground truth for the validator (``ground_truth_acceptance`` / ``ground_truth_metrics``): the emulator steps in
  lockstep with the learned model, and each predicted frame is judged against the emulator's.

A snapshot is taken of every real state that enters the recent buffer (the state of each environment when its
current observation was produced), as the bytes of a pickle, so its memory is exactly what it costs.
MinAtar and ALE Atari (behind SB3's ``AtariWrapper``) are supported; a user with another resettable simulator
subclasses ``Emulator`` and passes it as ``emulator_class``.
"""

import pickle
import warnings
from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize, is_vecenv_wrapped


class EmulatorStep(NamedTuple):
    """One step of a batch of emulator states."""

    frames: np.ndarray  # (n, *frame_shape), storage dtype: the newest frame of each next observation
    rewards: np.ndarray  # (n,), float32, the environment's own (unclipped) rewards, as real replay rows hold them
    terminated: np.ndarray  # (n,), bool: the episode ended by the game's rules (not a time limit)


class Emulator(ABC):
    """
    A resettable simulator of each sub-environment of a VecEnv.

    :param env: the training environment (its sub-environments are read, never stepped)
    """

    def __init__(self, env: VecEnv) -> None:
        self.env = env

    @abstractmethod
    def snapshot(self, env_index: int) -> bytes:
        """The state of sub-environment ``env_index`` now, i.e. the state that produced its current observation."""

    @abstractmethod
    def restore(self, snapshot: bytes) -> Any:
        """A private, steppable copy of the state in ``snapshot`` (stepping it never changes the snapshot)."""

    @abstractmethod
    def step(self, states: list[Any], actions: np.ndarray) -> EmulatorStep:
        """Advance each restored state by its action, in place."""

    def capture(self, state: Any) -> bytes:
        """A snapshot of a restored state as it is now (``restore`` gives it back)."""
        raise NotImplementedError(f"{type(self).__name__} cannot snapshot a restored state")

    def redraw(self, snapshot: bytes, seed: int) -> Any:
        """
        A steppable copy of ``snapshot`` whose future random numbers are drawn afresh from ``seed``: one more draw of
        what the game can do from that state (``ValidityJudge``). An emulator whose randomness cannot be redrawn
        raises ``NotImplementedError``; its validity is then exactness.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot redraw the random numbers of a state")

    def alike(self, state: Any, reward: float, frame: np.ndarray) -> tuple[bool, Any]:
        """
        For a step whose outcomes are too many to sample (``ValidityJudge``): ``state`` is the game after one drawn
        step that gave ``reward``. Returns ``(known, outcome)``: ``known`` when the emulator knows that step's
        outcomes without drawing (then every draw of it has the same ones, and drawing more adds nothing);
        ``outcome`` is ``state`` set (in place) to the outcome whose frame is ``frame``, or None where ``frame``
        is not one of them. The default knows no such step: ``(False, None)``, and the judge goes on drawing.
        """
        return False, None


def _dummy_vec_env(env: VecEnv, setting: str) -> DummyVecEnv:
    base = env.unwrapped
    if not isinstance(base, DummyVecEnv):
        raise TypeError(
            f"{setting} needs the environments in this process to copy their state: wrap them in a DummyVecEnv "
            f"(make_minatar_env does), got {type(base).__name__}"
        )
    return base


class MinAtarEmulator(Emulator):
    """
    MinAtar's ``Environment`` pickles whole, its NumPy RandomState included, so a restored copy stepped with the
    same actions gives the same frames, rewards and terminals as the original would (MinAtar's own sticky
    actions and spawns included). Frames are channel-first uint8, as ``MinAtarWrapper`` gives them.
    A snapshot of Breakout takes about 6.7 KB.

    :param env: a VecEnv of MinAtar environments (``make_minatar_env``)
    """

    def __init__(self, env: VecEnv) -> None:
        super().__init__(env)
        self.games: list[Any] = [sub_env.unwrapped for sub_env in _dummy_vec_env(env, "planning with the emulator").envs]
        if not all(hasattr(game, "game") and hasattr(game, "action_set") for game in self.games):
            raise TypeError("MinAtarEmulator needs MinAtar environments (minatar.gym.BaseEnv inside each sub-environment)")
        self.action_set = np.asarray(self.games[0].action_set)
        height, width, channels = self.games[0].game.state_shape()
        self.frame_shape = (channels, height, width)  # channel-first, as MinAtarWrapper gives frames
        self._redrawable: tuple[bytes, bytes] | None = None  # the last capture, and its game without the generator

    @property
    def channel_names(self) -> list[str]:
        """What each frame channel shows (the game's object kinds, e.g. Asterix: player, enemy, trail, gold)."""
        channels: dict[str, int] = self.games[0].game.env.channels
        return sorted(channels, key=channels.__getitem__)

    def snapshot(self, env_index: int) -> bytes:
        return pickle.dumps(self.games[env_index].game, protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, snapshot: bytes) -> Any:
        return pickle.loads(snapshot)

    def capture(self, state: Any) -> bytes:
        snapshot = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        # the generator is 95% of a snapshot and of the time to load one (a NumPy RandomState, 624 words), and a
        # redraw replaces it: keep the game without it for the redraws of this snapshot (ValidityJudge draws up to
        # 64 from each), which then load in about 1/100 of the time (Asterix: 7 against 700-1,000 us)
        self._redrawable = (snapshot, _without_generator(state))
        return snapshot

    def redraw(self, snapshot: bytes, seed: int) -> Any:
        redrawable = self._redrawable
        if redrawable is None or redrawable[0] is not snapshot:  # not the last capture: strip it here
            redrawable = self._redrawable = (snapshot, _without_generator(pickle.loads(snapshot)))
        game = pickle.loads(redrawable[1])
        # the sticky-action draw and the game's spawns share one RandomState (Environment.seed sets both); PCG64
        # seeds in 14 us where the legacy MT19937 takes 150-230 us, and RandomState's methods draw the same way
        game.random = np.random.RandomState(np.random.PCG64(seed))
        game.env.random = game.random
        return game

    def alike(self, state: Any, reward: float, frame: np.ndarray) -> tuple[bool, Any]:
        # Freeway's rewarded step is the one MinAtar step with more outcomes than 64 draws cover
        if reward == 1.0 and state.env_name == "freeway":
            return True, freeway_scoring_outcome(state, frame)
        return False, None

    def step(self, states: list[Any], actions: np.ndarray) -> EmulatorStep:
        rewards = np.zeros(len(states), dtype=np.float32)
        terminated = np.zeros(len(states), dtype=bool)
        frames = np.zeros((len(states), *self.frame_shape), dtype=np.uint8)
        for i, (game, action) in enumerate(zip(states, self.action_set[actions], strict=True)):
            rewards[i], terminated[i] = game.act(int(action))
            frames[i] = game.state().transpose(2, 0, 1)  # written in place: the judge steps one game at a time
        return EmulatorStep(frames, rewards, terminated)


def freeway_scoring_outcome(game: Any, frame: np.ndarray) -> Any | None:
    """
    Freeway's rewarded step redraws every car's speed (1-5) and direction (left or right) and moves none of them
    (MinAtar's ``freeway.py``: ``_randomize_cars`` sets each car's countdown to its new speed, which the same step
    then counts down by one; the chicken is back on row 9, where no car drives): 10^8 equally likely frames, which
    differ only in each car's trail cell (which of the five speed channels, on which side of the car). So the
    step's support is known without drawing: ``frame`` is one of its outcomes when giving each car the speed and
    direction its trail in ``frame`` shows reproduces ``frame`` whole (chicken back at the bottom, every car where
    it was, nothing else on).

    :param game: a MinAtar ``Environment`` of Freeway just after a rewarded step
    :param frame: a frame, channel-first
    :return: ``game`` set to the outcome showing ``frame`` (in place), or None where ``frame`` is not one of them
    """
    env, frame = game.env, np.asarray(frame)
    speed_channels = [env.channels[f"speed{speed}"] for speed in range(1, 6)]
    trails = frame[speed_channels] != 0  # (speed, row, column); values other than 0 and 1 fail the final compare
    width, cars = frame.shape[-1], []
    for x, row, _, _ in env.cars:
        speeds, columns = np.nonzero(trails[:, row])
        if len(columns) != 1:
            return None
        if columns[0] == (x - 1) % width:  # the trail is behind the car: a car moving right has it on its left
            direction = 1
        elif columns[0] == (x + 1) % width:
            direction = -1
        else:
            return None
        speed = int(speeds[0]) + 1
        cars.append([x, row, speed - 1, direction * speed])
    before, env.cars = env.cars, cars
    if np.array_equal(env.state().transpose(2, 0, 1), frame):  # by value, as the judge compares frames
        return game
    env.cars = before
    return None


def _without_generator(game: Any) -> bytes:
    """A MinAtar ``Environment`` pickled without its RandomState (``MinAtarEmulator.redraw`` gives it a fresh one)."""
    generators = game.random, game.env.random  # one object once seeded (Environment.seed), two before
    game.random = game.env.random = None
    try:
        return pickle.dumps(game, protocol=pickle.HIGHEST_PROTOCOL)
    finally:
        game.random, game.env.random = generators


class ClassicControlEmulator(Emulator):
    """
    Gymnasium's classic-control environments with discrete actions (CartPole, Acrobot, MountainCar): the unwrapped
    environment pickles whole (its state and generator), so a restored copy steps as the original would. Their
    dynamics draw no random numbers after the reset, so there is nothing to redraw: validity is equality with the
    copy's step within the vector tolerance (``FrameSpec.frames_match``). The time limit is a wrapper outside the
    copy: a copy never truncates, and a truncation is never a termination. Only unwrapped observations and actions
    fit (a wrapper that changes either would make the copy's frames differ from the agent's). A CartPole snapshot
    takes about 0.5 KB.

    :param env: a VecEnv of classic-control environments in this process (a DummyVecEnv)
    """

    def __init__(self, env: VecEnv) -> None:
        super().__init__(env)
        self.games = [sub_env.unwrapped for sub_env in _dummy_vec_env(env, "planning with the emulator").envs]

    @staticmethod
    def fits(sub_env: gym.Env) -> bool:
        """A classic-control game whose actions are discrete and whose observations and actions are not wrapped."""
        game = sub_env.unwrapped
        return (
            type(game).__module__.startswith("gymnasium.envs.classic_control")
            and isinstance(game.action_space, gym.spaces.Discrete)
            and sub_env.observation_space == game.observation_space
            and sub_env.action_space == game.action_space
        )

    def snapshot(self, env_index: int) -> bytes:
        return pickle.dumps(self.games[env_index], protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, snapshot: bytes) -> Any:
        return pickle.loads(snapshot)

    def step(self, states: list[Any], actions: np.ndarray) -> EmulatorStep:
        with warnings.catch_warnings():
            # the truth steps on beside a model rollout that missed a real termination; past it nothing is compared
            warnings.filterwarnings("ignore", message=".*already returned terminated = True")
            steps = [game.step(int(action)) for game, action in zip(states, actions, strict=True)]
        shape = tuple(self.games[0].observation_space.shape or ())
        frames = np.stack([np.asarray(out[0], dtype=np.float32) for out in steps]) if steps else np.zeros((0, *shape), np.float32)
        rewards = np.array([out[1] for out in steps], dtype=np.float32)
        terminated = np.array([out[2] for out in steps], dtype=bool)
        return EmulatorStep(frames, rewards, terminated)


def _find_wrapper(env: gym.Env, name: str) -> gym.Env | None:
    while True:
        if type(env).__name__ == name:
            return env
        if not hasattr(env, "env"):
            return None
        env = env.env


class AtariEmulator(Emulator):
    """
    ALE games behind SB3's ``AtariWrapper``: ``cloneState``/``restoreState`` (with the emulator's RNG) restore the
    console, and the wrapper's own steps are redone here: the action repeated ``frame_skip`` times, rewards summed
    and clipped to their sign, the last two screens max-pooled, grey, resized to 84 x 84 (``WarpFrame``), a lost
    life a termination (``EpisodicLifeEnv``, whose life count is part of the snapshot). Planning steps the first
    sub-environment's console and puts its live state back afterwards, so training goes on exactly as it would
    have. Where a game ends inside the frame skip, ``MaxAndSkipEnv`` pools a stale screen buffer: that terminal
    frame may differ from the real one. A snapshot takes about 14 KB.

    :param env: a VecEnv of ``AtariWrapper`` environments (``make_atari_vec_env``)
    """

    def __init__(self, env: VecEnv) -> None:
        super().__init__(env)
        import cv2

        self._cv2 = cv2
        sub_envs = _dummy_vec_env(env, "planning with the emulator").envs
        self.ales = [sub_env.unwrapped.ale for sub_env in sub_envs]  # type: ignore[attr-defined]
        self.lives = [_find_wrapper(sub_env, "EpisodicLifeEnv") for sub_env in sub_envs]
        skip = _find_wrapper(sub_envs[0], "MaxAndSkipEnv")
        warp = _find_wrapper(sub_envs[0], "WarpFrame")
        if skip is None or warp is None or sub_envs[0].unwrapped._frameskip != 1:  # type: ignore[attr-defined]
            raise TypeError("AtariEmulator needs SB3's AtariWrapper over a *NoFrameskip-v4 environment (make_atari_vec_env)")
        self.frame_skip, self.size = skip._skip, (warp.width, warp.height)  # type: ignore[attr-defined]
        self.clip_reward = _find_wrapper(sub_envs[0], "ClipRewardEnv") is not None
        self.action_set = sub_envs[0].unwrapped._action_set  # type: ignore[attr-defined]

    def snapshot(self, env_index: int) -> bytes:
        lives = self.lives[env_index].lives if self.lives[env_index] is not None else 0  # type: ignore[union-attr]
        return pickle.dumps((self.ales[env_index].cloneState(include_rng=True), lives), protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, snapshot: bytes) -> Any:
        return list(pickle.loads(snapshot))  # [console state, lives], advanced in place by step()

    def step(self, states: list[Any], actions: np.ndarray) -> EmulatorStep:
        ale, cv2 = self.ales[0], self._cv2
        live = ale.cloneState(include_rng=True)
        frames = np.zeros((len(states), 1, self.size[1], self.size[0]), dtype=np.uint8)
        rewards = np.zeros(len(states), dtype=np.float32)
        terminated = np.zeros(len(states), dtype=bool)
        try:
            for i, (state, action) in enumerate(zip(states, actions, strict=True)):
                ale.restoreState(state[0])
                screens, total = [], 0.0
                for k in range(self.frame_skip):
                    total += ale.act(self.action_set[int(action)], 1.0)
                    if k >= self.frame_skip - 2:
                        screens.append(ale.getScreenRGB())
                    if ale.game_over(with_truncation=False) or ale.game_truncated():
                        break
                pooled = np.max(np.stack(screens), axis=0) if screens else ale.getScreenRGB()
                grey = cv2.cvtColor(pooled, cv2.COLOR_RGB2GRAY)
                frames[i, 0] = cv2.resize(grey, self.size, interpolation=cv2.INTER_AREA)
                lives = ale.lives()
                terminated[i] = ale.game_over(with_truncation=False) or (self.lives[0] is not None and 0 < lives < state[1])
                rewards[i] = np.sign(total) if self.clip_reward else total
                state[0], state[1] = ale.cloneState(include_rng=True), lives
        finally:
            ale.restoreState(live)  # the training environment's console, exactly as it was
        return EmulatorStep(frames, rewards, terminated)


def make_emulator(env: VecEnv, emulator_class: type[Emulator] | None = None) -> Emulator:
    """
    The emulator of ``env``: ``emulator_class(env)`` when given, else the one that fits the environment.

    :raises TypeError: naming what to do when no emulator fits
    """
    if emulator_class is not None:
        return emulator_class(env)
    if is_vecenv_wrapped(env, VecNormalize):
        raise TypeError(
            "an emulator reproduces the raw observations, but VecNormalize normalises what the agent sees: planning with "
            "the emulator and ground truth need the environment without VecNormalize"
        )
    base = _dummy_vec_env(env, "planning_model='emulator' (or ground_truth_acceptance / ground_truth_metrics)")
    if all(hasattr(sub_env.unwrapped, "game") and hasattr(sub_env.unwrapped, "action_set") for sub_env in base.envs):
        return MinAtarEmulator(env)
    if all(hasattr(sub_env.unwrapped, "ale") for sub_env in base.envs):
        return AtariEmulator(env)
    if all(ClassicControlEmulator.fits(sub_env) for sub_env in base.envs):
        return ClassicControlEmulator(env)
    raise TypeError(
        f"no emulator is known for {type(base.envs[0].unwrapped).__name__}: planning_model='emulator', "
        "ground_truth_acceptance and ground_truth_metrics work on MinAtar, ALE Atari and classic control; for another "
        "resettable simulator "
        "pass emulator_class=<a subclass of sb3_dyna.emulator.Emulator>"
    )
