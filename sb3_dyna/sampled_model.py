"""
A sampling world model for MinAtar-sized binary frames, grey Atari frames and state vectors: one next frame *drawn*
from what the game can produce, not the mean of those outcomes.

A deterministic model of a game with random spawns or hidden timers predicts the average next frame, a frame the
emulator never produces (half a car, a faint enemy in every free row). Here the randomness of a step lives in a
discrete latent ``z``, one categorical of ``n_outcomes`` classes: the decoder gives one coherent frame per class
(all classes in one pass, as output channels), a learned prior gives their probabilities, and planning draws ``z``
from the prior. In training ``z`` is inferred from the real next frame *exactly*: with one categorical, the
posterior q(z | x) = prior(z) p(x | z) / p(x) is a softmax over the classes, and the loss is the exact negative
log-likelihood ``-log sum_z prior(z) p(x | z)`` (a mixture of per-cell Bernoulli frames). An amortised posterior
network with straight-through samples (DreamerV2's) collapsed on these frames within a few hundred updates (its
gradient was about 1/3000 of the decoder's, and the latent went unused); exact inference cannot collapse that way,
and the bits per frame are exact, not a bound. Hidden timers that are functions of the frame count are made
readable by the episode step as binary bit planes; the last ``history`` frames and the previous action (MinAtar's
sticky actions repeat it) come with the inputs.

Data flow of one step::

    last `history` frames + one-hot a_{t-1}, a_t + bits of the episode step --3x3 convs--> h --fc--> u --> planes g
                                         features = h + g
               prior(z | u) over n_outcomes classes;  decoder(features, u) --> n_outcomes frames of logits
               (frame_prior: + a conv net's score of each outcome's drawn frame beside the newest frame and a_t)
    outcome heads: (newest frame, next frame, a_t planes, step bits) --convs--> reward over {-1, 0, +1}, termination
    (event_first: h --conv, fc--> the event e = (reward, termination) drawn first; the prior and the decoder read e)

``SampledDynamics`` is the network (plain tensors in and out, what the offline screen
``benchmarks/sampled_screen.py`` trains), ``PixelSampledDynamics`` its counterpart for grey frames (a discretised
logistic per pixel, strided convs) and ``VectorSampledDynamics`` for state vectors (a Gaussian per outcome); ``SampledWorldModel`` puts it behind ``sb3_dyna.interfaces.WorldModel``,
so that ``DynaDQN(..., model_class=SampledWorldModel)`` plans with it. The model keeps its own frame history (from the
recent real buffer at a rollout's start, from its own draws after), so the Q-network's observation is unchanged.
"""

import inspect
import math
from typing import Any, NamedTuple

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.buffers import Windows
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import ModelLoss, ModelState, SimulatedStep, WorldModel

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


class SampledDynamics(OutcomeMixture):
    """
    Action-conditional next-frame model with a discrete latent for the game's randomness, for binary frames: each
    outcome a frame of per-cell Bernoulli logits.

    :param n_channels: channels of a frame (MinAtar: one per object kind)
    :param n_actions: number of discrete actions
    :param height: frame height in cells
    :param width: frame width in cells
    :param history: frames the model sees, oldest first (at an episode start the first frame repeated)
    :param n_outcomes: classes of the latent, the distinct next frames one input can lead to (MinAtar's measured
        support: at most 2 on Breakout and SpaceInvaders, at most 32 on Asterix and Seaquest)
    :param hidden: channels of the conv layers (the fc layers have ``4 * hidden`` units)
    :param time_bits: bit planes of the episode step: timers that are functions of the frame count (and their power-of-two
        moduli) read off the low bits; steps past ``2 ** time_bits`` wrap around
    :param reward_weight: loss weight of transitions with a nonzero reward
    :param termination_weight: loss weight of terminal transitions
    :param head_time_bits: the outcome heads also read the step's bit planes (Freeway ends on a hidden time
        limit, which no frame shows; with ``event_first`` there are no such heads, and the trunk reads the bits)
    :param spread: the share of the frame loss every outcome gets beside the winner's (``loss``)
    :param event_frame_weight: loss weight of the frames of rewarded and terminal transitions (1: as any frame)
    :param calibrated_outcomes: the heads decide on their probabilities with the loss weights undone (``decide``);
        with ``event_first`` the events are *drawn* at those probabilities (without it, at the weighted ones:
        rewards about ``reward_weight`` times too often), and the bits per frame read them too
    :param frame_prior: channels of a conv net that reads each outcome's frame (beside the newest frame and the
        action) and adds its score to the prior's logit for that outcome (0: the prior reads the trunk only). A
        collision is deterministic, yet the decoder learns it in an outcome of its own (Asterix offline: a rewarded
        step's real frame was some outcome's on 86% of the training steps, but the prior gave those outcomes 0.08);
        the prior then has to learn from a global feature vector where on the grid the player meets the gold, while
        a frame with the gold left under the player is wrong the same way in every cell
    :param event_first: draw the step's event (its clipped reward and whether it ends the episode) first, from a
        head on the trunk, then the frame given the event: the decoder and the prior read the event, and the
        reward and termination are the event's, not read from the drawn frame afterwards. A collision then has its
        own frame in every outcome (trained on the real event), instead of an outcome of its own that the prior
        must find (False: the outcome heads read the drawn frame). Use it with ``calibrated_outcomes=True``
    :param keep_unsure: a drawn cell whose probability lies strictly between ``keep_unsure`` and ``1 - keep_unsure``
        keeps its value in the newest frame instead of taking its mode (0: every cell its mode). Where the game
        redraws many cells at once (Freeway's score gives each of eight cars one of ten trail cells, each about
        1/10 likely), the modes leave every trail off, a frame the game never shows; the unchanged cells are one
        of its outcomes there
    :param one_cell: a channel that holds exactly one cell in every real next frame the model has trained on (the
        player of every MinAtar game; on Breakout the ball and its trail too, on Seaquest the submarine's two
        channels) is drawn as its likeliest cell instead of per-cell modes, after ``keep_unsure`` (which it overrides
        on those channels). Where the outcome is unsure where the player goes (a collision, a sticky action) the modes
        keep none or two of its cells, frames the game never shows, and the outcome heads, trained on real frames
        only, read the missing player as a reward or an episode's end (two Asterix online models on their own play:
        3.5 and 6 times the real rewards drawn, 4.4 and 4.8 times the ends). The channels are learned from the
        training frames (``single_cell``), not named per game
    """

    single_cell: th.Tensor  # (C,) bool, ``one_cell``'s buffers
    frames_learned: th.Tensor

    def __init__(
        self,
        n_channels: int,
        n_actions: int,
        height: int = 10,
        width: int = 10,
        history: int = 4,
        n_outcomes: int = 32,
        hidden: int = 64,
        time_bits: int = 12,
        reward_weight: float = 10.0,
        termination_weight: float = 10.0,
        head_time_bits: bool = True,
        spread: float = 0.01,
        event_frame_weight: float = 1.0,
        calibrated_outcomes: bool = False,
        frame_prior: int = 0,
        event_first: bool = False,
        keep_unsure: float = 0.0,
        one_cell: bool = False,
    ) -> None:
        super().__init__()
        check_sizes(n_outcomes=n_outcomes, hidden=hidden, history=history)
        if not isinstance(one_cell, bool):
            raise ValueError(f"model_kwargs['one_cell']={one_cell!r} must be True or False")
        self.one_cell = one_cell
        if one_cell:
            # which channels every real next frame so far held exactly one cell of, and how many next frames were
            # read (window rows, counted again where windows overlap; saved with the model; registered only when on,
            # so models saved without it still load)
            self.register_buffer("single_cell", th.ones(n_channels, dtype=th.bool))
            self.register_buffer("frames_learned", th.zeros((), dtype=th.long))
        if isinstance(keep_unsure, bool) or not isinstance(keep_unsure, (int, float)) or not 0.0 <= keep_unsure < 0.5:
            raise ValueError(f"model_kwargs['keep_unsure']={keep_unsure!r} must be a probability in [0, 0.5) (0: every cell its mode)")
        self.keep_unsure = float(keep_unsure)
        if isinstance(frame_prior, bool) or not isinstance(frame_prior, int) or frame_prior < 0:
            raise ValueError(f"model_kwargs['frame_prior']={frame_prior!r} must be an integer >= 0 (0: the prior reads no frame)")
        if not isinstance(event_first, bool):
            raise ValueError(f"model_kwargs['event_first']={event_first!r} must be True or False")
        self.event_first = event_first
        events = N_EVENTS if event_first else 0  # the event's one-hot, read by the decoder (as planes) and the prior
        self.n_channels, self.n_actions, self.height, self.width = n_channels, n_actions, height, width
        self.history, self.n_outcomes, self.time_bits = history, n_outcomes, time_bits
        self.reward_weight, self.termination_weight, self.head_time_bits = reward_weight, termination_weight, head_time_bits
        self.spread, self.event_frame_weight, self.calibrated_outcomes = spread, event_frame_weight, calibrated_outcomes
        cells, fc, planes = height * width, 4 * hidden, max(hidden // 4, 1)
        self.global_planes = planes

        # trunk: local 3x3 convs, then an fc path over the whole grid (the probe's best "global" net): a spawn
        # row or a timer's effect can sit far from anything a few 3x3 convs see
        self.trunk = nn.Sequential(
            nn.Conv2d(history * n_channels + 2 * n_actions + time_bits, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(),
        )
        self.trunk_fc = nn.Sequential(nn.Flatten(), nn.Linear(hidden * cells, fc), nn.ReLU())
        self.trunk_planes = nn.Linear(fc, planes * cells)
        features = hidden + planes
        self.prior = nn.Sequential(nn.Linear(fc + events, fc), nn.ReLU(), nn.Linear(fc, n_outcomes))
        # every outcome's frame in one pass: outcome k owns channels k*C..(k+1)*C of the last layer, and its own
        # fc-laid-out planes, so it can put a spawn in a row of its own (3x3 convs barely know absolute position)
        self.outcome_planes = nn.Linear(fc, planes * cells)
        self.decoder = nn.Sequential(
            nn.Conv2d(features + planes + events, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, n_outcomes * n_channels, 1),
        )
        self.frame_scorer: nn.Sequential | None = None
        if frame_prior:
            # the first layer is a 3x3 conv over (outcome frame, newest frame, action planes), split in two: the
            # context's part is the same for every outcome, so it runs once per row rather than once per outcome
            self.scorer_frame = nn.Conv2d(n_channels, frame_prior, 3, padding=1, bias=False)
            self.scorer_context = nn.Conv2d(n_channels + n_actions, frame_prior, 3, padding=1)
            # no bias on the score: a constant added to every outcome's logit cancels in the softmax
            score = nn.Conv2d(frame_prior, 1, 1, bias=False)
            nn.init.zeros_(score.weight)  # zero at the start: the prior begins as the trunk's alone
            self.frame_scorer = nn.Sequential(nn.ReLU(), nn.Conv2d(frame_prior, frame_prior, 1), nn.ReLU(), score)

        head_width = max(hidden // 2, 1)
        self.event_head: nn.Sequential | None = None
        if event_first:
            # the event from the trunk's local features (a collision is where the player meets the gold) and a
            # global layer over the grid; the trunk learns what an event needs from it too
            self.event_head = nn.Sequential(
                nn.Conv2d(hidden, head_width, 3, padding=1),
                nn.ReLU(),
                nn.Flatten(),
                nn.Linear(head_width * cells, 2 * hidden),
                nn.ReLU(),
                nn.Linear(2 * hidden, N_EVENTS),
            )
        else:
            # outcome heads read the transition's frames, not the trunk: a drawn frame then comes with the reward
            # and termination that frame implies (a brick gone, the ball on the floor)
            head_in = 2 * n_channels + n_actions + (time_bits if head_time_bits else 0)
            self.outcome_conv = nn.Sequential(
                nn.Conv2d(head_in, head_width, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(head_width, head_width, 3, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            self.outcome_fc = nn.Sequential(
                nn.Linear(head_width * cells, 2 * hidden), nn.ReLU(), nn.Linear(2 * hidden, len(REWARD_VALUES) + 1)
            )

    # ---- inputs -------------------------------------------------------------------------------------------------

    def _planes(self, values: th.Tensor, like: th.Tensor) -> th.Tensor:
        """``(B, k)`` values as ``(B, k, H, W)`` constant planes, in ``like``'s dtype."""
        return values.to(like.dtype)[:, :, None, None].expand(-1, -1, self.height, self.width)

    def _action_planes(self, actions: th.Tensor, like: th.Tensor) -> th.Tensor:
        return self._planes(F.one_hot(actions.long(), self.n_actions), like)

    def _time_planes(self, episode_steps: th.Tensor, like: th.Tensor) -> th.Tensor:
        return self._planes(step_bits(episode_steps, self.time_bits), like)

    def _check(self, frames: th.Tensor) -> None:
        expected = (self.history, self.n_channels, self.height, self.width)
        if frames.dim() != 5 or tuple(frames.shape[1:]) != expected:
            raise ValueError(f"frames must be (B, {', '.join(map(str, expected))}), got {tuple(frames.shape)}")

    def outcome_frames(
        self,
        frames: th.Tensor,
        previous_actions: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        events: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Every outcome the inputs can lead to.

        :param frames: ``(B, history, C, H, W)`` the last frames, oldest first
        :param previous_actions: ``(B,)`` the action before the newest frame (0 at an episode start)
        :param actions: ``(B,)`` the transition's action
        :param episode_steps: ``(B,)`` frames since the episode began (of the newest frame)
        :param events: ``(B,)`` the step's event (``event_first`` only: the outcomes given it)
        :return: the prior's log-probabilities ``(B, n_outcomes)`` and each outcome's frame logits
            ``(B, n_outcomes, C, H, W)``
        """
        return self._decode(self._encode(frames, previous_actions, actions, episode_steps), events)

    def _encode(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """The trunk's local features ``h``, its global vector ``u``, the decoder's input features, and the newest
        frame with the action's planes (the frame scorer's context)."""
        self._check(frames)
        stack = frames.float().flatten(1, 2)
        action_planes = self._action_planes(actions, stack)
        x = th.cat([stack, self._action_planes(previous_actions, stack), action_planes, self._time_planes(episode_steps, stack)], 1)
        h = self.trunk(x)
        u = self.trunk_fc(h)
        g = self.trunk_planes(u).view(-1, self.global_planes, self.height, self.width)
        laid_out = self.outcome_planes(u).view(-1, self.global_planes, self.height, self.width)
        return h, u, th.cat([h, g, laid_out], 1), th.cat([stack[:, -self.n_channels :], action_planes], 1)

    def _decode(self, encoded: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor], events: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """The prior's log-probabilities and the outcomes' frame logits from ``_encode``'s features (given the events)."""
        _, u, features, context = encoded
        if self.event_first:
            if events is None:
                raise ValueError("event_first=True: the outcomes are the event's, pass events")
            one_hot = F.one_hot(events.long(), N_EVENTS).to(u.dtype)
            features, u = th.cat([features, self._planes(one_hot, features)], 1), th.cat([u, one_hot], 1)
        logits = self.decoder(features).view(-1, self.n_outcomes, self.n_channels, self.height, self.width)
        prior_logits = self.prior(u)
        if self.frame_scorer is not None:
            prior_logits = prior_logits + self._frame_scores(logits, context)
        return prior_logits.log_softmax(-1), logits

    def _frame_scores(self, logits: th.Tensor, context: th.Tensor) -> th.Tensor:
        """
        ``(B, n_outcomes)`` the frame scorer's sum over cells for each outcome's drawn frame (its logits > 0).

        The frames are what a draw emits (a threshold passes no gradient), so the scorer learns nothing into the
        decoder: the frames stay trained by their likelihood alone, and the prior learns which of them the game produces.

        :param context: ``(B, C + n_actions, H, W)`` the newest frame and the action's planes
        """
        assert self.frame_scorer is not None
        batch, k = logits.shape[:2]
        drawn = (logits > 0).to(context.dtype).flatten(0, 1)
        context = self.scorer_context(context)
        x = self.scorer_frame(drawn).view(batch, k, -1, self.height, self.width) + context[:, None]
        return self.frame_scorer(x.flatten(0, 1)).view(batch, k, -1).sum(2)

    # ---- event first: the step's reward and termination, then its frame ----------------------------------------

    def _event_log_probs(self, h: th.Tensor, calibrated: bool) -> tuple[th.Tensor, th.Tensor]:
        """
        ``(B, 3)`` log p(reward class) and ``(B, 3, 2)`` log p(terminated | reward class) of the event head; with
        ``calibrated`` the loss weights' shift undone in each (``decide``'s logit adjustment).
        """
        assert self.event_head is not None
        joint = self.event_head(h).view(-1, len(REWARD_VALUES), 2)
        reward_logits = th.logsumexp(joint, 2)
        termination_logits = joint - reward_logits[:, :, None]
        if calibrated:  # log w off each weighted class: the reward classes -1 and +1, and "ends"
            reward_logits = reward_logits - self._reward_shift(joint)
            termination_logits = termination_logits - th.arange(2, device=joint.device).to(joint.dtype) * math.log(self.termination_weight)
        return reward_logits.log_softmax(1), termination_logits.log_softmax(2)

    def _event_loss(self, h: th.Tensor, reward_class: th.Tensor, terminated: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        The event head's weighted losses, -log p(reward) and -log p(terminated | reward) (the joint's two factors,
        each with its class weight: rare events count as ``reward_weight`` and ``termination_weight`` say).
        """
        log_reward, log_termination = self._event_log_probs(h, calibrated=False)
        done = terminated.long()
        reward_nll = -log_reward.gather(1, reward_class[:, None]).squeeze(1)
        termination_nll = -log_termination[th.arange(len(done), device=done.device), reward_class, done]
        reward_w, termination_w = self._class_weights(reward_class, terminated, reward_nll.dtype)
        return (reward_w * reward_nll).mean(), (termination_w * termination_nll).mean()

    def _event_first_loss(
        self, inputs: tuple[th.Tensor, ...], next_frame: th.Tensor, reward: th.Tensor, terminated: th.Tensor
    ) -> dict[str, th.Tensor]:
        """``loss`` with ``event_first``: the outcomes are the real event's (teacher forcing), and the event head
        learns the event from the inputs."""
        encoded = self._encode(*inputs)
        reward_class = reward_classes(reward)
        log_prior, outcomes = self._decode(encoded, 2 * reward_class + terminated.long())
        frame_loss, spread = self._frame_loss(log_prior, outcomes, next_frame, (reward_class != 1) | terminated.bool())
        reward_loss, termination_loss = self._event_loss(encoded[0], reward_class, terminated)
        parts = {"frame": frame_loss, "reward": reward_loss, "termination": termination_loss}
        return {"loss": frame_loss + spread + reward_loss + termination_loss, **{k: v.detach() for k, v in parts.items()}}

    def _event_first_sample(self, inputs: tuple[th.Tensor, ...], generator: th.Generator | None) -> Draw:
        """``sample`` with ``event_first``: the event drawn first (at its calibrated probabilities with
        ``calibrated_outcomes``), then z from the prior given it, then that outcome's frame."""
        encoded = self._encode(*inputs)
        log_reward, log_termination = self._event_log_probs(encoded[0], self.calibrated_outcomes)
        reward_class = th.multinomial(log_reward.exp(), 1, generator=generator).squeeze(1)
        rows = th.arange(len(reward_class), device=reward_class.device)
        terminated = th.multinomial(log_termination[rows, reward_class].exp(), 1, generator=generator).squeeze(1)
        log_prior, outcomes = self._decode(encoded, 2 * reward_class + terminated)
        z = th.multinomial(log_prior.exp(), 1, generator=generator).squeeze(1)
        frame = self._draw(outcomes, z, inputs[0][:, -1])
        return Draw(frame, reward_values(reward_class, log_prior.dtype), terminated.bool(), self._confidence(outcomes, z, frame))

    def _event_first_bits(self, inputs: tuple[th.Tensor, ...], next_frame: th.Tensor) -> th.Tensor:
        """``log_likelihood_bits`` with ``event_first``: the frame's likelihood summed over the six events, each at
        the probability ``sample`` draws it with."""
        encoded = self._encode(*inputs)
        log_reward, log_termination = self._event_log_probs(encoded[0], self.calibrated_outcomes)
        per_event = []
        for event in range(N_EVENTS):
            events = th.full((len(next_frame),), event, dtype=th.long, device=next_frame.device)
            log_event = log_reward[:, event // 2] + log_termination[:, event // 2, event % 2]
            per_event.append(log_event + self._log_likelihood(*self._decode(encoded, events), next_frame))
        return -th.logsumexp(th.stack(per_event, 1), 1) / math.log(2.0)

    def outcome_logits(
        self, newest_frame: th.Tensor, next_frame: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Reward and termination of the transition ``newest_frame`` -> ``next_frame`` under ``actions``.

        :return: reward logits ``(B, 3)`` over the clipped rewards (-1, 0, +1) and the termination logit ``(B,)``
        """
        if self.event_first:
            raise ValueError("event_first=True: the reward and termination are the drawn event's (sample), not read from frames")
        newest_frame = newest_frame.float()
        parts = [newest_frame, next_frame.to(newest_frame.dtype), self._action_planes(actions, newest_frame)]
        if self.head_time_bits:
            parts.append(self._time_planes(episode_steps, newest_frame))
        out = self.outcome_fc(self.outcome_conv(th.cat(parts, 1)))
        return out[:, : len(REWARD_VALUES)], out[:, -1]

    @staticmethod
    def _per_outcome(logits: th.Tensor, next_frame: th.Tensor) -> th.Tensor:
        """``(B, n_outcomes)`` log p(next_frame | z) = sum over cells of log Bernoulli(x | logits_z), in nats."""
        target = next_frame.to(logits.dtype)[:, None].expand_as(logits)
        return -F.binary_cross_entropy_with_logits(logits, target, reduction="none").flatten(2).sum(2)

    def _draw(self, outcomes: th.Tensor, z: th.Tensor, newest: th.Tensor) -> th.Tensor:
        """The frame of outcome ``z``: its cells' logits > 0 (not drawn apart: the latent carries the randomness);
        with ``keep_unsure`` = q > 0, a cell whose probability lies strictly between q and 1 - q keeps its value in
        ``newest``."""
        logits = outcomes[th.arange(len(z), device=z.device), z]
        frame = (logits > 0).float()
        if self.keep_unsure > 0:
            bound = math.log(self.keep_unsure / (1.0 - self.keep_unsure))  # p > keep_unsure <=> logit > bound
            unsure = logits.abs() < -bound
            frame = th.where(unsure, newest.to(frame.dtype), frame)
        if self.one_cell:
            flat = logits.flatten(2)
            likeliest = th.zeros_like(flat).scatter_(2, flat.argmax(2, keepdim=True), 1.0).view_as(frame)
            learned = self.single_cell & (self.frames_learned > 0)  # on the device: no host sync per draw
            frame = th.where(learned[:, None, None], likeliest, frame)
        return frame

    def observe(self, next_frame: th.Tensor) -> None:
        """Learn from a batch of real next frames ``(B, C, H, W)`` which channels hold exactly one cell (``one_cell``)."""
        if self.one_cell:
            self.single_cell &= (next_frame.flatten(2).sum(2) == 1).all(0)
            self.frames_learned += len(next_frame)

    def _confidence(self, outcomes: th.Tensor, z: th.Tensor, frame: th.Tensor) -> th.Tensor:
        """The least sure cell of the drawn frame: min over cells of the probability outcome ``z`` gives the value drawn
        there (at the modes max(p, 1 - p) = sigmoid(|logit|); ``one_cell`` and ``keep_unsure`` may draw less likely
        values, and their doubt counts)."""
        return least_sure_cell(outcomes[th.arange(len(z), device=z.device), z], drawn=frame).exp()

    def head_modules(self) -> list[nn.Module]:
        return [self.event_head] if self.event_head is not None else [self.outcome_conv, self.outcome_fc]


class VectorSampledDynamics(OutcomeMixture):
    """
    The same model for state vectors (classic control): a mixture of ``n_outcomes`` diagonal Gaussians over the
    next state, each mean the newest state plus a learned change, one standard deviation per entry and outcome.
    A draw takes ``z`` from the prior and the mean of its Gaussian (the mode: as the binary model thresholds its
    cells, the latent carries the step's randomness and the entries are not drawn apart). The outcome heads read the
    transition's two states, as on frames: CartPole's end (the pole past 12 degrees, the cart past 2.4) is a
    function of the next state, which the trunk's bottleneck would have to learn on the side.

    Same methods, inputs and weights as ``SampledDynamics`` (``frames`` is ``(B, history, n)``); the likelihood is a
    density, so its "bits per frame" are differential (they can be negative: a precise model of a deterministic game).

    :param size: entries of a state
    :param n_actions: number of discrete actions
    :param history: states the model sees, oldest first
    :param n_outcomes: classes of the latent. Classic control draws nothing after the reset, and there one outcome is
        right: with 4, outcomes that won a few batches by chance kept some prior mass, and their draws were invalid
        (offline CartPole, random play, 2,000 updates at 1e-3: 12.8% of next states within the tolerance, 99.8% with 1)
    :param hidden: width of the two hidden layers
    :param time_bits: bits of the episode step in the input (0: none; classic control shows its whole state)
    :param reward_weight: loss weight of transitions with a nonzero clipped reward
    :param termination_weight: loss weight of terminal transitions
    :param spread: the share of the likelihood every outcome gets beside the winner's
    :param min_std: the smallest standard deviation (in the observation's units), so the density stays finite
    :param calibrated_outcomes: the heads decide on their probabilities with the loss weights undone (``decide``)
    """

    def __init__(
        self,
        size: int,
        n_actions: int,
        history: int = 1,
        n_outcomes: int = 1,
        hidden: int = 256,
        time_bits: int = 0,
        reward_weight: float = 10.0,
        termination_weight: float = 10.0,
        spread: float = 0.01,
        min_std: float = 1e-3,
        calibrated_outcomes: bool = False,
    ) -> None:
        super().__init__()
        check_sizes(n_outcomes=n_outcomes, hidden=hidden, history=history)
        self.size, self.n_actions, self.history, self.n_outcomes, self.time_bits = size, n_actions, history, n_outcomes, time_bits
        self.reward_weight, self.termination_weight, self.spread = reward_weight, termination_weight, spread
        self.calibrated_outcomes = calibrated_outcomes
        self.log_min_std = math.log(min_std)
        inputs = history * size + 2 * n_actions + time_bits
        self.trunk = nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.prior = nn.Linear(hidden, n_outcomes)
        self.change = nn.Linear(hidden, n_outcomes * size)
        self.log_std = nn.Linear(hidden, n_outcomes * size)
        self.outcome_net = nn.Sequential(
            nn.Linear(2 * size + n_actions, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, len(REWARD_VALUES) + 1),
        )

    def outcome_frames(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """
        :return: the prior's log-probabilities ``(B, n_outcomes)`` and each outcome's Gaussian, as the means and
            the log standard deviations ``(B, n_outcomes, size)``
        """
        if frames.dim() != 3 or tuple(frames.shape[1:]) != (self.history, self.size):
            raise ValueError(f"frames must be (B, {self.history}, {self.size}), got {tuple(frames.shape)}")
        frames = frames.float()
        parts = [
            frames.flatten(1),
            F.one_hot(previous_actions.long(), self.n_actions).float(),
            F.one_hot(actions.long(), self.n_actions).float(),
        ]
        if self.time_bits:
            parts.append(step_bits(episode_steps, self.time_bits).float())
        u = self.trunk(th.cat(parts, 1))
        means = frames[:, -1, None] + self.change(u).view(-1, self.n_outcomes, self.size)
        log_std = self.log_std(u).view(-1, self.n_outcomes, self.size).clamp(self.log_min_std, 2.0)
        return self.prior(u).log_softmax(-1), (means, log_std)

    def outcome_logits(
        self, newest_frame: th.Tensor, next_frame: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """Reward logits ``(B, 3)`` and the termination logit ``(B,)`` of ``newest_frame`` -> ``next_frame``."""
        one_hot = F.one_hot(actions.long(), self.n_actions).float()
        out = self.outcome_net(th.cat([newest_frame.float(), next_frame.float(), one_hot], 1))
        return out[:, : len(REWARD_VALUES)], out[:, -1]

    @staticmethod
    def _per_outcome(gaussians: tuple[th.Tensor, th.Tensor], next_frame: th.Tensor) -> th.Tensor:
        """``(B, n_outcomes)`` log N(next_frame | mean_z, std_z), summed over the entries, in nats."""
        means, log_std = gaussians
        z = (next_frame.float()[:, None] - means) * th.exp(-log_std)
        return (-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(2)

    def _draw(self, outcomes: tuple[th.Tensor, th.Tensor], z: th.Tensor, newest: th.Tensor) -> th.Tensor:
        """The state of outcome ``z``: its Gaussian's mean."""
        return outcomes[0][th.arange(len(z), device=z.device), z]

    def head_modules(self) -> list[nn.Module]:
        return [self.outcome_net]


def discretized_logistic_log_prob(values: th.Tensor, mean: th.Tensor, log_scale: th.Tensor) -> th.Tensor:
    """
    Per pixel, log P(x) of 8-bit grey values under a logistic discretised to the 256 levels (PixelCNN++,
    Salimans et al. 2017): the logistic's mass on the level's bin of width 2/255 on the [-1, 1] scale, the two end
    levels taking the tails, so the 256 probabilities sum to 1. The mass of a bin is taken on the side of the
    location where both CDF values are small, in log space (log sigma(t) + log(1 - exp(log sigma(u) - log sigma(t)))),
    so it is exact far into the tails, where a difference of two sigmoids rounds to 0 and PixelCNN++'s fallback
    (the density at the bin's centre times its width) is off by 2 nats at the sharpest scale.

    :param values: grey levels 0..255 (any float or integer dtype)
    :param mean: the logistic's location on the [-1, 1] scale, broadcastable with ``values``
    :param log_scale: its log scale on that scale
    :return: log-probabilities in nats, ``values``' shape broadcast with the parameters
    """
    x = values.to(mean.dtype) / 127.5 - 1.0
    centered, inv_scale = x - mean, th.exp(-log_scale)
    upper, lower = inv_scale * (centered + 1.0 / 255.0), inv_scale * (centered - 1.0 / 255.0)
    # right of the location 1 - CDF is the small side: mass = sigma(-lower) - sigma(-upper); left of it the CDF itself
    right = centered > 0
    big, small = th.where(right, -lower, upper), th.where(right, -upper, lower)
    log_big = F.logsigmoid(big)
    log_mass = log_big + th.log(-th.expm1(F.logsigmoid(small) - log_big))
    log_cdf_upper = F.logsigmoid(upper)  # the lowest level takes the left tail
    log_survival_lower = F.logsigmoid(-lower)  # the highest level takes the right tail
    return th.where(x < -0.999, log_cdf_upper, th.where(x > 0.999, log_survival_lower, log_mass))


class PixelSampledDynamics(OutcomeMixture):
    """
    The sampling model for grey image frames (Atari after ``AtariWrapper``: 84 x 84, 0..255): each outcome a frame
    of per-pixel logistics discretised to the 256 grey levels (``discretized_logistic_log_prob``), so the likelihood
    is exact in bits per frame, as the binary model's; a draw is the outcome's mode (each pixel the level its
    logistic's location falls in), the latent carrying the step's randomness as on binary frames. Atari frames are
    too large for the binary model's full-resolution convs and fc over every cell: here strided convs encode the
    history to a quarter of the resolution, an fc layer mixes it with the actions and the step's bits, and
    transposed convs decode every outcome's frame, each pixel a gate between the newest frame's level and a new one
    (most pixels stay). The outcome that learns a real frame is drawn from the exact posterior (``_winner``).
    The outcome heads read the transition's two frames through strided convs, beside the action and the step.

    Same methods, inputs and loss weights as ``SampledDynamics`` (``frames`` is ``(B, history, C, H, W)`` of grey
    levels); ``frame_prior`` and ``event_first`` are the binary model's alone.

    :param n_channels: channels of a frame (1 for grey Atari frames)
    :param n_actions: number of discrete actions
    :param height: frame height in pixels
    :param width: frame width in pixels
    :param history: frames the model sees, oldest first (at an episode start the first frame repeated)
    :param n_outcomes: classes of the latent (Atari's NoFrameskip-v4 games draw little after the reset; v5's sticky
        actions draw a repeat with probability 0.25)
    :param hidden: channels of the first conv layer (the deeper ones have twice as many; the fc layer ``8 * hidden``)
    :param time_bits: bits of the episode step in the fc layer's input
    :param reward_weight: loss weight of transitions with a nonzero reward
    :param termination_weight: loss weight of terminal transitions
    :param spread: the share of the frame loss every outcome gets beside the winner's
    :param event_frame_weight: loss weight of the frames of rewarded and terminal transitions (1: as any frame)
    :param calibrated_outcomes: the heads decide on their probabilities with the loss weights undone (``decide``)
    :param min_log_scale: the smallest log scale of a pixel's logistic (on the [-1, 1] scale), so the likelihood
        stays finite where the model is sure
    """

    def __init__(
        self,
        n_channels: int,
        n_actions: int,
        height: int = 84,
        width: int = 84,
        history: int = 4,
        n_outcomes: int = 4,
        hidden: int = 32,
        time_bits: int = 12,
        reward_weight: float = 10.0,
        termination_weight: float = 10.0,
        spread: float = 0.01,
        event_frame_weight: float = 1.0,
        calibrated_outcomes: bool = False,
        min_log_scale: float = -7.0,
    ) -> None:
        super().__init__()
        check_sizes(n_outcomes=n_outcomes, hidden=hidden, history=history)
        self.n_channels, self.n_actions, self.height, self.width = n_channels, n_actions, height, width
        self.history, self.n_outcomes, self.time_bits = history, n_outcomes, time_bits
        self.reward_weight, self.termination_weight, self.spread = reward_weight, termination_weight, spread
        self.event_frame_weight, self.calibrated_outcomes, self.min_log_scale = event_frame_weight, calibrated_outcomes, min_log_scale
        # two stride-2 layers: the frame is padded to a multiple of 4 and the decoded frames cropped back
        self.padded = (-(-height // 4) * 4, -(-width // 4) * 4)
        self.coarse = (self.padded[0] // 4, self.padded[1] // 4)
        deep, fc, cells = 2 * hidden, 8 * hidden, self.coarse[0] * self.coarse[1]
        planes = max(hidden // 2, 1)  # the coarse grid's channels through the fc layers (Atari: 16 x 21 x 21)
        side = 2 * n_actions + time_bits  # a_{t-1}, a_t and the step's bits join at the fc layer
        self.encoder = nn.Sequential(
            nn.Conv2d(history * n_channels, hidden, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, deep, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(deep, deep, 3, padding=1),
            nn.ReLU(),
        )
        self.squeeze = nn.Sequential(nn.Conv2d(deep, planes, 1), nn.ReLU(), nn.Flatten())
        self.trunk_fc = nn.Sequential(nn.Linear(planes * cells + side, fc), nn.ReLU())
        self.prior = nn.Sequential(nn.Linear(fc, fc), nn.ReLU(), nn.Linear(fc, n_outcomes))
        self.unflatten = nn.Linear(fc, planes * cells)  # the fc layer's view of the whole frame, laid out on the grid
        self.planes = planes
        self.upsample = nn.Sequential(
            nn.ConvTranspose2d(deep + planes, deep, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(deep, hidden, 4, stride=2, padding=1),
            nn.ReLU(),
        )
        # per outcome and channel, three maps: a gate, a value and a log scale (``outcome_frames``), read from the
        # decoded features and the newest frame. Each is a part all outcomes share plus the outcome's own: under
        # winner-takes-all the outcome that first fits the background best would win every frame (the background is
        # most of a frame's likelihood) and the others, never winning, would never learn it; shared, the background
        # leaves the winner to the pixels the outcomes disagree on. The shared part starts at zero (every outcome
        # copies the last frame at a wide scale), the own parts a little apart (std 0.1: at 1e-3 one outcome still
        # won every frame of a block moving left or right at random)
        self.to_frames = nn.Conv2d(hidden + n_channels, 3 * n_outcomes * n_channels, 3, padding=1)
        self.to_shared = nn.Conv2d(hidden + n_channels, 3 * n_channels, 3, padding=1)
        nn.init.normal_(self.to_frames.weight, std=0.1)
        nn.init.zeros_(self.to_shared.weight)
        for conv in (self.to_frames, self.to_shared):
            assert conv.bias is not None  # Conv2d's default
            nn.init.zeros_(conv.bias)
        self.outcome_conv = nn.Sequential(
            nn.Conv2d(2 * n_channels, hidden, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, planes, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.outcome_fc = nn.Sequential(
            nn.Linear(planes * cells + n_actions + time_bits, fc), nn.ReLU(), nn.Linear(fc, len(REWARD_VALUES) + 1)
        )

    def _grey(self, frames: th.Tensor) -> th.Tensor:
        """Grey levels to the [-1, 1] scale, padded to the encoder's multiple of 4 (bottom and right)."""
        x = frames.float() / 127.5 - 1.0
        return F.pad(x, (0, self.padded[1] - self.width, 0, self.padded[0] - self.height))

    def _side(self, actions: list[th.Tensor], episode_steps: th.Tensor) -> th.Tensor:
        parts = [F.one_hot(a.long(), self.n_actions).float() for a in actions]
        return th.cat([*parts, step_bits(episode_steps, self.time_bits).float()], 1)

    def outcome_frames(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """
        :param frames: ``(B, history, C, H, W)`` the last frames in grey levels, oldest first
        :return: the prior's log-probabilities ``(B, n_outcomes)`` and each outcome's logistics, the locations and
            the log scales ``(B, n_outcomes, C, H, W)`` on the [-1, 1] scale
        """
        expected = (self.history, self.n_channels, self.height, self.width)
        if frames.dim() != 5 or tuple(frames.shape[1:]) != expected:
            raise ValueError(f"frames must be (B, {', '.join(map(str, expected))}), got {tuple(frames.shape)}")
        x = self._grey(frames.flatten(1, 2))
        h = self.encoder(x)
        u = self.trunk_fc(th.cat([self.squeeze(h), self._side([previous_actions, actions], episode_steps)], 1))
        coarse = self.unflatten(u).view(-1, self.planes, *self.coarse)
        up = self.upsample(th.cat([h, coarse], 1))
        newest = x[:, -self.n_channels :]
        features = th.cat([up, newest], 1)
        own = self.to_frames(features).view(-1, self.n_outcomes, 3, self.n_channels, *self.padded)
        out = (own + self.to_shared(features).view(-1, 1, 3, self.n_channels, *self.padded))[..., : self.height, : self.width]
        # each location keeps the newest frame's level or writes a new one, by a gate: most pixels of a step stay,
        # and a closed gate keeps them exactly (a location predicted outright, or as the newest level plus a
        # change, was never within the half level a sure logistic needs, or learned no motion in 1,500 updates)
        kept = newest[:, None, :, : self.height, : self.width]
        gate = th.sigmoid(out[:, :, 0] - 4.0)  # -4: nearly shut at the start, every outcome a copy of the last frame
        mean = kept + gate * (th.tanh(out[:, :, 1]) - kept)
        return self.prior(u).log_softmax(-1), (mean, out[:, :, 2].clamp(min=self.min_log_scale))

    def outcome_logits(
        self, newest_frame: th.Tensor, next_frame: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """Reward logits ``(B, 3)`` and the termination logit ``(B,)`` of ``newest_frame`` -> ``next_frame``."""
        h = self.outcome_conv(self._grey(th.cat([newest_frame, next_frame.to(newest_frame.dtype)], 1)))
        out = self.outcome_fc(th.cat([h, self._side([actions], episode_steps)], 1))
        return out[:, : len(REWARD_VALUES)], out[:, -1]

    def _per_outcome(self, logistics: tuple[th.Tensor, th.Tensor], next_frame: th.Tensor) -> th.Tensor:
        """``(B, n_outcomes)`` log p(next_frame | z), the pixels' discretised logistics summed, in nats."""
        mean, log_scale = logistics
        return discretized_logistic_log_prob(next_frame[:, None], mean, log_scale).flatten(2).sum(2)

    def surest_level(self) -> float:
        """The most probability a drawn inner level can have: its logistic centred in its bin at the smallest scale
        (``min_log_scale``); the least sure pixel of a frame (``min_cell_confidence``) never exceeds it."""
        level = th.tensor(128.0, dtype=th.float64)
        scale = th.tensor(self.min_log_scale, dtype=th.float64)
        return float(discretized_logistic_log_prob(level, level / 127.5 - 1.0, scale).exp())

    @staticmethod
    def _mode(mean: th.Tensor) -> th.Tensor:
        """
        Each pixel's drawn grey level: the one whose bin holds the logistic's location, the likeliest of the inner
        levels 1..254. The end levels also take the logistic's tails, so at a wide scale one of them can be likelier
        still; drawing it would paint an untrained model's frames black and white, not the level it predicts.
        """
        return ((mean + 1.0) * 127.5).round().clamp(0.0, 255.0)

    def _draw(self, outcomes: tuple[th.Tensor, th.Tensor], z: th.Tensor, newest: th.Tensor) -> th.Tensor:
        """The frame of outcome ``z``: every pixel at its mode (not drawn apart: the latent carries the randomness)."""
        return self._mode(outcomes[0][th.arange(len(z), device=z.device), z])

    def _confidence(self, outcomes: tuple[th.Tensor, th.Tensor], z: th.Tensor, frame: th.Tensor) -> th.Tensor:
        """The least sure pixel of outcome ``z``'s frame: min over pixels of the probability of the level ``_draw``
        gave it (``frame``, its mode: not computed again)."""
        rows = th.arange(len(z), device=z.device)
        mean, log_scale = outcomes[0][rows, z], outcomes[1][rows, z]
        return discretized_logistic_log_prob(frame.to(mean.dtype), mean, log_scale).flatten(1).amin(1).exp()

    def _winner(self, log_prior: th.Tensor, per_outcome: th.Tensor) -> th.Tensor:
        """
        The outcome that learns each real frame, drawn from the exact posterior q(z | x) = prior(z) p(x | z) / p(x)
        (stochastic EM) rather than its argmax: the outcomes start as near copies of the last frame, and the argmax
        hands most frames to whichever differs luckily; the draw deals them out while the outcomes are alike, and
        is the argmax once the posterior is sharp. On a 2 x 2 block moving left or right at random (16 x 16 frames,
        2,000 updates of 64) 69% of the drawn frames were valid against 34% with the argmax.
        """
        return th.multinomial((log_prior + per_outcome).softmax(1), 1).squeeze(1)

    def head_modules(self) -> list[nn.Module]:
        return [self.outcome_conv, self.outcome_fc]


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
        ``calibrated_outcomes``, ``frame_prior``, ``event_first``, ``keep_unsure``, ``one_cell``), of
        ``PixelSampledDynamics`` (the same but ``head_time_bits``, ``frame_prior``, ``event_first``, ``keep_unsure``
        and ``one_cell``; ``min_log_scale``) or of ``VectorSampledDynamics``
        (the same but ``head_time_bits``, ``event_frame_weight``, ``frame_prior``, ``event_first``, ``keep_unsure``
        and ``one_cell``; ``min_std``)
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
