"""
The sampling model's network for binary frames (MinAtar): ``SampledDynamics``, each outcome a frame of per-cell
Bernoulli logits. Hidden timers that are functions of the frame count are made readable by the episode step as
binary bit planes; the last ``history`` frames and the previous action (MinAtar's sticky actions repeat it) come
with the inputs. Plain tensors in and out: what the offline screen ``benchmarks/sampled_screen.py`` trains.

Data flow of one step::

    last `history` frames + one-hot a_{t-1}, a_t + bits of the episode step --3x3 convs--> h --fc--> u --> planes g
                     features = h, g and planes of u laid out for the outcomes (concatenated)
               prior(z | u) over n_outcomes classes;  decoder(features) --> n_outcomes frames of logits
               (frame_prior: + a conv net's score of each outcome's drawn frame beside the newest frame and a_t)
    outcome heads: (newest frame, next frame, a_t planes, step bits) --convs--> reward over {-1, 0, +1}, termination
    (event_first: h --conv, fc--> the event e = (reward, termination) drawn first; the prior and the decoder read e)
"""

import math

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.outcome_mixture import (
    N_EVENTS,
    REWARD_VALUES,
    Draw,
    OutcomeMixture,
    check_sizes,
    least_sure_cell,
    reward_classes,
    reward_values,
    step_bits,
    step_phases,
)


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
    :param time_periods: the largest period whose phase the step also gives, as the cosine and sine planes of
        the step modulo each period 3 to ``time_periods`` (``step_phases``; 0: none). A timer restarted every ``m``
        frames since the episode began fires at one phase of ``m``, which the bits show only for powers of two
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
        time_periods: int = 0,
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
        if isinstance(time_periods, bool) or not isinstance(time_periods, int) or time_periods < 0 or time_periods in (1, 2):
            raise ValueError(
                f"model_kwargs['time_periods']={time_periods!r} must be 0 (no phases) or an integer >= 3 (the phases of "
                "the episode step in every period 3 to it; the bits cover 2)"
            )
        self.time_periods = time_periods
        time_planes = time_bits + (2 * (time_periods - 2) if time_periods else 0)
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
            nn.Conv2d(history * n_channels + 2 * n_actions + time_planes, hidden, 3, padding=1),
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
            head_in = 2 * n_channels + n_actions + (time_planes if head_time_bits else 0)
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
        """The episode step's bits, then its phases (``time_periods``), as constant planes."""
        bits = self._planes(step_bits(episode_steps, self.time_bits), like)
        if not self.time_periods:
            return bits
        return th.cat([bits, self._planes(step_phases(episode_steps, self.time_periods), like)], 1)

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
