"""
What the sampling models share (``OutcomeMixture``): the randomness of a step in a discrete latent ``z``, one
categorical of ``n_outcomes`` classes; one next frame (or state) per class, all decoded in one pass; a learned prior
over the classes, from which planning draws ``z``; and the loss weights and decision rule of the outcome heads,
which the subclasses build to read the transition's frames for its reward class and termination (with
``event_first``, an event head on the trunk instead).

In training the outcome that explains the real next frame best learns it (winner-takes-all, with a small
``spread`` to every outcome; ``PixelSampledDynamics`` draws the winner from the exact posterior
q(z | x) = prior(z) p(x | z) / p(x)), and the prior learns which outcome wins. With one categorical the exact
negative log-likelihood ``-log sum_z prior(z) p(x | z)`` is cheap, so the bits per frame (``log_likelihood_bits``)
are exact, not a bound. Two other ways failed on the coin-flip test of ``tests/test_sampled_model.py``: an amortised
posterior network with straight-through samples (DreamerV2's) collapsed within a few hundred updates (its gradient
was about 1/3000 of the decoder's, and the latent went unused), and the exact mixture's soft gradient kept all
outcomes identical (a symmetric saddle at the averaged frame). The likelihood of one outcome is the subclass's:
per-cell Bernoulli
(``sb3_dyna.binary_frame_dynamics``), a discretised logistic per pixel (``sb3_dyna.grey_frame_dynamics``), a
diagonal Gaussian (``sb3_dyna.vector_dynamics``).
"""

import math
from typing import Any, NamedTuple

import torch as th
import torch.nn.functional as F
from torch import nn

# reward classes of the clipped reward: index 0, 1, 2 <-> -1, 0, +1
REWARD_VALUES = (-1.0, 0.0, 1.0)
# a step's event (``event_first``): its reward class and whether it ends the episode, index 2 * reward class + terminated
N_EVENTS = 2 * len(REWARD_VALUES)


class Draw(NamedTuple):
    """One drawn next step per row (``OutcomeMixture.sample``)."""

    frame: th.Tensor  # (B, *frame_shape) floats: the drawn outcome's frame
    reward: th.Tensor  # (B,) in {-1, 0, 1}
    terminated: th.Tensor  # (B,) bool
    confidence: th.Tensor  # (B,) the drawn frame's least sure cell: the probability of its drawn value (1: no doubt to read)


def least_sure_cell(logits: th.Tensor, frame_dims: int = 3, drawn: th.Tensor | None = None) -> th.Tensor:
    """log of the least sure cell of each frame of Bernoulli ``logits``: min over the last ``frame_dims`` dimensions
    of the log-probability of each cell's value, -softplus(-logit) for a 1 and -softplus(logit) for a 0 (in log
    space, so that sure cells do not round to 1 and tie).

    :param drawn: the frame's values (None: each cell's mode, where it is log max(p, 1 - p) = -softplus(-|logit|))
    """
    signed = logits.abs() if drawn is None else logits * (2.0 * drawn.to(logits.dtype) - 1.0)
    return (-F.softplus(-signed)).flatten(-frame_dims).amin(-1)


def reward_classes(reward: th.Tensor) -> th.Tensor:
    """The clipped reward's class index: -1, 0, +1 -> 0, 1, 2 (``REWARD_VALUES``)."""
    return (reward.float().clamp(-1.0, 1.0).round() + 1.0).long()


def reward_values(classes: th.Tensor, dtype: th.dtype) -> th.Tensor:
    """The reward of each class index, 0, 1, 2 -> -1, 0, +1 (computed on the device: no table copied per call)."""
    return (classes - 1).to(dtype)


def step_bits(episode_steps: th.Tensor, n_bits: int) -> th.Tensor:
    """``(B, n_bits)`` the low ``n_bits`` binary digits of each episode step (0 or 1, integers): timers that are
    functions of the frame count, and their power-of-two moduli, read off them."""
    return (episode_steps.long()[:, None] >> th.arange(n_bits, device=episode_steps.device)) & 1


def step_phases(episode_steps: th.Tensor, max_period: int) -> th.Tensor:
    """``(B, 2 * (max_period - 2))`` the cosine and sine of each episode step's phase in every period 3 to
    ``max_period`` (none below 3). A timer that restarts every ``m`` frames from the episode's start fires at one
    phase of period ``m``, which the binary digits of ``step_bits`` only show for powers of two (MinAtar
    SpaceInvaders' aliens shoot every 10 frames); the phase is taken modulo ``m`` on integers first, so it stays
    exact however long the episode."""
    periods = th.arange(3, max_period + 1, device=episode_steps.device)
    angle = (episode_steps.long()[:, None] % periods).double() * (2 * math.pi) / periods
    return th.cat([th.cos(angle), th.sin(angle)], 1).float()


def check_sizes(**sizes: Any) -> None:
    """Each of ``model_kwargs``' sizes an integer >= 1, or an error naming it."""
    for name, value in sizes.items():
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"model_kwargs['{name}']={value!r} must be an integer >= 1")


class OutcomeMixture(nn.Module):
    """
    What the frame and the vector networks share: a mixture over ``n_outcomes`` next frames with a learned prior,
    trained winner-takes-all, drawn by its prior, and the outcome heads read from the transition's frames.

    Rare outcomes (a reward, the end of an episode) count through loss weights on the heads rather than through
    oversampling: batches with a quarter of events taught the prior that events are common (Asterix offline: 17
    points of one-step validity lost, six times too many rewards drawn), while the heads' weights move only their
    decision, which ``decide`` can undo.

    A subclass gives ``outcome_frames`` (the prior and each outcome's parameters), ``_per_outcome`` (each
    outcome's log-likelihood of a real next frame), ``_draw`` (the frame of a drawn outcome) and ``outcome_logits``.
    """

    reward_weight: float
    termination_weight: float
    spread: float
    event_frame_weight: float = 1.0
    calibrated_outcomes: bool = False
    event_first: bool = False  # SampledDynamics: the event drawn first, then the frame (``_event_first_*``)

    def outcome_frames(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, Any]:
        """The prior's log-probabilities ``(B, n_outcomes)`` and the outcomes' parameters."""
        raise NotImplementedError

    def outcome_logits(
        self, newest_frame: th.Tensor, next_frame: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """Reward logits ``(B, 3)`` over the clipped rewards (-1, 0, +1) and the termination logit ``(B,)``."""
        raise NotImplementedError

    def _per_outcome(self, outcomes: Any, next_frame: th.Tensor) -> th.Tensor:
        """``(B, n_outcomes)`` log p(next_frame | z), in nats."""
        raise NotImplementedError

    def _draw(self, outcomes: Any, z: th.Tensor, newest: th.Tensor) -> th.Tensor:
        """The next frame of outcome ``z`` ``(B,)`` of each row, as floats (``newest``: the frame before the step)."""
        raise NotImplementedError

    def _confidence(self, outcomes: Any, z: th.Tensor, frame: th.Tensor) -> th.Tensor:
        """``(B,)`` how sure outcome ``z`` is of the ``frame`` drawn from it (``_draw``), in (0, 1]; ones where its
        parameters hold no doubt to read."""
        return th.ones(len(z), device=z.device)

    def _event_first_loss(
        self, inputs: tuple[th.Tensor, ...], next_frame: th.Tensor, reward: th.Tensor, terminated: th.Tensor
    ) -> dict[str, th.Tensor]:
        """``loss`` of a subclass that draws the event first (``event_first``; the inputs as ``outcome_frames``')."""
        raise NotImplementedError

    def _event_first_sample(self, inputs: tuple[th.Tensor, ...], generator: th.Generator | None) -> Draw:
        """``sample`` of a subclass that draws the event first."""
        raise NotImplementedError

    def _event_first_bits(self, inputs: tuple[th.Tensor, ...], next_frame: th.Tensor) -> th.Tensor:
        """``log_likelihood_bits`` of a subclass that draws the event first."""
        raise NotImplementedError

    def head_modules(self) -> list[nn.Module]:
        """The outcome heads' modules (they train at their own learning rate: ``SampledWorldModel.parameter_groups``)."""
        raise NotImplementedError

    def observe(self, next_frame: th.Tensor) -> None:
        """What a subclass learns from a batch of real next frames outside the gradient (``loss`` calls it)."""

    def _log_likelihood(self, log_prior: th.Tensor, outcomes: Any, next_frame: th.Tensor) -> th.Tensor:
        """``(B,)`` log p(next_frame) = log sum_z prior(z) p(x | z), in nats."""
        return th.logsumexp(log_prior + self._per_outcome(outcomes, next_frame), 1)

    def _class_weights(self, reward_class: th.Tensor, terminated: th.Tensor, dtype: th.dtype) -> tuple[th.Tensor, th.Tensor]:
        """Each row's loss weight for its reward class (``reward_weight`` where it scored) and for its termination."""
        reward_w = th.where(reward_class != 1, self.reward_weight, 1.0).to(dtype)
        return reward_w, th.where(terminated.bool(), self.termination_weight, 1.0).to(dtype)

    def _reward_shift(self, like: th.Tensor) -> th.Tensor:
        """``(3,)`` log of each reward class's loss weight, what calibration takes off its logit (``decide``)."""
        classes = th.arange(len(REWARD_VALUES), device=like.device)
        return th.where(classes != 1, math.log(self.reward_weight), 0.0).to(like.dtype)

    def _winner(self, log_prior: th.Tensor, per_outcome: th.Tensor) -> th.Tensor:
        """``(B,)`` the outcome that learns each real frame: the one that explains it best."""
        return per_outcome.argmax(1)

    def _frame_loss(self, log_prior: th.Tensor, outcomes: Any, next_frame: th.Tensor, event: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        The frames' loss (the winner's negative log-likelihood and the prior's cross-entropy on it, nats, batch
        mean) and the spread term.

        :param event: ``(B,)`` whether the transition scored or ended the episode (``event_frame_weight``)
        """
        per_outcome = self._per_outcome(outcomes, next_frame)  # (B, n_outcomes) log p(x | z)
        # the frames learn winner-takes-all (multiple-choice learning): the outcome that explains the real frame best
        # takes its gradient, so outcomes specialise; under the exact mixture likelihood alone they stay identical
        # (a symmetric saddle: equal outcomes get equal responsibilities and move together). A small share of the
        # gradient reaches every outcome so none dies; the prior learns which outcome wins.
        winner = self._winner(log_prior.detach(), per_outcome.detach())
        frame_terms = -per_outcome.gather(1, winner[:, None]).squeeze(1) + F.nll_loss(log_prior, winner, reduction="none")
        # the frames of rare events (a reward, an episode's end) can weigh more too: a rewarded row is only valid
        # when its frame is (Asterix offline: none of the drawn rewarded frames was one the game could produce)
        frame_loss = (th.where(event, self.event_frame_weight, 1.0).to(log_prior.dtype) * frame_terms).mean()
        return frame_loss, -self.spread * per_outcome.mean(1).mean()

    # ---- training -------------------------------------------------------------------------------------------------

    def loss(
        self,
        frames: th.Tensor,
        previous_actions: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        next_frame: th.Tensor,
        reward: th.Tensor,
        terminated: th.Tensor,
    ) -> dict[str, th.Tensor]:
        """
        The training loss of one batch of real transitions (inputs as ``outcome_frames``).

        :param next_frame: ``(B, *frame_shape)`` the real next frame
        :param reward: ``(B,)`` the reward (clipped to [-1, 1] here)
        :param terminated: ``(B,)`` whether the step ended the episode
        :return: ``loss`` (differentiable total), ``frame`` (the winner's negative log-likelihood and the prior's
            cross-entropy on the winner, nats, batch mean), ``reward`` and ``termination`` (weighted
            cross-entropies, batch means); the parts detached
        """
        with th.no_grad():
            self.observe(next_frame)
        if self.event_first:
            return self._event_first_loss((frames, previous_actions, actions, episode_steps), next_frame, reward, terminated)
        log_prior, outcomes = self.outcome_frames(frames, previous_actions, actions, episode_steps)
        reward_class = reward_classes(reward)
        frame_loss, spread = self._frame_loss(log_prior, outcomes, next_frame, (reward_class != 1) | terminated.bool())
        reward_loss, termination_loss = self.head_loss(frames[:, -1], next_frame, actions, episode_steps, reward, terminated)
        total = frame_loss + spread + reward_loss + termination_loss
        parts = {"frame": frame_loss, "reward": reward_loss, "termination": termination_loss}
        return {"loss": total, **{name: value.detach() for name, value in parts.items()}}  # the parts for logging

    def head_loss(
        self,
        newest_frame: th.Tensor,
        next_frame: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        reward: th.Tensor,
        terminated: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        The outcome heads' weighted cross-entropies on the real next frame: teacher-forced, they learn what a real
        transition implies.

        :param newest_frame: ``(B, *frame_shape)`` the newest frame before the step
        :param next_frame: ``(B, *frame_shape)`` the real next frame
        :param actions: ``(B,)`` the step's action
        :param episode_steps: ``(B,)`` frames since the episode began
        :param reward: ``(B,)`` the reward (clipped to [-1, 1] here)
        :param terminated: ``(B,)`` whether the step ended the episode
        :return: the reward's and the termination's losses (batch means, differentiable)
        """
        reward_logits, termination_logit = self.outcome_logits(newest_frame, next_frame, actions, episode_steps)
        reward_class = reward_classes(reward)
        reward_w, termination_w = self._class_weights(reward_class, terminated, reward_logits.dtype)
        reward_loss = (reward_w * F.cross_entropy(reward_logits, reward_class, reduction="none")).mean()
        done = terminated.to(termination_logit.dtype)
        termination_loss = (termination_w * F.binary_cross_entropy_with_logits(termination_logit, done, reduction="none")).mean()
        return reward_loss, termination_loss

    # ---- sampling and likelihood ----------------------------------------------------------------------------------

    @th.no_grad()
    def sample(
        self,
        frames: th.Tensor,
        previous_actions: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        generator: th.Generator | None = None,
    ) -> Draw:
        """
        Draw one next step per row: z from the prior, the frame of that outcome (``_draw``: its mode; the latent
        carries the step's randomness, so the frame stays coherent), then the outcome heads on that frame.

        :param generator: torch generator for z, on the inputs' device (None: torch's global one)
        :return: the next frame ``(B, *frame_shape)`` as floats, the reward ``(B,)`` in {-1, 0, 1}, terminated
            ``(B,)`` bool, and the drawn frame's confidence ``(B,)`` (``_confidence``)
        """
        if self.event_first:
            return self._event_first_sample((frames, previous_actions, actions, episode_steps), generator)
        log_prior, outcomes = self.outcome_frames(frames, previous_actions, actions, episode_steps)
        z = th.multinomial(log_prior.exp(), 1, generator=generator).squeeze(1)
        next_frame = self._draw(outcomes, z, frames[:, -1])
        reward, terminated = self.decide(*self.outcome_logits(frames[:, -1], next_frame, actions, episode_steps))
        return Draw(next_frame, reward, terminated, self._confidence(outcomes, z, next_frame))

    def decide(self, reward_logits: th.Tensor, termination_logit: th.Tensor, calibrated: bool | None = None) -> tuple[th.Tensor, th.Tensor]:
        """
        The reward (the likeliest clipped reward) and whether the step ends the episode (probability above 1/2).

        A head trained with weight ``w`` on a class states it at ``w`` times its odds (the weighted cross-entropy's
        optimum), so at 1/2 the weighted termination head calls a step terminal once its true probability passes
        1 / (1 + w). ``calibrated`` subtracts ``log w`` from the weighted classes' logits first (logit adjustment):
        the weights then shape what the heads learn, not where they decide.

        :param calibrated: None: ``calibrated_outcomes``
        :return: rewards ``(B,)`` in {-1, 0, 1} and terminated ``(B,)`` bool
        """
        if self.calibrated_outcomes if calibrated is None else calibrated:
            reward_logits = reward_logits - self._reward_shift(reward_logits)
            termination_logit = termination_logit - math.log(self.termination_weight)
        return reward_values(reward_logits.argmax(-1), reward_logits.dtype), termination_logit > 0  # p > 0.5 <=> logit > 0

    @th.no_grad()
    def log_likelihood_bits(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor, next_frame: th.Tensor
    ) -> th.Tensor:
        """``(B,)`` the exact -log2 p(next_frame | inputs): bits per frame (a density's, for vectors)."""
        if self.event_first:
            return self._event_first_bits((frames, previous_actions, actions, episode_steps), next_frame)
        log_prior, outcomes = self.outcome_frames(frames, previous_actions, actions, episode_steps)
        return -self._log_likelihood(log_prior, outcomes, next_frame) / math.log(2.0)
