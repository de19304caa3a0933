"""DynaDQN: SB3's DQN with a learned environment model, validator-controlled planning and SA-greedy exploration."""

import dataclasses
import inspect
import io
import math
import os
import pathlib
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, unwrap_vec_wrapper
from stable_baselines3.dqn.policies import DQNPolicy

from sb3_dyna.buffers import DynaReplayBuffer, RecentRealBuffer
from sb3_dyna.callbacks import ModelLearningCallback
from sb3_dyna.compat import check_sb3_internals
from sb3_dyna.emulator import Emulator, make_emulator
from sb3_dyna.frame_buffer import FrameStackDynaReplayBuffer, FrameStackReplayBuffer
from sb3_dyna.env_model import MODEL_ARCHS, EnvironmentModel, resolve_arch
from sb3_dyna.frames import FrameSpec
from sb3_dyna.planner import GroundTruthCounts, ImaginedTransitions, Planner, ground_truth_mode
from sb3_dyna.policies import CnnPolicy, MinAtarPolicy, MlpPolicy, MultiInputPolicy
from sb3_dyna.schedules import SAGreedySchedule, curriculum_stage, estimate_total_episodes, next_planning_horizon
from sb3_dyna.trainer import DynamicsTrainer
from sb3_dyna.validator import VALIDATOR_FAKE_TERMS, Validator

SelfDynaDQN = TypeVar("SelfDynaDQN", bound="DynaDQN")

EXPLORATION_STRATEGIES = ("sa_greedy", "linear")
IMAGINED_UPDATE_SCHEDULES = ("spread", "burst")
PLANNING_MODELS = ("learned", "emulator")
VALIDATOR_ACCEPTANCES = ("threshold", "calibrated")
CALIBRATION_FRAMES = 512  # held-out real frames scored per calibration (half set the threshold, half check it)


class DynaDQN(DQN):
    """
    Dyna-Validator (Zhang et al., IJCCC 2023): DQN whose replay buffer also receives imagined transitions.

    A learned action-conditional model of the next frame and reward (Oh et al. 2015) is rolled out up to
    ``planning_horizon`` (K) steps from ``n_rollouts`` (m) recent real states; a GAN-style validator stops
    each rollout at the first frame it judges fake (probability <= ``validator_threshold``, T), and only
    the accepted prefix enters the replay buffer. Exploration follows SA-greedy (eq. 2).

    The paper's three methods come out of this class by switches, under otherwise identical settings:

    - Dyna-Validator: the defaults;
    - Rollout-Dyna-DQN (Holland et al. 2018): ``use_validator=False`` (every rollout runs K steps);
    - DQN: ``planning_horizon=0`` (no model, no planning; SA-greedy or ``exploration_strategy="linear"``).

    Two more switches measure what planning can buy (on MinAtar, ALE Atari, or any simulator given as ``emulator_class``):
    ``planning_model="emulator"`` plans with the real environment restored to each start state (the perfect-model
    ceiling), and ``ground_truth_acceptance=True`` keeps the learned model but accepts its frames while they are
    the emulator's (a perfect validator).

    The DQN parameters are SB3's (see ``stable_baselines3.DQN``); the defaults below that differ from
    SB3's follow the paper (``exploration_final_eps=0.01``) or bound memory on CPU (``buffer_size``).

    :param policy: the policy model to use (MlpPolicy, CnnPolicy, MinAtarPolicy, ...)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of the Q-network (paper: 1e-4)
    :param buffer_size: size of the replay buffer (paper: 500k; at the defaults a full 500k Atari buffer peaked at 5.05 GB
        of resident memory, each frame stored once)
    :param learning_starts: how many steps of the model to collect transitions for before Q-learning starts
    :param batch_size: minibatch size of each Q-learning gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1), 1 for a hard update
    :param gamma: the discount factor (paper: 0.95)
    :param train_freq: update the Q-network every ``train_freq`` real steps
    :param gradient_steps: how many Q-learning gradient steps to do after each rollout
    :param replay_buffer_class: replay buffer class; with planning it must subclass ``DynaReplayBuffer``. None picks
        ``FrameStackReplayBuffer`` (each frame stored once) for image observations a ``VecFrameStack`` stacks, with
        planning too when ``imagined_buffer_size`` keeps imagined transitions apart; else SB3's (or
        ``DynaReplayBuffer`` with planning)
    :param replay_buffer_kwargs: keyword arguments to pass to the replay buffer on creation
    :param optimize_memory_usage: SB3's memory-efficient buffer; with planning it needs ``imagined_buffer_size``
    :param n_steps: n-step returns; only 1 with planning (imagined rows would break the n-step sums)
    :param target_update_interval: update the target network every ``target_update_interval`` environment steps
    :param exploration_fraction: fraction of training over which epsilon decreases (``"linear"`` strategy only)
    :param exploration_initial_eps: initial exploration rate (eps_0 of eq. 2)
    :param exploration_final_eps: final exploration rate (eps_f of eq. 2)
    :param max_grad_norm: the maximum value for the gradient clipping (Q-network, model and validator)
    :param planning_horizon: K, the maximal length of an imagined rollout; 0 disables planning (plain DQN)
    :param adaptive_horizon: choose K per planning round from how deep the previous round's rollouts were accepted
        (``sb3_dyna.schedules.next_planning_horizon``), bounded by ``planning_horizon``, logged as
        ``dyna/planning_horizon``. It needs an acceptance rule (the validator or ground truth): without one every
        rollout runs to the bound
    :param n_rollouts: m, the number of start states of one planning round (paper: 100)
    :param planning_freq: plan every ``planning_freq`` real steps once the model has been trained
    :param planning_model: what takes the imagined steps: ``"learned"`` (the environment model, the method) or
        ``"emulator"`` (the real environment restored to each start state: the perfect-model ceiling; no model
        or validator is trained; planning starts at ``model_learning_starts`` either way, so every rung plans on the
        same schedule). The emulator keeps a snapshot per recent transition (MinAtar: about 6.7 KB, Atari 14.5 KB)
    :param emulator_class: the ``sb3_dyna.emulator.Emulator`` subclass that restores and steps ``env``;
        None picks the one that fits (MinAtar, or ALE Atari behind ``AtariWrapper``, in a ``DummyVecEnv``)
    :param ground_truth_acceptance: with the learned model, accept each predicted frame while it (and every earlier
        one of its rollout) equals the emulator's, instead of asking the validator: a perfect validator. ``True``
        (or ``"frame"``) judges frames, as the validator does; ``"transition"`` also rejects a step whose reward does
        not round to the true clipped reward or whose termination differs from the emulator's (what no frame
        validator sees)
    :param ground_truth_metrics: step the emulator beside the learned model and log the validator's precision and
        recall against it (``dyna/validator_precision``, ``dyna/validator_recall``) and the errors of the
        injected transitions (``dyna/imagined_exact_fraction``, ``dyna/imagined_reward_error``)
    :param use_validator: stop rollouts at the first frame the validator rejects (False: Rollout-Dyna-DQN)
    :param validator_threshold: T: a predicted frame is accepted when D's probability is greater than T (paper: 0.8)
    :param validator_acceptance: ``"threshold"`` accepts above the fixed T (the paper); ``"calibrated"`` sets the
        threshold after each validator round so that ``1 - validator_real_quantile`` of held-out real frames pass
        (every 10th real step is kept out of D's training for this), logged as ``dyna/validator_threshold``
        with the held-out acceptance ``dyna/validator_heldout_real_acc``
    :param validator_real_quantile: q of the calibrated rule: the share of held-out real frames it may reject
    :param validator_fake_term: how eq. (6)'s fake side is averaged: ``"per_fake"`` over the wrong predictions only
        (the more exact the model, the more each wrong one weighs), or ``"mean"`` over the batch, as eq. (6) writes it
    :param validator_horizon: where D's fakes come from. 1: G's one-step predictions from real stacks (paper).
        H > 1: G rolled out H steps along real windows, each imagined frame judged in its imagined context, as
        planning asks D about it, and fake when it or an earlier frame of its rollout is wrong (the same number of
        pairs per batch: ``validator_batch_size / H`` windows of H steps)
    :param sticky_action_prob: probability of repeating the previous action inside a rollout (paper: 0.25)
    :param planning_exploration_floor: rollouts choose at random with probability ``max(exploration_rate, floor)``:
        late in training the live epsilon is small and rollouts mostly repeat what the buffer holds (paper: 0, the
        live epsilon); logged as ``dyna/planning_exploration_rate``
    :param planning_random_first_action: the first action of each rollout is uniformly random, a counterfactual
        of the real agent's choice (no sticky repeat)
    :param imagined_train_freq: one extra Q-learning gradient step per ``imagined_train_freq`` imagined transitions
        injected ("every 4 steps of real and model experience", paper); None: Q-updates follow real steps only
    :param imagined_update_schedule: when those extra updates run: ``"spread"`` evenly over the real steps until the
        next planning round (each ``train()`` call takes its share, so one target network sees no burst), or
        ``"burst"``, all at the first ``train()`` call after the round (how the published paper-settings grid ran)
    :param imagined_buffer_size: imagined transitions live in a separate buffer of that many transitions (the newest
        kept; full stacks, about 0.57 GB for 10k Atari transitions), so the real history stays whole and real
        frames can be stored once; None: they share the replay buffer with real ones and push out its oldest real
        rows (the paper's Dyna-Q buffer, which needs full stacks for every row). A short-lived imagined buffer caps
        the imagined share at ``imagined_buffer_size / (imagined_buffer_size + real)``, where the shared buffer
        keeps imagined rows until newer rows push them out
    :param imagined_batch_fraction: with a separate imagined buffer, the imagined share of every Q-learning batch:
        ``"proportional"`` draws each batch row uniformly from all stored transitions, real and imagined (the
        shared buffer's mix while fewer than ``imagined_buffer_size`` imagined ones exist, without pushing out real
        rows); a number in (0, 1) is a set share (MBPO's real
        ratio; real rows only while the imagined buffer is empty), whatever ``n_envs`` is
    :param model_arch: the environment model preset: ``"auto"`` (by observation space), ``"oh2015"``
        (the paper's model, a GPU setting), ``"nature"`` (light Atari-sized model), ``"small"`` (MinAtar-sized
        images) or ``"mlp"`` (vector and Discrete observations)
    :param model_predict_delta: pixel and vector models output the change to the last frame (an untrained model
        then copies the last frame); False predicts the frame itself, as Oh et al. 2015
    :param model_predict_termination: give the model a termination head, trained on real terminations (time-limit
        truncations are not terminations); an imagined step it predicts terminal enters the replay buffer with
        ``done=True`` and ends its rollout. False: imagined rows never end an episode (the paper's model)
    :param model_termination_threshold: an imagined step is terminal when the head's probability exceeds this.
        Terminations are rare (a few % of transitions), so the cross-entropy-trained head is cautious: on MinAtar
        Breakout a trained head caught 49% of real terminations at 0.5 (0.1% false alarms) and 86% at 0.2 (1.1%).
        A missed termination bootstraps through the end of an episode, a false one cuts a target short
    :param model_termination_weight: the weight of terminal transitions in the termination head's cross-entropy
        (1: unweighted). In 100k-step Breakout runs an unweighted head flagged no real termination in two of four
        runs by the end (terminations grow rare in the recent buffer as the agent improves)
    :param model_round_reward: round imagined rewards to -1, 0 or 1, the values clipped real rewards take; False
        keeps the regression's output clipped to [-1, 1] (the paper's reward head). Both are on the clipped
        scale: real rewards outside [-1, 1] (no reward clipping in the env) differ in scale from imagined ones
    :param model_outcome_margin: planning also stops a rollout before the first step whose outcome the model is
        unsure of: a clipped reward farther than this from -1, 0 and 1, or (with the termination head) a
        termination probability farther than this from 0 and 1. The validator judges frames only; this is the
        check of the rest of the row. None: every outcome is accepted (the paper)
    :param model_outcome_head: where the model reads the reward and the termination from. ``"bottleneck"``: heads on
        its hidden vector (Oh et al., Leibfried et al.; the paper). ``"frames"``: a small network of the stack, the
        next frame and the action, trained on real next frames and applied to the predicted one, the reward as a
        class of -1, 0, 1: an exact frame then comes with its outcome (on MinAtar SpaceInvaders the bottleneck head got
        0.7% of the scoring transitions right, although the model drew 58% of their frames exactly)
    :param model_outcome_learning_rate: the learning rate of that network (``"frames"``), apart from the model's
        curriculum: at the model's 1e-4 it learnt SpaceInvaders' rewards in 4,000 updates from one seed and not from another
    :param model_learning_starts: real steps collected before the model and validator start training
    :param model_train_freq: train the model and the validator every ``model_train_freq`` real steps (not given in
        the paper). The default 500 with the doubled learning rates below gives the progress per real step of a round
        every 250 steps at the paper's rates (learning rate x updates) for half the updates: on MinAtar random play,
        2,000 1-step updates at 2e-4 predicted as many held-out Breakout frames exactly as 4,000 at 1e-4 (87.9%
        against 88.3%; 67.1% against 72.2% after half as many; on SpaceInvaders more, both times:
        ``benchmarks/results/update_schedule.md``), and the model's updates are most of DynaDQN's cost there
    :param model_gradient_steps: model updates per training round
    :param model_batch_size: minibatch size of the model updates, one per curriculum stage or one for all
        (paper: 32 for the 1- and 3-step stages, 8 for the 5-step one, which also keeps a 5-step update near the
        cost of a 1-step one)
    :param model_curriculum: prediction horizons of the curriculum stages (paper: 1, then 3, then 5 steps)
    :param model_curriculum_switch: model updates after which each next stage starts (one fewer than stages).
        Paper: 125k 1-step updates (500k real steps) before the 3-step stage; the 3-step stage's length is not
        given, 125k more are assumed. A run of up to about 2.5M real steps at the default ``model_train_freq`` and
        ``model_gradient_steps`` thus trains 1-step predictions only, which on MinAtar stayed exact deeper than the
        compressed curriculum (3,000, 6,000) the published grids ran (``benchmarks/results/model_depth_*.md``)
    :param model_learning_rate: the model's learning rate, one per stage or one for all (paper: 1e-4, then 1e-5;
        the default doubles them, for half the updates of 250-step rounds: ``model_train_freq``)
    :param frame_loss_clip: C of the clipped frame loss ``max(loss, C)``, per pixel on the 0..255 scale (paper: 15)
    :param validator_gradient_steps: validator updates per training round
    :param validator_batch_size: minibatch size of the validator updates (m of eq. 6)
    :param validator_learning_rate: the validator's learning rate (not given in the paper): twice DCGAN's 2e-4, with
        its Adam betas (0.5, 0.999), for the validator's half as many rounds (``model_train_freq``)
    :param recent_buffer_size: real transitions kept for model training and start states (paper: 10,000)
    :param frame_stack: frames per observation; None reads ``n_stack`` from a ``VecFrameStack`` of ``env`` (else 1)
    :param exploration_strategy: ``"sa_greedy"`` (eq. 2) or ``"linear"`` (SB3's linear epsilon schedule)
    :param sa_beta: beta, the scale factor of eq. 2 (paper: 0.5)
    :param sa_total_episodes: N of eq. 2; None estimates it from the timestep budget (see ``estimate_total_episodes``)
    :param stats_window_size: window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: verbosity level: 0 no output, 1 info messages (such as device or wrappers used), 2 debug
    :param seed: seed for the pseudo random generators
    :param device: device (cpu, cuda, ...) on which the code should be run; "auto" uses the GPU if possible
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[DQNPolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
        "MinAtarPolicy": MinAtarPolicy,
    }
    env_model: EnvironmentModel | None  # None when the emulator plans
    validator: Validator | None
    replay_buffer: ReplayBuffer

    def __init__(
        self,
        policy: str | type[DQNPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 100_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 10000,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.01,
        max_grad_norm: float = 10,
        planning_horizon: int = 10,
        adaptive_horizon: bool = False,
        n_rollouts: int = 100,
        planning_freq: int = 1000,
        planning_model: str = "learned",
        emulator_class: type[Emulator] | None = None,
        ground_truth_acceptance: bool | str = False,
        ground_truth_metrics: bool = False,
        use_validator: bool = True,
        validator_threshold: float = 0.8,
        validator_acceptance: str = "threshold",
        validator_real_quantile: float = 0.1,
        validator_fake_term: str = "per_fake",
        validator_horizon: int = 1,
        sticky_action_prob: float = 0.25,
        planning_exploration_floor: float = 0.0,
        planning_random_first_action: bool = False,
        imagined_train_freq: int | None = 4,
        imagined_update_schedule: str = "spread",
        imagined_buffer_size: int | None = 10_000,
        imagined_batch_fraction: float | str = "proportional",
        model_arch: str = "auto",
        model_predict_delta: bool = True,
        model_predict_termination: bool = False,
        model_round_reward: bool = False,
        model_termination_threshold: float = 0.5,
        model_termination_weight: float = 1.0,
        model_outcome_margin: float | None = None,
        model_outcome_head: str = "bottleneck",
        model_outcome_learning_rate: float = 1e-3,
        model_learning_starts: int = 1000,
        model_train_freq: int = 500,
        model_gradient_steps: int = 25,
        model_batch_size: int | Sequence[int] = (32, 32, 8),
        model_curriculum: Sequence[int] = (1, 3, 5),
        model_curriculum_switch: Sequence[int] = (125_000, 250_000),
        model_learning_rate: float | Sequence[float] = (2e-4, 2e-5, 2e-5),
        frame_loss_clip: float = 15.0,
        validator_gradient_steps: int = 25,
        validator_batch_size: int = 32,
        validator_learning_rate: float = 4e-4,
        recent_buffer_size: int = 10_000,
        frame_stack: int | None = None,
        exploration_strategy: str = "sa_greedy",
        sa_beta: float = 0.5,
        sa_total_episodes: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_sb3_internals()
        self.planning_horizon = planning_horizon
        self.adaptive_horizon = adaptive_horizon
        self.n_rollouts = n_rollouts
        self.planning_freq = planning_freq
        self.planning_model = planning_model
        self.emulator_class = emulator_class
        self.ground_truth_acceptance = ground_truth_acceptance
        self.ground_truth_metrics = ground_truth_metrics
        self.use_validator = use_validator
        self.validator_threshold = validator_threshold
        self.validator_acceptance = validator_acceptance
        self.validator_real_quantile = validator_real_quantile
        self.validator_fake_term = validator_fake_term
        self.validator_horizon = validator_horizon
        self.sticky_action_prob = sticky_action_prob
        self.planning_exploration_floor = planning_exploration_floor
        self.planning_random_first_action = planning_random_first_action
        self.imagined_train_freq = imagined_train_freq
        self.imagined_update_schedule = imagined_update_schedule
        self.imagined_buffer_size = imagined_buffer_size
        self.imagined_batch_fraction = imagined_batch_fraction
        self.model_arch = model_arch
        self.model_predict_delta = model_predict_delta
        self.model_predict_termination = model_predict_termination
        self.model_round_reward = model_round_reward
        self.model_termination_threshold = model_termination_threshold
        self.model_termination_weight = model_termination_weight
        self.model_outcome_margin = model_outcome_margin
        self.model_outcome_head = model_outcome_head
        self.model_outcome_learning_rate = model_outcome_learning_rate
        self.model_learning_starts = model_learning_starts
        self.model_train_freq = model_train_freq
        self.model_gradient_steps = model_gradient_steps
        self.model_batch_size = model_batch_size
        self.model_learning_rate = model_learning_rate
        self.frame_loss_clip = frame_loss_clip
        self.validator_gradient_steps = validator_gradient_steps
        self.validator_batch_size = validator_batch_size
        self.validator_learning_rate = validator_learning_rate
        self.recent_buffer_size = recent_buffer_size
        self.exploration_strategy = exploration_strategy
        self.sa_beta = sa_beta
        self.sa_total_episodes = sa_total_episodes
        self.model_curriculum = tuple(model_curriculum)
        self.model_curriculum_switch = tuple(model_curriculum_switch)
        self._validate_settings(exploration_initial_eps, exploration_final_eps, optimize_memory_usage, n_steps, replay_buffer_class)
        if _init_setup_model:  # an explicit check before SB3's assertion on the action space
            env = maybe_make_env(env, verbose)
            if env is not None and not isinstance(env.action_space, spaces.Discrete):
                raise TypeError(f"DynaDQN needs a Discrete action space, got {env.action_space}")
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            target_update_interval=target_update_interval,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.frame_stack = frame_stack if frame_stack is not None else _detect_frame_stack(self.env)
        if replay_buffer_class is None:  # chosen now that the frame stack is known; SB3 builds it in _setup_model
            self.replay_buffer_class, n_stack = self._default_replay_buffer(stacked_by_vec_env=frame_stack is None)
            if n_stack:
                self.replay_buffer_kwargs = {"n_stack": n_stack, **self.replay_buffer_kwargs}
        # counters of the Dyna loop: plain attributes, so save/load and continuation keep them
        self._n_model_updates = 0
        self._n_imagined = 0
        self._imagined_credit = 0  # imagined transitions injected and not yet turned into extra Q-updates
        self._pending_extra_updates = 0  # extra Q-updates owed and not yet run
        self._extra_updates_per_step = 0.0  # the spread schedule's rate, set by each planning round
        self._extra_update_budget = 0.0  # its accumulated fractional share
        self._last_train_timestep = 0
        self._next_model_update = model_learning_starts
        self._next_plan = model_learning_starts
        self._dynamics_healthy = True
        self._acceptance_threshold = validator_threshold  # T, or the calibrated rule's latest threshold
        self._round_horizon = planning_horizon  # K of the next planning round (adaptive_horizon moves it)
        self._curriculum_start = 0  # model updates before the current G was created (a divergence re-creates it)
        self._warned_reward_scale = False
        self._dyna_rng = np.random.default_rng(seed)
        self._truth_totals = {field.name: 0 for field in dataclasses.fields(GroundTruthCounts)}
        self._first_action_totals = {"rollouts": 0, "repeats": 0}  # rollouts begun with the action the agent took there
        # what the injected rows carry beside the recent real rows they start from: rewards and terminations
        self._row_event_totals = dict.fromkeys(("imagined", "imagined_rewarded", "imagined_terminal", "recent", "recent_rewarded", "recent_terminal"), 0)
        if self.planning_enabled and _init_setup_model:
            # checked now, before any training: the frame layout and the model preset fit the observations,
            # and an emulator exists where one is asked for
            resolve_arch(self.model_arch, FrameSpec(self.observation_space, self.frame_stack, frame_loss_clip))
            if self.needs_emulator:
                make_emulator(self.env, self.emulator_class)
        if _init_setup_model:
            self._setup_model()

    def _default_replay_buffer(self, stacked_by_vec_env: bool) -> tuple[type[ReplayBuffer] | None, int]:
        """
        The replay buffer when none is given, and the ``n_stack`` a frame-once buffer needs (0 for the others).
        Image observations that a ``VecFrameStack`` stacks get frame-once storage (7 KB instead of 56 KB per Atari
        transition), with planning when imagined transitions are kept apart (``imagined_buffer_size``); imagined
        rows that share the buffer (the paper's) need full stacks, as does ``optimize_memory_usage``.
        """
        space = getattr(self, "observation_space", None)  # None while load() builds the model without an env
        if space is None:
            return (DynaReplayBuffer if self.planning_enabled else None), 0  # load() then restores the saved choice
        frame_once = (
            stacked_by_vec_env and self.frame_stack > 1 and isinstance(space, spaces.Box) and len(space.shape) == 3
            and space.shape[0] % self.frame_stack == 0 and not self.optimize_memory_usage and self.n_steps == 1
        )  # fmt: skip  (n-step returns keep SB3's own n-step buffer)
        if not self.planning_enabled:
            return (FrameStackReplayBuffer, self.frame_stack) if frame_once else (None, 0)
        if frame_once and self.imagined_buffer_size is not None:
            return FrameStackDynaReplayBuffer, self.frame_stack
        return DynaReplayBuffer, 0

    @property
    def planning_enabled(self) -> bool:
        """False for plain DQN (``planning_horizon=0``)."""
        return self.planning_horizon > 0

    @property
    def uses_learned_model(self) -> bool:
        """Planning with the environment model G (and so training it), not with the emulator."""
        return self.planning_enabled and self.planning_model == "learned"

    @property
    def needs_emulator(self) -> bool:
        """Planning takes emulator steps: as the model itself, or as ground truth beside the learned model."""
        return self.planning_enabled and (
            self.planning_model == "emulator" or self.ground_truth_acceptance or self.ground_truth_metrics
        )

    # --- construction ---------------------------------------------------------------------------------
    def _validate_settings(
        self,
        initial_eps: float,
        final_eps: float,
        optimize_memory_usage: bool,
        n_steps: int,
        replay_buffer_class: type[ReplayBuffer] | None,
    ) -> None:
        def require(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(message)

        def is_int(value: Any) -> bool:
            return isinstance(value, (int, np.integer)) and not isinstance(value, bool)

        require(is_int(self.planning_horizon) and self.planning_horizon >= 0, f"planning_horizon={self.planning_horizon!r} must be an integer >= 0 (0 disables planning)")
        for name in ("n_rollouts", "planning_freq", "model_train_freq", "model_gradient_steps",
                     "validator_gradient_steps", "validator_batch_size", "recent_buffer_size"):  # fmt: skip
            value = getattr(self, name)
            require(is_int(value) and value >= 1, f"{name}={value!r} must be an integer >= 1")
        require(is_int(self.model_learning_starts) and self.model_learning_starts >= 0, f"model_learning_starts={self.model_learning_starts!r} must be an integer >= 0")
        require(0.0 < self.validator_threshold < 1.0, f"validator_threshold={self.validator_threshold!r} must be in (0, 1) (paper: 0.8)")
        require(
            self.validator_acceptance in VALIDATOR_ACCEPTANCES,
            f"validator_acceptance={self.validator_acceptance!r} is unknown: use one of {VALIDATOR_ACCEPTANCES}",
        )
        require(0.0 < self.validator_real_quantile < 1.0, f"validator_real_quantile={self.validator_real_quantile!r} must be in (0, 1), e.g. 0.1")
        require(
            self.validator_fake_term in VALIDATOR_FAKE_TERMS,
            f"validator_fake_term={self.validator_fake_term!r} is unknown: use one of {VALIDATOR_FAKE_TERMS}",
        )
        require(
            is_int(self.validator_horizon) and 1 <= self.validator_horizon <= self.recent_buffer_size,
            f"validator_horizon={self.validator_horizon!r} must be an integer from 1 (the paper's one-step fakes) to recent_buffer_size, e.g. 5",
        )
        require(
            isinstance(self.planning_exploration_floor, (int, float)) and 0.0 <= self.planning_exploration_floor <= 1.0,
            f"planning_exploration_floor={self.planning_exploration_floor!r} must be in [0, 1] (0: the live epsilon)",
        )
        require(0.0 <= self.sticky_action_prob <= 1.0, f"sticky_action_prob={self.sticky_action_prob!r} must be in [0, 1] (paper: 0.25)")
        require(
            self.imagined_train_freq is None or (is_int(self.imagined_train_freq) and self.imagined_train_freq >= 1),
            f"imagined_train_freq={self.imagined_train_freq!r} must be None or an integer >= 1",
        )
        require(
            self.imagined_update_schedule in IMAGINED_UPDATE_SCHEDULES,
            f"imagined_update_schedule={self.imagined_update_schedule!r} is unknown: use one of {IMAGINED_UPDATE_SCHEDULES}",
        )
        require(
            self.imagined_buffer_size is None or (is_int(self.imagined_buffer_size) and self.imagined_buffer_size >= 1),
            f"imagined_buffer_size={self.imagined_buffer_size!r} must be None (imagined rows share the replay buffer) or an integer >= 1",
        )
        require(
            self.imagined_batch_fraction == "proportional"
            or (isinstance(self.imagined_batch_fraction, (int, float)) and 0.0 < self.imagined_batch_fraction < 1.0),
            f"imagined_batch_fraction={self.imagined_batch_fraction!r} must be 'proportional' or in (0, 1), e.g. 0.5",
        )
        require(self.planning_model in PLANNING_MODELS, f"planning_model={self.planning_model!r} is unknown: use one of {PLANNING_MODELS}")
        ground_truth_mode(self.ground_truth_acceptance)  # raises, naming the setting and its accepted values
        require(
            not (self.planning_model == "emulator" and self.ground_truth_acceptance),
            f"ground_truth_acceptance={self.ground_truth_acceptance!r} judges the learned model's steps: it needs planning_model='learned'",
        )
        require(
            self.emulator_class is None or (isinstance(self.emulator_class, type) and issubclass(self.emulator_class, Emulator)),
            f"emulator_class={self.emulator_class!r} must be a subclass of sb3_dyna.emulator.Emulator (or None)",
        )
        for name in ("use_validator", "adaptive_horizon", "planning_random_first_action", "model_predict_delta", "model_predict_termination", "model_round_reward",
                     "ground_truth_metrics"):  # fmt: skip
            require(isinstance(getattr(self, name), (bool, np.bool_)), f"{name}={getattr(self, name)!r} must be True or False")
        require(
            isinstance(self.model_termination_threshold, (int, float)) and 0.0 < self.model_termination_threshold < 1.0,
            f"model_termination_threshold={self.model_termination_threshold!r} must be in (0, 1), e.g. 0.5",
        )
        require(
            isinstance(self.model_termination_weight, (int, float)) and self.model_termination_weight > 0,
            f"model_termination_weight={self.model_termination_weight!r} must be a number > 0 (1: unweighted), e.g. 10",
        )
        require(
            self.model_outcome_margin is None or (isinstance(self.model_outcome_margin, (int, float)) and 0.0 < self.model_outcome_margin < 0.5),
            f"model_outcome_margin={self.model_outcome_margin!r} must be None (accept every outcome) or in (0, 0.5), e.g. 0.2",
        )
        require(
            self.model_outcome_head in ("bottleneck", "frames"),
            f"model_outcome_head={self.model_outcome_head!r} must be 'bottleneck' (the paper's heads) or 'frames' (read from the transition's frames)",
        )
        require(
            isinstance(self.model_outcome_learning_rate, (int, float)) and self.model_outcome_learning_rate > 0,
            f"model_outcome_learning_rate={self.model_outcome_learning_rate!r} must be a number > 0, e.g. 1e-3",
        )
        require(self.model_arch in ("auto", *MODEL_ARCHS), f"model_arch={self.model_arch!r} is unknown: use 'auto' or one of {sorted(MODEL_ARCHS)}")
        require(
            len(self.model_curriculum) >= 1 and all(is_int(k) and k >= 1 for k in self.model_curriculum),
            f"model_curriculum={self.model_curriculum!r} must be a non-empty sequence of integers >= 1, e.g. (1, 3, 5)",
        )
        require(
            len(self.model_curriculum_switch) == len(self.model_curriculum) - 1
            and all(is_int(s) and s >= 0 for s in self.model_curriculum_switch)
            and list(self.model_curriculum_switch) == sorted(self.model_curriculum_switch),
            f"model_curriculum_switch={self.model_curriculum_switch!r} must hold {len(self.model_curriculum) - 1} "
            "increasing update counts, one per stage after the first of model_curriculum",
        )
        rates = self._per_stage(self.model_learning_rate)
        require(
            len(rates) == len(self.model_curriculum) and all(rate > 0 for rate in rates),
            f"model_learning_rate={self.model_learning_rate!r} must be a positive float or one per model_curriculum stage",
        )
        sizes = self._per_stage(self.model_batch_size)
        require(
            len(sizes) == len(self.model_curriculum) and all(is_int(size) and size >= 1 for size in sizes),
            f"model_batch_size={self.model_batch_size!r} must be an integer >= 1 or one per model_curriculum stage, e.g. (32, 32, 8)",
        )
        require(self.frame_loss_clip >= 0, f"frame_loss_clip={self.frame_loss_clip!r} must be >= 0 (paper: 15)")
        require(self.validator_learning_rate > 0, f"validator_learning_rate={self.validator_learning_rate!r} must be > 0")
        require(
            self.exploration_strategy in EXPLORATION_STRATEGIES,
            f"exploration_strategy={self.exploration_strategy!r} is unknown: use one of {EXPLORATION_STRATEGIES}",
        )
        require(self.sa_beta > 0, f"sa_beta={self.sa_beta!r} must be > 0 (paper: 0.5)")
        require(
            self.sa_total_episodes is None or (is_int(self.sa_total_episodes) and self.sa_total_episodes >= 1),
            f"sa_total_episodes={self.sa_total_episodes!r} must be None or an integer >= 1",
        )
        require(0.0 <= initial_eps <= 1.0, f"exploration_initial_eps={initial_eps!r} must be in [0, 1]")
        require(0.0 <= final_eps <= 1.0, f"exploration_final_eps={final_eps!r} must be in [0, 1]")
        if not self.planning_enabled:
            return
        require(
            self.recent_buffer_size >= max(self.model_curriculum) + 1,
            f"recent_buffer_size={self.recent_buffer_size} is smaller than one training window "
            f"({max(self.model_curriculum)} transitions of model_curriculum, plus one)",
        )
        require(
            not optimize_memory_usage or self.imagined_buffer_size is not None,
            "optimize_memory_usage=True with planning needs imagined transitions stored apart (shared imagined rows would "
            "overwrite next observations): set imagined_buffer_size (e.g. 10_000), optimize_memory_usage=False or planning_horizon=0",
        )
        require(n_steps == 1, f"n_steps={n_steps} is not supported with planning (imagined rows would corrupt n-step returns): use n_steps=1 or planning_horizon=0")
        require(
            replay_buffer_class is None or issubclass(replay_buffer_class, DynaReplayBuffer),
            f"replay_buffer_class={getattr(replay_buffer_class, '__name__', replay_buffer_class)} must subclass DynaReplayBuffer when planning",
        )

    @classmethod
    def check_settings(cls, settings: dict[str, Any]) -> None:
        """
        Validate DynaDQN keyword arguments without an environment (used for YAML files before training).

        :param settings: keyword arguments of the constructor; missing ones take their defaults
        :raises ValueError: naming the first bad setting
        """
        defaults = {
            name: parameter.default
            for name, parameter in inspect.signature(cls.__init__).parameters.items()
            if parameter.default is not inspect.Parameter.empty
        }
        values = {**defaults, **settings}
        probe = cls.__new__(cls)
        for name in DYNA_SETTINGS:
            setattr(probe, name, tuple(values[name]) if name in ("model_curriculum", "model_curriculum_switch") else values[name])
        probe._validate_settings(
            values["exploration_initial_eps"], values["exploration_final_eps"], values["optimize_memory_usage"], values["n_steps"], None
        )

    def _per_stage(self, value: Any) -> tuple:
        """A setting given once for all curriculum stages or once per stage, as one value per stage."""
        if isinstance(value, Sequence) and not isinstance(value, str):
            return tuple(value)
        return (value,) * len(self.model_curriculum)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.sa_schedule = SAGreedySchedule(self.exploration_initial_eps, self.exploration_final_eps, self.sa_beta)
        if not self.planning_enabled:
            return
        if isinstance(self.observation_space, spaces.Dict):
            raise TypeError("Planning needs Box or Discrete observations, got a Dict space: set planning_horizon=0")
        if self.imagined_buffer_size is not None:
            self.replay_buffer.use_imagined_buffer(self.imagined_buffer_size, self.imagined_batch_fraction)  # type: ignore[attr-defined]
        self.frame_spec = spec = FrameSpec(self.observation_space, self.frame_stack, self.frame_loss_clip)
        self.recent_buffer = RecentRealBuffer(self.recent_buffer_size, spec, self.n_envs, keep_snapshots=self.needs_emulator)
        self.planner: Planner | None = None
        self._build_dynamics()
        self._start_snapshots: list[bytes] | None = None

    def _build_dynamics(self) -> None:
        """
        G and D with their optimizers, the trainer that fits them and the planner that rolls them out, freshly
        initialised: at setup, and to start over after a divergence. The recent buffer and the emulator stay
        (the emulator reads the live environment, so ``_setup_learn`` attaches it, after load or set_env too).
        """
        spec, n_actions = self.frame_spec, int(self.action_space.n)  # type: ignore[attr-defined]
        self.env_model = self.env_model_optimizer = self.validator = self.validator_optimizer = self.trainer = None
        if self.uses_learned_model:
            arch = resolve_arch(self.model_arch, spec)
            self.env_model = EnvironmentModel(
                spec, n_actions, arch, self.model_predict_delta, self.model_predict_termination, self.model_round_reward,
                self.model_termination_threshold, self.model_termination_weight, self.model_outcome_margin,
                self.model_outcome_head,
            ).to(self.device)
            self.env_model_optimizer = self._adam(
                self.env_model.parameter_groups(self.model_outcome_learning_rate), lr=float(self._per_stage(self.model_learning_rate)[0])
            )
            if self.use_validator:
                self.validator = Validator(spec, n_actions, arch).to(self.device)
                self.validator_optimizer = self._adam(self.validator.parameters(), lr=self.validator_learning_rate, betas=(0.5, 0.999))  # DCGAN
            self.trainer = DynamicsTrainer(
                self.env_model, self.validator, self.env_model_optimizer, self.validator_optimizer,
                self.recent_buffer, self.device, self.max_grad_norm,
            )  # fmt: skip
        emulator = self.planner.emulator if self.planner is not None else None
        self.planner = Planner(
            spec, self.env_model, self.validator, self.q_net, n_actions, self.planning_horizon,
            self._acceptance_threshold, self.sticky_action_prob, emulator=emulator,
            ground_truth_acceptance=self.ground_truth_acceptance, random_first_action=self.planning_random_first_action,
        )  # fmt: skip

    # --- the training loop ------------------------------------------------------------------------------
    def learn(
        self: SelfDynaDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DynaDQN",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDynaDQN:
        if self.uses_learned_model:
            # the model-learning callback is internal: created here because callbacks are not saved
            user_callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
            callback = [ModelLearningCallback()] + [c if isinstance(c, BaseCallback) else ConvertCallback(c) for c in user_callbacks]
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False):  # fmt: skip
        if reset_num_timesteps:
            self._next_model_update = self.model_learning_starts
            self._next_plan = self.model_learning_starts
            self._imagined_credit = self._pending_extra_updates = 0
            self._extra_updates_per_step = self._extra_update_budget = 0.0
            self._last_train_timestep = 0
        env_reset = reset_num_timesteps or self._last_obs is None  # when SB3's _setup_learn resets the environment
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if env_reset and self.planning_enabled:
            self.recent_buffer.end_episodes()  # the recorded episodes were cut by the reset
        if self.needs_emulator:
            self.planner.emulator = emulator = make_emulator(self.env, self.emulator_class)  # type: ignore[arg-type]
            # the states that produced self._last_obs: the start states of the next real transitions
            self._start_snapshots = [emulator.snapshot(i) for i in range(self.n_envs)]
        return result

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:  # type: ignore[override]
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.planning_enabled:
            # read back the row SB3 just wrote: same terminal-observation and normalisation handling
            row = (replay_buffer.pos - 1) % replay_buffer.buffer_size
            obs, next_obs = _stored_transition(replay_buffer, row)
            rewards = replay_buffer.rewards[row]
            if not self._warned_reward_scale and np.abs(rewards).max() > 1.0:
                self._warned_reward_scale = True
                warnings.warn(
                    f"DynaDQN: a real reward of {float(np.abs(rewards).max()):g} reached the replay buffer, but the model "
                    "predicts clipped rewards in [-1, 1]: imagined rows are on another scale than real ones. "
                    "Clip rewards in the environment (AtariWrapper does, as does gymnasium.wrappers.ClipReward).",
                    stacklevel=2,
                )
            truncated = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
            self.recent_buffer.add(
                obs,
                next_obs,
                replay_buffer.actions[row],
                rewards,
                dones,
                self._start_snapshots,
                terminations=dones & ~truncated,  # what the termination head learns
            )
            if self._start_snapshots is not None:  # after the step (and any reset): the states of new_obs
                emulator = self.planner.emulator
                self._start_snapshots = [emulator.snapshot(i) for i in range(self.n_envs)]  # type: ignore[union-attr]

    def _on_step(self) -> None:
        """
        After every real step. One step of the Dyna loop, in the order SB3's ``collect_rollouts`` runs it:

        1. the callbacks: ``ModelLearningCallback`` trains G (eq. 4), then D (eq. 6), when ``model_update_due``;
        2. ``_store_transition``: the real transition into the replay buffer and the recent buffer;
        3. here: the exploration rate (eq. 2), then, when ``planning_due``, a planning round (``plan``): rollouts
           from recent real states, each stopped at the first frame D rejects, the accepted transitions stored;
        4. ``train``: the Q-update on real and imagined rows, plus the extra updates imagined rows earned.
        """
        super()._on_step()  # SB3: target network update, linear epsilon
        if self.exploration_strategy == "sa_greedy":
            total_episodes = self.sa_total_episodes or estimate_total_episodes(self._episode_num, self.num_timesteps, self._total_timesteps)
            self.exploration_rate = self.sa_schedule(self._episode_num, total_episodes)  # eq. (2)
            self.logger.record("rollout/exploration_rate", self.exploration_rate)
        if self.planning_due:
            self._next_plan = self.num_timesteps + self.planning_freq
            self.plan()

    @property
    def model_update_due(self) -> bool:
        """A round of model and validator training is due: every ``model_train_freq`` steps from ``model_learning_starts``."""
        return self.uses_learned_model and self.num_timesteps >= self._next_model_update

    @property
    def planning_due(self) -> bool:
        """A planning round is due: every ``planning_freq`` steps, once a healthy model has been trained."""
        if not self.planning_enabled or self.num_timesteps < self._next_plan:
            return False
        return self._n_model_updates > 0 and self._dynamics_healthy if self.uses_learned_model else True

    def train_dynamics(self) -> None:
        """One training round of the environment model (eq. 4) and then of the validator (eq. 6)."""
        self._next_model_update = self.num_timesteps + self.model_train_freq
        # a re-created model starts the curriculum over
        stage = curriculum_stage(self._n_model_updates - self._curriculum_start, self.model_curriculum_switch)
        horizon = self.model_curriculum[stage]
        calibrated = self.validator_acceptance == "calibrated"
        subset = "train" if calibrated else "all"  # the held-out rows stay unseen by D, to which G lends its batches
        batch_size = int(self._per_stage(self.model_batch_size)[stage])
        model_stats = self.trainer.train_model(
            self.model_gradient_steps, batch_size, horizon, float(self._per_stage(self.model_learning_rate)[stage]), self._dyna_rng,
            subset=subset,
            keep_predictions=self.validator is not None and self.validator_horizon == 1 and self.validator_batch_size == batch_size,
        )  # fmt: skip
        if model_stats is None:  # no window of this length stored yet
            return
        validator_stats = self.trainer.train_validator(
            self.validator_gradient_steps, self.validator_batch_size, self._acceptance_threshold, self._dyna_rng,
            self.validator_fake_term, subset=subset, horizon=self.validator_horizon,
        )  # fmt: skip
        losses = [model_stats["loss"]] + ([validator_stats["loss"]] if validator_stats else [])
        # diverged: no step of the round was finite, or the networks themselves hold NaN or inf
        if not all(math.isfinite(loss) for loss in losses) or not self._dynamics_finite():
            self._recover_dynamics()
            return
        self._n_model_updates += self.model_gradient_steps
        self._dynamics_healthy = True
        self.logger.record("dyna/model_loss", model_stats["loss"])
        self.logger.record("dyna/frame_loss", model_stats["frame_loss"])
        self.logger.record("dyna/reward_loss", model_stats["reward_loss"])
        if self.model_predict_termination:
            self.logger.record("dyna/termination_loss", model_stats["termination_loss"])
        self.logger.record("dyna/curriculum_k", horizon)
        self.logger.record("dyna/skipped_steps", model_stats["skipped_steps"] + (validator_stats["skipped_steps"] if validator_stats else 0))
        self.logger.record("dyna/model_updates", self._n_model_updates)
        if validator_stats and calibrated:
            calibration = self.trainer.calibrate_threshold(self.validator_real_quantile, CALIBRATION_FRAMES, self._dyna_rng)
            if calibration is not None:
                self._acceptance_threshold, heldout_acc = calibration
                self.planner.threshold = self._acceptance_threshold
                self.logger.record("dyna/validator_heldout_real_acc", heldout_acc)
        if validator_stats:
            self.logger.record("dyna/validator_threshold", self._acceptance_threshold)
            self.logger.record("dyna/validator_loss", validator_stats["loss"])
            self.logger.record("dyna/validator_real_acc", validator_stats["real_acc"])
            self.logger.record("dyna/validator_fake_acc", validator_stats["fake_acc"])

    def _dynamics_finite(self) -> bool:
        """Every parameter of G and D is finite (one host sync)."""
        networks = [self.env_model] + ([self.validator] if self.validator is not None else [])
        return bool(th.stack([th.isfinite(p).all() for network in networks for p in network.parameters()]).all())

    def _recover_dynamics(self) -> None:
        """
        A diverged round (non-finite steps are skipped one by one, so this takes networks that are not finite
        themselves): stop planning and re-create G and D with fresh weights and optimizer states.
        """
        self._dynamics_healthy = False
        self.logger.record("dyna/dynamics_diverged", 1)
        if self.verbose >= 1:
            print("DynaDQN: the environment model or validator diverged; planning paused, networks re-created")
        # what the old networks had earned goes with them: curriculum, calibrated threshold, adaptive horizon
        self._curriculum_start = self._n_model_updates
        self._acceptance_threshold, self._round_horizon = self.validator_threshold, self.planning_horizon
        self._build_dynamics()

    def _adam(self, params, lr: float, betas: tuple[float, float] = (0.9, 0.999)) -> th.optim.Adam:
        """
        Adam for G or D with the fused kernel where torch has one (one pass over the parameters instead of a loop
        of small ops: on 2 CPU cores the MinAtar model's step took 3.4 ms instead of 21.9 ms). The Q-network keeps
        SB3's own optimizer, so the DQN of the switch stays SB3's DQN.

        :param params: parameters or parameter groups, as ``th.optim.Adam`` takes them
        """
        fused = True if self.device.type in ("cpu", "cuda") else None
        return th.optim.Adam(params, lr=lr, betas=betas, fused=fused)

    def plan(self) -> ImaginedTransitions | None:
        """
        One planning round: m start states from the recent buffer, batched rollouts of up to K steps,
        the accepted transitions written into the replay buffer.

        :return: the accepted imagined transitions, or None when there are no start states yet
        """
        starts = self.recent_buffer.sample_starts(self.n_rollouts, self._dyna_rng)
        if starts is None:
            return None
        start, snapshots = starts
        self.policy.set_training_mode(False)
        for network in (self.env_model, self.validator):
            if network is not None:
                network.eval()
        epsilon = max(self.exploration_rate, self.planning_exploration_floor)
        self.planner.horizon = self._round_horizon
        imagined = self.planner.rollout(start.obs, start.reward_history, start.previous_actions, epsilon, self._dyna_rng, snapshots)
        finite = np.isfinite(imagined.rewards)
        if imagined.next_obs.dtype.kind == "f":
            finite &= np.isfinite(imagined.next_obs.reshape(len(finite), -1 if len(finite) else 0)).all(axis=1)
        inserted = self.replay_buffer.add_imagined(  # type: ignore[attr-defined]
            imagined.obs[finite], imagined.next_obs[finite], imagined.actions[finite], imagined.rewards[finite], imagined.dones[finite]
        )
        self._n_imagined += inserted
        self._owe_extra_updates(inserted)
        self.logger.record("dyna/planning_exploration_rate", epsilon)
        # a rollout that begins with the action the agent took from that state starts by repeating a real row
        repeats = int((imagined.first_actions == start.actions[:, 0]).sum())
        self._first_action_totals["rollouts"] += len(imagined.first_actions)
        self._first_action_totals["repeats"] += repeats
        self.logger.record("dyna/first_action_repeats", repeats / max(len(imagined.first_actions), 1))
        self._count_row_events(imagined.rewards[finite], imagined.dones[finite])
        self.logger.record("dyna/planning_horizon", self.planner.horizon)
        if self.adaptive_horizon:
            depth = imagined.rollout_lengths.copy()
            depth[imagined.rollouts[imagined.dones.astype(bool)]] = self.planner.horizon  # ended by a termination, not rejected
            self._round_horizon = next_planning_horizon(depth, self.planner.horizon, self.planning_horizon)
        self.logger.record("dyna/accept_rate", imagined.accept_rate)
        self.logger.record("dyna/mean_rollout_length", float(imagined.rollout_lengths.mean()))
        self.logger.record("dyna/imagined_transitions", self._n_imagined)
        self.logger.record("dyna/planning_compute_fraction", imagined.model_steps / (self.n_rollouts * self.planning_horizon))
        if imagined.truth is not None:
            self._log_ground_truth(imagined.truth)
        return imagined

    def _log_ground_truth(self, truth: GroundTruthCounts) -> None:
        """The round's frames against the emulator's; precision and recall also accumulate over training."""
        for field in dataclasses.fields(truth):
            self._truth_totals[field.name] = self._truth_totals.get(field.name, 0) + getattr(truth, field.name)
        if truth.judged:
            self.logger.record("dyna/validator_precision", truth.precision)
            self.logger.record("dyna/validator_recall", truth.recall)
        if truth.injected:
            self.logger.record("dyna/imagined_exact_fraction", truth.injected_correct / truth.injected)
            self.logger.record("dyna/imagined_reward_error", truth.injected_reward_error / truth.injected)
            self.logger.record("dyna/imagined_missed_terminals", truth.injected_past_terminal / truth.injected)
            self.logger.record("dyna/imagined_false_terminals", truth.injected_false_terminal / truth.injected)

    @property
    def validator_truth_totals(self) -> dict[str, float]:
        """
        Over all planning rounds so far (``ground_truth_metrics``): the ``GroundTruthCounts`` summed (frames judged,
        correct, accepted; transitions injected, exact, their reward error and terminal mistakes), with the
        validator's precision and recall against the emulator, the share of wrong frames it accepted and, per
        injected transition, the share that was exact, the mean reward error and the shares of missed and false
        terminals.
        """
        totals = dict(self._truth_totals)
        totals["precision"] = totals["accepted_correct"] / totals["accepted"] if totals["accepted"] else float("nan")
        totals["recall"] = totals["accepted_correct"] / totals["correct"] if totals["correct"] else float("nan")
        wrong = totals["judged"] - totals["correct"]  # issue 14's target: at most 10% of the wrong frames accepted
        totals["wrong_accepted_fraction"] = (totals["accepted"] - totals["accepted_correct"]) / wrong if wrong else float("nan")
        injected = totals.get("injected", 0)
        for share, count in (("injected_exact_fraction", "injected_correct"), ("injected_mean_reward_error", "injected_reward_error"),
                             ("injected_missed_terminal_fraction", "injected_past_terminal"),
                             ("injected_false_terminal_fraction", "injected_false_terminal")):  # fmt: skip
            totals[share] = totals.get(count, 0) / injected if injected else float("nan")
        return totals

    @property
    def first_action_repeat_fraction(self) -> float:
        """Over all planning rounds so far: the share of rollouts whose first action is the one the agent took from
        that start state (NaN before the first round). Their first step, if accepted, repeats a real transition
        (exactly, in a deterministic environment); ``planning_random_first_action`` lowers the share to about 1/|A|."""
        totals = self._first_action_totals
        return totals["repeats"] / totals["rollouts"] if totals["rollouts"] else float("nan")

    def _count_row_events(self, rewards: np.ndarray, dones: np.ndarray) -> None:
        """Count the injected rows that score or end an episode, and the same among the recent real rows of this round."""
        recent = self.recent_buffer
        written = recent.steps >= 0
        # a row scores when its reward rounds to -1 or 1: clipped real rewards are exact, but un-rounded regression
        # rewards (model_round_reward=False) are never exactly 0, and "!= 0" would count every imagined row
        counts = {"imagined": len(rewards), "imagined_rewarded": int((np.abs(rewards) >= 0.5).sum()), "imagined_terminal": int(dones.sum()),
                  "recent": int(written.sum()), "recent_rewarded": int((np.abs(recent.rewards[written]) >= 0.5).sum()),
                  "recent_terminal": int(recent.terminations[written].sum())}  # fmt: skip
        for key, count in counts.items():
            self._row_event_totals[key] += count
        for side in ("imagined", "recent"):
            if counts[side]:
                self.logger.record(f"dyna/{side}_rewarded_fraction", counts[f"{side}_rewarded"] / counts[side])
                self.logger.record(f"dyna/{side}_terminal_fraction", counts[f"{side}_terminal"] / counts[side])

    @property
    def row_event_fractions(self) -> dict[str, float]:
        """
        Over all planning rounds so far: the shares of injected imagined rows whose reward rounds to -1 or 1 and with
        ``done``, and the same shares among the recent real rows planning started from (averaged over rounds). A
        model that is right only where nothing happens feeds Q-learning fewer rewards and terminations than real
        play holds (NaN before the first round).
        """
        totals = self._row_event_totals
        return {f"{side}_{event}_fraction": totals[f"{side}_{event}"] / totals[side] if totals[side] else float("nan")
                for side in ("imagined", "recent") for event in ("rewarded", "terminal")}  # fmt: skip

    def _owe_extra_updates(self, inserted: int) -> None:
        """Credit ``inserted`` imagined transitions: one extra Q-update per ``imagined_train_freq`` of them."""
        if not self.imagined_train_freq or self.num_timesteps <= self.learning_starts:
            return
        self._imagined_credit += inserted
        owed = self._imagined_credit // self.imagined_train_freq
        self._imagined_credit -= owed * self.imagined_train_freq
        self._pending_extra_updates += owed
        # spread: what is owed now is paid off evenly over the real steps until the next planning round
        self._extra_updates_per_step = self._pending_extra_updates / self.planning_freq

    def _take_extra_updates(self) -> int:
        """The extra Q-updates this ``train()`` call runs, by ``imagined_update_schedule``."""
        elapsed = self.num_timesteps - self._last_train_timestep
        self._last_train_timestep = self.num_timesteps
        if self.imagined_update_schedule == "burst":
            extra = self._pending_extra_updates
        else:
            self._extra_update_budget += self._extra_updates_per_step * elapsed
            extra = min(int(self._extra_update_budget), self._pending_extra_updates)
            self._extra_update_budget -= extra
        self._pending_extra_updates -= extra
        if self._pending_extra_updates == 0:
            self._extra_update_budget = 0.0  # no share carried into the next round: it would arrive as a burst
        return extra

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        extra_steps = self._take_extra_updates() if self.planning_enabled else 0
        super().train(gradient_steps + extra_steps, batch_size)
        if isinstance(self.replay_buffer, DynaReplayBuffer):
            fraction = self.replay_buffer.pop_imagined_fraction()
            if fraction is not None:
                self.logger.record("dyna/imagined_fraction_sampled", fraction)
            self.logger.record("dyna/extra_gradient_steps", extra_steps)

    # --- save / load ------------------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "env_model", "validator", "env_model_optimizer", "validator_optimizer",
            "recent_buffer", "trainer", "planner", "frame_spec", "sa_schedule", "_start_snapshots",
        ]  # fmt: skip

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        if self.uses_learned_model:
            state_dicts += ["env_model", "env_model_optimizer"]
            if self.use_validator:
                state_dicts += ["validator", "validator_optimizer"]
        return state_dicts, tensors

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude=None, include=None) -> None:  # type: ignore[override]
        """
        Save all the attributes of the object and the model parameters in a zip file, atomically:
        the file is written under a temporary name and renamed, so a crash never leaves a half-written model.

        :param path: path to the file where the model should be saved (".zip" is added when missing)
        :param exclude: name of parameters that should be excluded in addition to the default ones
        :param include: name of parameters that might be excluded but should be included anyway
        """
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude=exclude, include=include)
            return
        target = pathlib.Path(path)
        if target.suffix == "":
            target = target.with_suffix(".zip")
        target.parent.mkdir(parents=True, exist_ok=True)  # as SB3's save does
        temporary = target.with_name(f"{target.name}.tmp-{os.getpid()}")
        try:
            with open(temporary, "wb") as file:
                super().save(file, exclude=exclude, include=include)  # type: ignore[arg-type]
                file.flush()
                os.fsync(file.fileno())
            os.replace(temporary, target)
        finally:
            if temporary.exists():
                temporary.unlink()

    def save_recent_buffer(self, path: str | pathlib.Path) -> None:
        """Save the recent real-state buffer (model training data and planning start states) as a pickle file."""
        from stable_baselines3.common.save_util import save_to_pkl

        save_to_pkl(path, self.recent_buffer, self.verbose)

    def load_recent_buffer(self, path: str | pathlib.Path) -> None:
        """Load a recent real-state buffer saved by ``save_recent_buffer``."""
        from stable_baselines3.common.save_util import load_from_pkl

        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, RecentRealBuffer) or buffer.spec.obs_shape != self.frame_spec.obs_shape:
            raise ValueError(f"{path} does not hold a recent buffer for observations of shape {self.frame_spec.obs_shape}")
        self.recent_buffer = buffer
        if self.trainer is not None:
            self.trainer.recent_buffer = buffer


def _stored_transition(buffer: ReplayBuffer, row: int) -> tuple[np.ndarray, np.ndarray]:
    """The observations and next observations of ``row``, ``(n_envs, *obs_shape)``, in any of the three layouts."""
    if isinstance(buffer, FrameStackReplayBuffer):  # rebuilt from the frames stored once
        return buffer.stored_row(row)
    if buffer.optimize_memory_usage:  # the next observation sits in the following row until the next step
        return buffer.observations[row], buffer.observations[(row + 1) % buffer.buffer_size]
    return buffer.observations[row], buffer.next_observations[row]


def _detect_frame_stack(env: VecEnv | None) -> int:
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
    # images stacked channel-last are made channel-first by SB3's VecTransposeImage, so the newest frame ends up
    # first on axis 0 as FrameSpec expects; any other multi-axis observation keeps the stack on its last axis
    if len(unstacked.shape) > 1 and not stacked.channels_first and not is_image_space(unstacked, check_channels=False):
        raise ValueError(
            f"VecFrameStack stacked observations of shape {unstacked.shape} on their last axis, giving "
            f"{stacked.stacked_observation_space.shape}: DynaDQN stacks frames on the first (channel) axis. "
            f"Use VecFrameStack(env, n_stack={stacked.n_stack}, channels_order='first')"
        )
    return int(stacked.n_stack)


# the constructor arguments DynaDQN adds to DQN's (check_settings validates them without an environment)
DYNA_SETTINGS = tuple(
    name for name in inspect.signature(DynaDQN.__init__).parameters
    if name not in inspect.signature(DQN.__init__).parameters and name != "frame_stack"
)  # fmt: skip
