"""
The sampling model's network for state vectors (classic control): ``VectorSampledDynamics``, each outcome a diagonal
Gaussian over the next state.
"""

import math

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.outcome_mixture import REWARD_VALUES, OutcomeMixture, check_sizes, step_bits


class VectorSampledDynamics(OutcomeMixture):
    """
    The sampling model for state vectors (classic control): a mixture of ``n_outcomes`` diagonal Gaussians over the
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
