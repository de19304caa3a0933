"""
A sampling world model for MinAtar-sized binary frames, grey Atari frames and state vectors: one next frame *drawn*
from what the game can produce, not the mean of those outcomes.

A deterministic model of a game with random spawns or hidden timers predicts the average next frame, a frame the
emulator never produces (half a car, a faint enemy in every free row). Here the randomness of a step lives in a
discrete latent, trained winner-takes-all and drawn from a learned prior when planning
(``sb3_dyna.outcome_mixture``). The networks, one per kind of observation: ``SampledDynamics`` for binary frames
(``sb3_dyna.binary_frame_dynamics``), ``PixelSampledDynamics`` for grey frames (``sb3_dyna.grey_frame_dynamics``),
``VectorSampledDynamics`` for state vectors (``sb3_dyna.vector_dynamics``). ``SampledWorldModel`` puts the one that
fits the observation behind ``sb3_dyna.interfaces.WorldModel``, so that ``DynaDQN(..., model_class="sampled")``
plans with it. The model keeps its own frame history (from the recent real buffer at a rollout's start, from its
own draws after), so the Q-network's observation is unchanged.
"""

import inspect
from typing import Any

import torch as th
from torch import nn

from sb3_dyna.binary_frame_dynamics import SampledDynamics
from sb3_dyna.buffers import Windows
from sb3_dyna.frames import FrameSpec
from sb3_dyna.grey_frame_dynamics import PixelSampledDynamics
from sb3_dyna.interfaces import ModelLoss, ModelState, SimulatedStep, WorldModel
from sb3_dyna.outcome_mixture import OutcomeMixture
from sb3_dyna.vector_dynamics import VectorSampledDynamics


class SampledWorldModel(WorldModel):
    """
    The sampling world model behind DynaDQN's ``WorldModel`` interface (``model_class=SampledWorldModel``), for
    binary image frames (MinAtar: ``SampledDynamics``), grey image frames (Atari: ``PixelSampledDynamics``) and state
    vectors (classic control: ``VectorSampledDynamics``). Where the observation is a frame stack (Atari's four
    frames), the model reads the newest frame of it and its own history, and its next observation is the stack
    shifted by the drawn frame, so the Q-network sees what it sees on real data.
    Its memory in a rollout (``ModelState.memory``) is the tuple (the frames before the newest
    ``(B, history - 1, *frame_shape)``, the previous action ``(B,)``, the episode step ``(B,)``); the previous action
    matters because MinAtar itself repeats it with probability 0.1 (sticky actions).

    Training (``loss``) is teacher-forced: every step of a real window is one example, its inputs the real frames
    before it, so a K-step window gives K examples and the curriculum's horizon only sets how many. Rewards and
    terminations are trained with the weights of ``OutcomeMixture``; a window ended by a time limit holds no
    termination (the recent buffer keeps truncations apart), so truncations are never learned as terminations.

    :param spec: the frame layout (binary or grey image frames, with or without a frame stack, or vectors, one frame per observation)
    :param n_actions: the number of discrete actions
    :param history: frames the model reads, the newest included (the recent buffer gives ``history - 1`` earlier
        ones); None: 4 for images (MinAtar's timers and moving objects), 1 for vectors (a classic-control state is
        the whole state)
    :param arch: the validator's architecture preset (``Validator`` reads it from ``model_kwargs``); this model has
        its own architecture
    :param min_cell_confidence: the model vouches for a drawn frame (``SimulatedStep.sure``, which the validator's
        acceptance rule and ``ground_truth_acceptance="frame"`` also ask for; accept-all does not) only when every
        cell of it is at least this sure, max(p, 1 - p) under the drawn outcome; 0 (the default): every draw;
        otherwise in (0.5, 1); on grey frames, the probability of each pixel's drawn level. The model's own doubt ranks its draws better than the validator does: on eight
        online models' own play (four games), ROC AUC 0.77-0.88 for the draw being the real frame against D's
        0.72-0.81 (``benchmarks/self_judgment.py``). Vectors have no cells to doubt (0 only). Each draw's value is
        in ``SimulatedStep.extras["cell_confidence"]`` for an acceptance rule of your own
    :param dynamics_kwargs: the other arguments of ``SampledDynamics`` (``n_outcomes``, ``hidden``, ``time_bits``,
        ``reward_weight``, ``termination_weight``, ``head_time_bits``, ``spread``, ``event_frame_weight``,
        ``calibrated_outcomes``, ``frame_prior``, ``event_first``, ``keep_unsure``, ``one_cell``, ``time_periods``), of
        ``PixelSampledDynamics`` (the same but ``head_time_bits``, ``frame_prior``, ``event_first``, ``keep_unsure``,
        ``one_cell`` and ``time_periods``; ``min_log_scale``) or of ``VectorSampledDynamics``
        (the same but ``head_time_bits``, ``event_frame_weight``, ``frame_prior``, ``event_first``, ``keep_unsure``,
        ``one_cell`` and ``time_periods``; ``min_std``)
    """

    def __init__(
        self,
        spec: FrameSpec,
        n_actions: int,
        history: int | None = None,
        arch: str = "auto",
        min_cell_confidence: float = 0.0,
        **dynamics_kwargs,
    ) -> None:
        super().__init__(spec, n_actions)
        number = not isinstance(min_cell_confidence, bool) and isinstance(min_cell_confidence, (int, float))
        if not number or not (min_cell_confidence == 0 or 0.5 < min_cell_confidence < 1):
            raise ValueError(
                f"model_kwargs['min_cell_confidence']={min_cell_confidence!r} must be 0 (off) or in (0.5, 1): the "
                "least max(p, 1 - p) a drawn frame's cells may have for the model to vouch for it (every cell is at "
                "least 1/2 sure), e.g. 0.99"
            )
        self.min_cell_confidence = float(min_cell_confidence)
        binary_frames = spec.kind == "binary" and spec.is_image
        grey_frames = spec.kind == "pixels" and spec.is_image
        if not (binary_frames or grey_frames or spec.kind == "vector") or (not grey_frames and spec.n_stack != 1):
            raise ValueError(
                "model_class=SampledWorldModel models binary image frames (MinAtar) or state vectors without a frame "
                f"stack, or grey image frames (Atari) with or without one; got {spec.kind} frames of shape "
                f"{spec.obs_shape} with frame_stack={spec.n_stack}. Use the default model_class (EnvironmentModel) for "
                "these observations."
            )
        if spec.kind == "vector" and self.min_cell_confidence:
            raise ValueError(
                f"model_kwargs['min_cell_confidence']={min_cell_confidence!r}: state vectors have no cells to doubt (their "
                "draws are a Gaussian's mean, always vouched for); leave it at 0 for vector observations"
            )
        history = (1 if spec.kind == "vector" else 4) if history is None else history
        if not isinstance(history, int) or history < 1:
            raise ValueError(f"model_kwargs['history']={history!r} must be an integer >= 1 (the frames the model reads)")
        self.history = history
        self.context_frames = history - 1
        dynamics_class = SampledDynamics if binary_frames else PixelSampledDynamics if grey_frames else VectorSampledDynamics
        fixed = {"self", "n_channels", "n_actions", "height", "width", "history", "size"}  # given by the spec
        accepted = sorted(set(inspect.signature(dynamics_class.__init__).parameters) - fixed)
        unknown = sorted(set(dynamics_kwargs) - set(accepted))
        if unknown:
            raise ValueError(
                f"model_kwargs {unknown} are not settings of model_class=SampledWorldModel's {dynamics_class.__name__} "
                f"(for {'binary image' if binary_frames else 'grey image' if grey_frames else 'state vector'} frames); accepted: "
                f"{', '.join(['history', 'arch', 'min_cell_confidence', *accepted])}"
            )
        self.dynamics: OutcomeMixture
        if binary_frames or grey_frames:
            channels, height, width = spec.frame_shape
            image_class = SampledDynamics if binary_frames else PixelSampledDynamics
            self.dynamics = image_class(channels, n_actions, height, width, history, **dynamics_kwargs)
        else:
            self.dynamics = VectorSampledDynamics(spec.frame_size, n_actions, history, **dynamics_kwargs)
        if isinstance(self.dynamics, PixelSampledDynamics) and self.min_cell_confidence >= self.dynamics.surest_level():
            raise ValueError(
                f"model_kwargs['min_cell_confidence']={min_cell_confidence!r}: on grey frames a pixel's drawn level is at "
                f"most {self.dynamics.surest_level():.3f} sure (a logistic at the smallest scale, min_log_scale="
                f"{self.dynamics.min_log_scale}), so the model would never vouch for a frame; use a lower value"
            )

    def parameter_groups(self, outcome_learning_rate: float) -> list[dict[str, Any]]:
        """
        The frames' parameters first (the curriculum's learning rate), then the outcome heads' at
        ``outcome_learning_rate``, as ``EnvironmentModel``'s ``TransitionOutcome``: on CartPole at the default 2e-4
        for everything the termination head lagged (35% of the true terminations missed, 9 return after 20k steps).
        """
        heads = {id(p) for module in self.dynamics.head_modules() for p in module.parameters()}
        return [
            {"params": [p for p in self.parameters() if id(p) not in heads]},
            {"params": [p for p in self.parameters() if id(p) in heads], "lr": outcome_learning_rate},
        ]

    def outcome_modules(self) -> list[nn.Module]:
        """The heads that read the reward and termination off the transition's frames (none with ``event_first``: its
        event head reads the trunk)."""
        return [] if self.dynamics.event_first else self.dynamics.head_modules()

    def outcome_loss(self, windows: Windows) -> th.Tensor:
        """
        The outcome heads' weighted cross-entropies (``OutcomeMixture.head_loss``).

        :param windows: one-step real windows with their history, tensors on the device
        :return: the reward's and the termination's losses summed (batch means, differentiable)
        """
        w: Any = windows  # tensors, as the trainer passes them
        reward_loss, termination_loss = self.dynamics.head_loss(
            self._newest(w.obs), w.next_frames[:, 0], w.actions[:, 0], w.episode_steps, w.rewards[:, 0], w.terminations[:, 0]
        )
        return reward_loss + termination_loss

    def _newest(self, obs: th.Tensor) -> th.Tensor:
        """The newest frame of each observation (the observation itself without a frame stack)."""
        newest = self.spec.newest(obs)
        assert isinstance(newest, th.Tensor)  # tensors in, tensors out
        return newest

    def start(self, obs: th.Tensor, reward_history: th.Tensor, context: Windows | None = None) -> ModelState:
        if context is None or context.history is None or context.episode_steps is None:
            raise ValueError("SampledWorldModel starts from windows with their history (WorldModel.context_frames)")
        c: Any = context  # tensors, as the planner and the trainer pass them
        return ModelState(obs, (c.history, c.previous_actions, c.episode_steps))

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        history, previous, episode_steps = state.memory
        frames = th.cat([history, self._newest(state.obs)[:, None]], 1)
        draw = self.dynamics.sample(frames, previous, actions, episode_steps)
        frame = draw.frame.to(state.obs.dtype)
        memory = (frames[:, 1:], actions, episode_steps + 1)
        # the outcome is drawn with the frame (read from it, or its event): the model vouches for the frame's cells
        sure = draw.confidence >= self.min_cell_confidence
        extras = {"cell_confidence": draw.confidence}
        next_state = ModelState(self.spec.shift(state.obs, frame), memory)  # a frame stack shifts; one frame is replaced
        return SimulatedStep(frame, draw.reward, draw.terminated, sure, next_state, extras)

    def loss(self, windows: Windows) -> ModelLoss:
        if windows.history is None or windows.episode_steps is None:
            raise ValueError("SampledWorldModel trains on windows with their history (WorldModel.context_frames)")
        w: Any = windows  # tensors, as the trainer passes them
        horizon = w.actions.shape[1]
        # the real frames of the window in order: the start's history, its frame, then each next frame
        sequence = th.cat([w.history, self._newest(w.obs)[:, None], w.next_frames[:, :-1]], 1)
        n = self.history
        frames = th.stack([sequence[:, k : k + n] for k in range(horizon)], 1).flatten(0, 1)
        previous = th.cat([w.previous_actions[:, None], w.actions[:, :-1]], 1).flatten()
        steps = (w.episode_steps[:, None] + th.arange(horizon, device=frames.device)).flatten()
        parts = self.dynamics.loss(
            frames,
            previous,
            w.actions.flatten(),
            steps,
            w.next_frames.flatten(0, 1),
            w.rewards.flatten(),
            w.terminations.flatten(),
        )
        return ModelLoss(parts["loss"], parts["frame"], parts["reward"], parts["termination"], None)
