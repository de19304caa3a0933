"""
The sampling model's network for grey image frames (Atari after ``AtariWrapper``): ``PixelSampledDynamics``, each
outcome a frame of per-pixel logistics discretised to the 256 grey levels (``discretized_logistic_log_prob``).
"""

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.outcome_mixture import REWARD_VALUES, OutcomeMixture, check_sizes, step_bits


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
