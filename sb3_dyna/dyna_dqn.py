"""DynaDQN: SB3's DQN with a learned environment model, validator-controlled planning and SA-greedy exploration."""

import inspect
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.dqn.policies import DQNPolicy

from sb3_dyna import settings as settings_module
from sb3_dyna.buffers import DynaReplayBuffer, RecentRealBuffer
from sb3_dyna.callbacks import ModelLearningCallback
from sb3_dyna.checkpoints import CheckpointedDQN
from sb3_dyna.compat import check_sb3_internals
from sb3_dyna.diagnostics import PlanningDiagnostics
from sb3_dyna.dyna_dqn_doc import DYNADQN_DOC
from sb3_dyna.dynamics import build_dynamics, check_fits_env, resolve_model_class
from sb3_dyna.emulator import Emulator, make_emulator
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.envs import detect_frame_stack
from sb3_dyna.frame_buffer import default_replay_buffer, stored_transition
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import AcceptanceRule, FrameValidator, WorldModel
from sb3_dyna.legacy import check_settings, read_legacy_attribute, restore_saved_settings, unchecked_groups
from sb3_dyna.planner import ImaginedTransitions, Planner
from sb3_dyna.policies import CnnPolicy, MinAtarPolicy, MlpPolicy, MultiInputPolicy
from sb3_dyna.schedules import ImaginedUpdates, SAGreedySchedule, estimate_total_episodes, next_planning_horizon
from sb3_dyna.settings import GROUPS, SWITCH_NAMES, DynaSettings, Switches
from sb3_dyna.trainer import DynamicsTrainer
from sb3_dyna.validator import Validator

SelfDynaDQN = TypeVar("SelfDynaDQN", bound="DynaDQN")


class DynaDQN(CheckpointedDQN):
    """Dyna-Validator (Zhang et al., IJCCC 2023): SB3's DQN with a learned, validated environment model (``sb3_dyna.dyna_dqn_doc``)."""

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
        "MinAtarPolicy": MinAtarPolicy,
    }
    env_model: WorldModel | None  # None when the emulator plans
    validator: FrameValidator | None
    trainer: DynamicsTrainer | None
    planner: Planner
    replay_buffer: ReplayBuffer
    settings: DynaSettings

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
        planning_horizon: int = Switches.planning_horizon,
        adaptive_horizon: bool = Switches.adaptive_horizon,
        n_rollouts: int = Switches.n_rollouts,
        planning_freq: int = Switches.planning_freq,
        planning_model: str = Switches.planning_model,
        emulator_class: type[Emulator] | None = Switches.emulator_class,
        ground_truth_acceptance: bool | str = Switches.ground_truth_acceptance,
        ground_truth_metrics: bool = Switches.ground_truth_metrics,
        use_validator: bool = Switches.use_validator,
        validator_threshold: float = Switches.validator_threshold,
        validator_acceptance: str = Switches.validator_acceptance,
        imagined_train_freq: int | None = Switches.imagined_train_freq,
        frame_loss_clip: float = Switches.frame_loss_clip,
        exploration_strategy: str = Switches.exploration_strategy,
        sa_beta: float = Switches.sa_beta,
        sa_total_episodes: int | None = Switches.sa_total_episodes,
        model_class: type[WorldModel] | str = EnvironmentModel,
        model_kwargs: dict[str, Any] | None = None,
        model_training_kwargs: dict[str, Any] | None = None,
        validator_class: type[Validator] = Validator,
        validator_kwargs: dict[str, Any] | None = None,
        validator_training_kwargs: dict[str, Any] | None = None,
        planner_class: type[Planner] = Planner,
        planner_kwargs: dict[str, Any] | None = None,
        acceptance_class: type[AcceptanceRule] | None = None,
        acceptance_kwargs: dict[str, Any] | None = None,
        imagined_kwargs: dict[str, Any] | None = None,
        recent_buffer_kwargs: dict[str, Any] | None = None,
        frame_stack: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        **deprecated_kwargs: Any,
    ) -> None:
        check_sb3_internals()
        switches = {name: value for name, value in locals().items() if name in SWITCH_NAMES}
        for name, value in switches.items():
            setattr(self, name, value)
        model_class = resolve_model_class(model_class)
        self.model_class, self.validator_class, self.planner_class = model_class, validator_class, planner_class
        self.validator_kwargs = dict(validator_kwargs or {})
        self.acceptance_class, self.acceptance_kwargs = acceptance_class, dict(acceptance_kwargs or {})
        # the groups as given, with the deprecated flat keywords moved into them (saved as given, as SB3 saves policy_kwargs)
        grouped, legacy = settings_module.split_legacy(deprecated_kwargs)
        if grouped:
            raise TypeError(f"DynaDQN.__init__() got unexpected keyword arguments {sorted(grouped)}")
        arguments = locals()
        given = {group: arguments[group] for group in GROUPS}
        merged = settings_module.grouped({**given, **legacy})  # each group's dict with its flat names of 0.1 moved in
        for group in GROUPS:
            setattr(self, group, dict(merged.get(group) or {}))
        self.settings = settings_module.resolve(
            switches, given, legacy, stacklevel=3, unchecked=unchecked_groups(model_class, planner_class)
        )
        settings_module.check_acceptance_class(acceptance_class)
        settings_module.check_dqn_settings(
            self.settings, exploration_initial_eps, exploration_final_eps, optimize_memory_usage, n_steps, replay_buffer_class
        )
        if _init_setup_model:  # an explicit check before SB3's assertion on the action space
            env = maybe_make_env(env, verbose)
            if env is not None and not isinstance(env.action_space, spaces.Discrete):
                raise TypeError(f"DynaDQN needs a Discrete action space, got {env.action_space}")
        super().__init__(policy, env, **{name: arguments[name] for name in DQN_PARAMETERS}, _init_setup_model=False)
        self.frame_stack = frame_stack if frame_stack is not None else detect_frame_stack(self.env)
        if replay_buffer_class is None:  # chosen now that the frame stack is known; SB3 builds it in _setup_model
            self.replay_buffer_class, n_stack = default_replay_buffer(
                getattr(self, "observation_space", None), self.frame_stack, frame_stack is None, self.planning_enabled,
                self.settings.imagined.buffer_size is not None, optimize_memory_usage, n_steps,
            )  # fmt: skip
            if n_stack:
                self.replay_buffer_kwargs = {"n_stack": n_stack, **self.replay_buffer_kwargs}
        # counters of the Dyna loop: plain attributes, so save/load and continuation keep them
        self._n_model_updates = self._n_imagined = 0
        self.imagined_updates = ImaginedUpdates(imagined_train_freq or 1, self.settings.imagined.update_schedule, planning_freq)
        self._next_model_update = self._next_plan = self.settings.model_training.learning_starts
        self._dynamics_healthy = True
        # T (or the calibrated rule's latest), K of the next round (adaptive_horizon moves it), and the model updates
        # made before the current G was created (a divergence re-creates it)
        self._acceptance_threshold, self._round_horizon, self._curriculum_start = validator_threshold, planning_horizon, 0
        self._dyna_rng = np.random.default_rng(seed)
        self.diagnostics = PlanningDiagnostics()
        if _init_setup_model:
            if self.planning_enabled:
                check_fits_env(self)  # before any training: frame layout and preset fit, an emulator exists where asked for
            self._setup_model()

    def __getattr__(self, name: str) -> Any:
        return read_legacy_attribute(self, name)  # reached only when normal lookup fails: the flat names of 0.1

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
        rule_needs_truth = self.acceptance_class is not None and self.acceptance_class.needs_ground_truth
        return self.planning_enabled and (
            self.planning_model == "emulator" or bool(self.ground_truth_acceptance) or self.ground_truth_metrics or rule_needs_truth
        )

    @classmethod
    def check_settings(cls, settings: dict[str, Any]) -> None:
        """Validate DynaDQN keyword arguments without an environment (YAML files before training); raises naming the first bad one."""
        check_settings(settings)

    def _setup_model(self) -> None:
        restore_saved_settings(self)  # the grouped settings from what load() restored (0.1 zips included)
        super()._setup_model()
        self.sa_schedule = SAGreedySchedule(self.exploration_initial_eps, self.exploration_final_eps, self.sa_beta)
        if not self.planning_enabled:
            return
        if isinstance(self.observation_space, spaces.Dict):
            raise TypeError("Planning needs Box or Discrete observations, got a Dict space: set planning_horizon=0")
        imagined = self.settings.imagined
        if imagined.buffer_size is not None:
            self.replay_buffer.use_imagined_buffer(imagined.buffer_size, imagined.batch_fraction)  # type: ignore[attr-defined]
        self.frame_spec = spec = FrameSpec(self.observation_space, self.frame_stack, self.frame_loss_clip)
        self.recent_buffer = RecentRealBuffer(
            self.settings.recent_buffer.buffer_size, spec, self.n_envs, keep_snapshots=self.needs_emulator
        )
        self._build_dynamics()
        self._start_snapshots: list[bytes] | None = None

    def _build_dynamics(self) -> None:
        """G, D, their optimizers, the trainer and the planner, freshly initialised (``sb3_dyna.dynamics``)."""
        build_dynamics(self)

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
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ):
        if self.uses_learned_model:
            # the model-learning callback is internal, first, and created here because callbacks are not saved
            user_callbacks = callback if isinstance(callback, list) else ([] if callback is None else [callback])
            callback = [ModelLearningCallback()] + [c if isinstance(c, BaseCallback) else ConvertCallback(c) for c in user_callbacks]
        if reset_num_timesteps:
            self._next_model_update = self._next_plan = self.settings.model_training.learning_starts
            self.imagined_updates.reset()
        env_reset = reset_num_timesteps or self._last_obs is None  # when SB3's _setup_learn resets the environment
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if env_reset and self.planning_enabled:
            self.recent_buffer.end_episodes()  # the recorded episodes were cut by the reset
        if self.needs_emulator:
            assert self.env is not None
            self.planner.emulator = emulator = make_emulator(self.env, self.emulator_class)
            # the states that produced self._last_obs: the start states of the next real transitions
            self._start_snapshots = [emulator.snapshot(i) for i in range(self.n_envs)]
        return result

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:  # type: ignore[override]
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.planning_enabled:
            # read back the row SB3 just wrote: same terminal-observation and normalisation handling
            row = (replay_buffer.pos - 1) % replay_buffer.buffer_size
            obs, next_obs = stored_transition(replay_buffer, row)
            rewards = replay_buffer.rewards[row]  # RecentRealBuffer clips them, and warns once when it had to
            truncated = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
            actions, terminations = replay_buffer.actions[row], dones & ~truncated  # what the termination head learns
            self.recent_buffer.add(obs, next_obs, actions, rewards, dones, self._start_snapshots, terminations=terminations)
            if self._start_snapshots is not None:  # after the step (and any reset): the states of new_obs
                emulator = self.planner.emulator
                assert emulator is not None
                self._start_snapshots = [emulator.snapshot(i) for i in range(self.n_envs)]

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
    def calibrated_acceptance(self) -> bool:
        """The acceptance threshold is calibrated on held-out real frames (``validator_acceptance``; ``"auto"``: for
        observations that are not images)."""
        mode = self.validator_acceptance
        return mode == "calibrated" or (mode == "auto" and not self.frame_spec.is_image)

    @property
    def model_update_due(self) -> bool:
        """A round of model and validator training is due: every ``train_freq`` steps from ``learning_starts`` (``model_training_kwargs``)."""
        return self.uses_learned_model and self.num_timesteps >= self._next_model_update

    @property
    def planning_due(self) -> bool:
        """A planning round is due: every ``planning_freq`` steps, once a healthy model has been trained."""
        if not self.planning_enabled or self.num_timesteps < self._next_plan:
            return False
        return self._n_model_updates > 0 and self._dynamics_healthy if self.uses_learned_model else True

    def train_dynamics(self) -> None:
        """One training round of the environment model (eq. 4) and then of the validator (eq. 6)."""
        assert self.trainer is not None  # a learned model has one
        self._next_model_update = self.num_timesteps + self.settings.model_training.train_freq
        result = self.trainer.training_round(
            self.settings.model_training,
            self.settings.validator_training,
            self._n_model_updates - self._curriculum_start,  # a re-created model starts the curriculum over
            self._acceptance_threshold,
            self.calibrated_acceptance,
            self._dyna_rng,
        )
        if result is None:  # no window of the stage's length stored yet
            return
        if result.diverged:
            self._recover_dynamics()
            return
        self._n_model_updates += self.settings.model_training.gradient_steps
        self._dynamics_healthy = True
        if result.threshold is not None:  # the calibrated rule's new T
            self._acceptance_threshold = self.planner.threshold = result.threshold
        with_termination = bool(getattr(self.env_model, "predict_termination", True))  # a head of the model's own: logged
        for key, value in result.metrics.items():
            if key != "termination_loss" or with_termination:
                self.logger.record(f"dyna/{key}", value)
        self.logger.record("dyna/model_updates", self._n_model_updates)
        if "validator_loss" in result.metrics:
            self.logger.record("dyna/validator_threshold", self._acceptance_threshold)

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

    def plan(self) -> ImaginedTransitions | None:
        """
        One planning round: m start states from the recent buffer, batched rollouts of up to K steps, the accepted
        transitions written into the replay buffer and returned (None while there are no start states yet).
        """
        context_frames = getattr(self.env_model, "context_frames", None)  # a model with memory asks for earlier frames
        starts = self.recent_buffer.sample_starts(self.n_rollouts, self._dyna_rng, context_frames)
        if starts is None:
            return None
        start, snapshots = starts
        self.policy.set_training_mode(False)
        for network in [network for network in (self.env_model, self.validator) if network is not None]:
            network.eval()
        self.planner.horizon = self._round_horizon
        epsilon = self.planner.exploration_rate(self.exploration_rate)
        imagined = self.planner.rollout(
            start.obs, start.reward_history, start.previous_actions, epsilon, self._dyna_rng, snapshots, context=start
        )
        inserted, finite = self.replay_buffer.add_imagined_round(imagined)  # type: ignore[attr-defined]
        self._n_imagined += inserted
        if self.imagined_train_freq and self.num_timesteps > self.learning_starts:
            self.imagined_updates.owe(inserted)
        recent, full = self.recent_buffer, self.n_rollouts * self.planning_horizon
        written = recent.steps >= 0
        self.diagnostics.record_round(
            imagined, start.actions[:, 0], finite, recent.rewards[written], recent.terminations[written], self.logger
        )
        self.diagnostics.log_round(imagined, epsilon, self.planner.horizon, full, self._n_imagined, self.logger)
        if self.adaptive_horizon:
            depth = imagined.rollout_lengths.copy()
            depth[imagined.rollouts[imagined.dones.astype(bool)]] = self.planner.horizon  # ended by a termination, not rejected
            self._round_horizon = next_planning_horizon(depth, self.planner.horizon, self.planning_horizon)
        return imagined

    @property
    def acceptance_threshold(self) -> float:
        """T as planning uses it now: ``validator_threshold``, or the calibrated rule's latest threshold."""
        return self._acceptance_threshold

    @property
    def n_imagined(self) -> int:
        """Imagined transitions injected into the replay buffer so far."""
        return self._n_imagined

    @property
    def n_model_updates(self) -> int:
        """Gradient steps of the environment model so far (the curriculum's clock)."""
        return self._n_model_updates

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        extra_steps = self.imagined_updates.take(self.num_timesteps) if self.planning_enabled else 0
        super().train(gradient_steps + extra_steps, batch_size)
        if isinstance(self.replay_buffer, DynaReplayBuffer):
            fraction = self.replay_buffer.pop_imagined_fraction()
            if fraction is not None:
                self.logger.record("dyna/imagined_fraction_sampled", fraction)
            self.logger.record("dyna/extra_gradient_steps", extra_steps)


# the keyword arguments DynaDQN passes on to SB3's DQN unchanged
DQN_PARAMETERS = tuple(
    name for name in inspect.signature(DQN.__init__).parameters if name not in ("self", "policy", "env", "_init_setup_model")
)

DynaDQN.__doc__ = DYNADQN_DOC.replace("{dyna_settings}", settings_module.param_docs())
