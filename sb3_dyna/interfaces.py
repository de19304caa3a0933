"""
The contracts a researcher implements to plug a component into DynaDQN, and the small types that cross them.

Planning is one loop (``sb3_dyna.planner.Planner.rollout``) over three parts:

- a ``Simulator`` takes the imagined steps: ``LearnedSimulator`` asks a ``WorldModel`` (the method),
  ``EmulatorSimulator`` the real environment restored to each start state (the ceiling, and the ground truth
  that steps beside the learned model with ``ground_truth_metrics``);
- a ``FrameValidator`` scores each imagined frame (the paper's D, eq. 6);
- an ``AcceptanceRule`` decides, step by step, which rollouts go on: the first step it rejects ends a rollout.

Conventions for every tensor that crosses these interfaces: a batch dimension first, on the device of the
networks, observations and frames in *storage form* (what the replay buffer holds: ``uint8`` pixels, the
observation space's dtype for binary and vector frames; ``FrameSpec.to_float`` turns them into network inputs),
actions as integer tensors of shape ``(B,)``, rewards as float tensors on the clipped scale ``[-1, 1]``.
Everything is batched over rollouts: one call per imagined step, never one per rollout.
"""

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import torch as th
from torch import nn

from sb3_dyna.buffers import Windows
from sb3_dyna.frames import FrameSpec


class ModelState(NamedTuple):
    """
    Where a batch of imagined rollouts stands: the observation stacks the agent sees, and the model's own memory.

    :param obs: ``(B, *obs_shape)`` in storage form: what the Q-network chooses from and the validator's context
    :param memory: ``(B, ...)``, or a tuple of such tensors: whatever the model carries from step to step besides
        the stack (``EnvironmentModel``: the clipped rewards of the transitions inside the stack, ``(B, n_stack - 1)``;
        ``SampledWorldModel``: its frame history, the previous action and the episode step; a recurrent model: its
        hidden state). Indexed along the batch dimension only.
    """

    obs: th.Tensor
    memory: th.Tensor | tuple[th.Tensor, ...]

    def select(self, rows: th.Tensor) -> "ModelState":
        """The rollouts ``rows`` (a boolean mask or indices) of the batch."""
        memory = tuple(part[rows] for part in self.memory) if isinstance(self.memory, tuple) else self.memory[rows]
        return ModelState(self.obs[rows], memory)


class SimulatedStep(NamedTuple):
    """One imagined step of a batch of rollouts, in storage form."""

    frame: th.Tensor  # (B, *frame_shape), the next frame
    reward: th.Tensor  # (B,), float, clipped to [-1, 1]
    terminated: th.Tensor  # (B,), bool: the step ends the episode
    sure: th.Tensor  # (B,), bool: the simulator vouches for the step: its outcome (reward, termination), or, for the
    # sampling model with ``min_cell_confidence``, its frame
    next_state: ModelState  # where each rollout stands after the step
    extras: dict[str, th.Tensor] | None = None  # what else a model tells its acceptance rule, each ``(B, ...)``


class ModelLoss(NamedTuple):
    """A world model's training loss and its parts (means per step, detached) for logging."""

    loss: th.Tensor
    frame: th.Tensor
    reward: th.Tensor
    termination: th.Tensor  # zero without a termination head
    first_frame: th.Tensor | None  # the one-step predictions from the real stacks, storage form, detached (the
    # validator's fakes: lent to its round so it needs no forward pass of its own); None: the trainer asks ``step``


class WorldModel(nn.Module, ABC):
    """
    An action-conditional model of the environment: what ``model_class`` must be. It is built as
    ``model_class(frame_spec, n_actions, **model_kwargs)``, trained by ``DynamicsTrainer`` on windows of recent real
    transitions (``loss``) and rolled out by the planner (``start``, then ``step`` again and again). Sampling models
    draw their randomness from torch's generator, which DynaDQN seeds.

    :param spec: the frame layout of the observations
    :param n_actions: the number of discrete actions
    """

    spec: FrameSpec
    #: how many real frames before the newest one of a stack the model reads (0: none, but the episode step): the
    #: recent buffer then gives every window and start its ``history`` and ``episode_steps`` (``Windows``), which
    #: reach ``start`` and ``loss``; None (the default): the model reads the stack alone
    context_frames: int | None = None

    def __init__(self, spec: FrameSpec, n_actions: int) -> None:
        super().__init__()
        self.spec, self.n_actions = spec, n_actions

    def start(self, obs: th.Tensor, reward_history: th.Tensor, context: Windows | None = None) -> ModelState:
        """
        Where rollouts from real stacks begin: the recent buffer gives each start's stack and the clipped rewards
        of the transitions inside it (``(B, n_stack - 1)``); a model with other memory builds it here, from
        ``context`` (the start windows as tensors on the device, with ``history``, ``previous_actions`` and
        ``episode_steps`` when ``context_frames`` asks for them).
        """
        return ModelState(obs, reward_history)

    @abstractmethod
    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        """One imagined step of every rollout in ``state`` with ``actions`` ``(B,)``; called in inference mode."""

    @abstractmethod
    def loss(self, windows: Windows) -> ModelLoss:
        """
        The training loss on real windows of ``K = windows.actions.shape[1]`` transitions (the curriculum's
        horizon): predict from ``windows.obs`` and the actions, compare with ``next_frames``, ``rewards`` and
        ``terminations``. Differentiable; one gradient step of the trainer follows.
        """

    def predict_frames(self, state: ModelState, actions: th.Tensor) -> th.Tensor:
        """The next frames alone, storage form (the validator's fakes); override where that is cheaper than ``step``."""
        return self.step(state, actions).frame

    def parameter_groups(self, outcome_learning_rate: float) -> list[dict[str, Any]]:
        """The optimizer's parameter groups; the trainer sets the first group's learning rate by curriculum stage."""
        return [{"params": list(self.parameters())}]

    def outcome_modules(self) -> list[nn.Module]:
        """
        The modules that read a step's reward and termination off its frames and nothing else of the model, which
        ``outcome_loss`` trains alone (``ModelTrainingSettings.outcome_reset_interval`` re-initialises them and
        retrains them on the recent buffer). []: the model has none apart (the default).
        """
        return []

    def outcome_loss(self, windows: Windows) -> th.Tensor:
        """
        The ``outcome_modules``' loss alone; a model with such modules gives it.

        :param windows: one-step real windows, tensors on the device
        :return: the loss (batch mean, differentiable)
        """
        raise NotImplementedError(f"{type(self).__name__} has no outcome modules apart (outcome_modules)")


class FrameValidator(nn.Module, ABC):
    """
    Judges whether a frame is real or imagined, given the frames before it and the action: what
    ``validator_class`` must be, built as ``validator_class(frame_spec, n_actions, arch, **validator_kwargs)``.
    ``forward`` returns the logit of "real"; the GAN loss of eq. (6) and the probability come with the base class.
    """

    spec: FrameSpec

    @abstractmethod
    def forward(self, context: th.Tensor, frame: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param context: the conditioning frames in storage form (``FrameSpec.context`` of the stack)
        :param frame: the candidate next frame in storage form
        :param actions: ``(B,)``
        :return: ``(B,)`` logits of "real"
        """

    def probability(self, context: th.Tensor, frame: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """D(f_{k+1} | f_{k-2..k}, a) in (0, 1)."""
        return th.sigmoid(self(context, frame, actions))


class JudgedStep(NamedTuple):
    """What an acceptance rule sees of one imagined step of a batch of rollouts (all ``(B,)`` but ``step``)."""

    step: SimulatedStep  # the imagined step
    depth: int  # 0 for the first step of the rollouts, K - 1 for the last
    actions: th.Tensor
    score: th.Tensor  # the validator's probability that the frame is real (all ones without a validator)
    verdict: th.Tensor  # score > the acceptance threshold T (fixed or calibrated); all True without a validator
    correct: th.Tensor | None  # with an emulator beside the model: this frame and all before it are the real ones
    true_reward: th.Tensor | None  # the emulator's clipped reward
    true_terminated: th.Tensor | None  # the emulator's termination


class AcceptanceRule(ABC):
    """
    Decides which imagined steps are accepted: a rollout ends at the first step it rejects, and only accepted
    steps reach the replay buffer. ``acceptance_class(**acceptance_kwargs)`` builds it.
    """

    #: the rule reads ``JudgedStep.correct``: the emulator must step beside the learned model
    needs_ground_truth: bool = False

    @abstractmethod
    def accept(self, judged: JudgedStep) -> th.Tensor:
        """``(B,)`` bool: which of the batch's steps are accepted."""


class Simulator(ABC):
    """What planning steps, behind one interface: the learned model (``LearnedSimulator``) or the emulator."""

    @abstractmethod
    def start(self, obs: th.Tensor, reward_history: th.Tensor, snapshots: list[bytes] | None, context: Windows | None = None) -> ModelState:
        """Rollout states at real start stacks (tensors on the device); an emulator restores ``snapshots``."""

    @abstractmethod
    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        """One step of every rollout in ``state``."""

    def keep(self, rows: th.Tensor) -> None:  # noqa: B027 (a stateless simulator has nothing to drop)
        """Only the rollouts ``rows`` (indices into the batch last stepped) go on; a stateful simulator drops the rest."""
