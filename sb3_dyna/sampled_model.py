"""
A sampling world model for MinAtar-sized binary frames: one next frame *drawn* from what the game can produce,
not the mean of those outcomes.

A deterministic model of a game with random spawns or hidden timers predicts the average next frame, a frame the
emulator never produces (half a car, a faint enemy in every free row). Here the randomness of a step lives in a
small discrete latent (DreamerV2's categoricals): the decoder maps (what the frames say, z) to one coherent frame,
and different draws of z give different, each self-consistent, outcomes. Hidden timers that are functions of the
frame count are made readable by the episode step as binary bit planes.

Data flow of one step::

    last `history` frames ⊕ one-hot a_{t-1}, a_t ⊕ bits of the episode step ──3x3 convs──► h ──fc──► u ──► planes g
                                         features = h ⊕ g
            posterior q(z | features, real next frame) in training,  prior p(z | u) when sampling
                         z: n_latents one-hot categoricals (straight-through)
          features ⊕ z broadcast as planes ⊕ fc(u, z) as planes ──3x3 convs──► Bernoulli logits of the next frame
    outcome heads: (newest frame, next frame, a_t planes, step bits) ──convs──► reward over {-1, 0, +1}, termination

This module is self-contained (plain tensors in, plain tensors out); it does not implement
``sb3_dyna.interfaces.WorldModel``.
"""

import math

import torch as th
import torch.nn.functional as F
from torch import nn

# reward classes of the clipped reward: index 0, 1, 2 <-> -1, 0, +1
REWARD_VALUES = (-1.0, 0.0, 1.0)


class SampledDynamics(nn.Module):
    """
    Action-conditional next-frame model with a discrete latent for the game's randomness.

    Rare outcomes (a reward, the end of an episode) count through loss weights rather than oversampling: the
    model's training batches are drawn from the recent buffer as they come, and a weight needs no second sampler
    (nor a record of which rows were rewarded) beside it.

    :param n_channels: channels of a frame (MinAtar: one per object kind)
    :param n_actions: number of discrete actions
    :param height: frame height in cells
    :param width: frame width in cells
    :param history: frames the model sees, oldest first (at an episode start the first frame repeated)
    :param n_latents: number of categorical latent variables
    :param n_classes: classes of each categorical
    :param hidden: channels of the conv layers (the fc layers have ``4 * hidden`` units)
    :param time_bits: bit planes of the episode step: timers that are functions of the frame count (and their
        moduli) read off the low bits; steps past ``2 ** time_bits`` wrap around
    :param reward_weight: loss weight of transitions with a nonzero reward
    :param termination_weight: loss weight of terminal transitions
    :param kl_balance: weight of the KL term that trains the prior (DreamerV2's balancing; the posterior's
        term gets ``1 - kl_balance``), so the prior learns to match the posterior more than the posterior is
        pulled towards a still-poor prior
    :param free_nats: no KL penalty below this many nats (batch mean), so a deterministic step need not squeeze
        the latent to nothing and a random one keeps the room its outcomes need
    :param head_time_bits: the outcome heads also read the step's bit planes (Freeway ends on a hidden time
        limit, which no frame shows)
    """

    def __init__(
        self,
        n_channels: int,
        n_actions: int,
        height: int = 10,
        width: int = 10,
        history: int = 4,
        n_latents: int = 8,
        n_classes: int = 8,
        hidden: int = 64,
        time_bits: int = 12,
        reward_weight: float = 10.0,
        termination_weight: float = 10.0,
        kl_balance: float = 0.8,
        free_nats: float = 1.0,
        head_time_bits: bool = True,
    ) -> None:
        super().__init__()
        if not 0.0 <= kl_balance <= 1.0:
            raise ValueError(f"kl_balance must lie in [0, 1], got {kl_balance}")
        self.n_channels, self.n_actions, self.height, self.width = n_channels, n_actions, height, width
        self.history, self.n_latents, self.n_classes, self.time_bits = history, n_latents, n_classes, time_bits
        self.reward_weight, self.termination_weight = reward_weight, termination_weight
        self.kl_balance, self.free_nats, self.head_time_bits = kl_balance, free_nats, head_time_bits
        cells, fc, planes, latent = height * width, 4 * hidden, max(hidden // 4, 1), n_latents * n_classes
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

        self.prior = nn.Sequential(nn.Linear(fc, fc), nn.ReLU(), nn.Linear(fc, latent))
        # the posterior squeezes its maps to `planes` channels before its fc layer: it needs where the real frame
        # differs from what the features expect, not another full-width fc
        self.posterior_conv = nn.Sequential(
            nn.Conv2d(features + n_channels, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, planes, 1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.posterior_fc = nn.Sequential(nn.Linear(planes * cells + fc, fc), nn.ReLU(), nn.Linear(fc, latent))

        # z as constant planes alone says *what* was drawn but not *where* (3x3 convs barely know absolute
        # position): an fc of (u, z) lays it out on the grid, e.g. the row of a spawn among the free rows
        self.latent_fc = nn.Sequential(nn.Linear(fc + latent, fc), nn.ReLU(), nn.Linear(fc, planes * cells))
        self.decoder = nn.Sequential(
            nn.Conv2d(features + latent + planes, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden, n_channels, 1),
        )

        # outcome heads read the transition's frames, not the trunk: an exactly drawn frame then comes with the
        # reward and termination that frame implies (a brick gone, the ball on the floor)
        head_in = 2 * n_channels + n_actions + (time_bits if head_time_bits else 0)
        head_width = max(hidden // 2, 1)
        self.outcome_conv = nn.Sequential(
            nn.Conv2d(head_in, head_width, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(head_width, head_width, 3, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.outcome_fc = nn.Sequential(nn.Linear(head_width * cells, 2 * hidden), nn.ReLU(), nn.Linear(2 * hidden, len(REWARD_VALUES) + 1))

    # ---- inputs -------------------------------------------------------------------------------------------------

    def _planes(self, values: th.Tensor, like: th.Tensor) -> th.Tensor:
        """``(B, k)`` values as ``(B, k, H, W)`` constant planes, in ``like``'s dtype."""
        return values.to(like.dtype)[:, :, None, None].expand(-1, -1, self.height, self.width)

    def _action_planes(self, actions: th.Tensor, like: th.Tensor) -> th.Tensor:
        return self._planes(F.one_hot(actions.long(), self.n_actions), like)

    def _time_planes(self, episode_steps: th.Tensor, like: th.Tensor) -> th.Tensor:
        bits = th.arange(self.time_bits, device=episode_steps.device)
        return self._planes((episode_steps.long()[:, None] >> bits) & 1, like)

    def _check(self, frames: th.Tensor) -> None:
        expected = (self.history, self.n_channels, self.height, self.width)
        if frames.dim() != 5 or tuple(frames.shape[1:]) != expected:
            raise ValueError(f"frames must be (B, {', '.join(map(str, expected))}), got {tuple(frames.shape)}")

    def trunk_features(
        self, frames: th.Tensor, previous_actions: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        What the inputs say about the next frame, before the latent.

        :return: the feature maps ``(B, hidden + hidden // 4, H, W)`` and the fc vector ``(B, 4 * hidden)``
        """
        self._check(frames)
        frames = frames.float()
        stack = frames.flatten(1, 2)
        x = th.cat(
            [
                stack,
                self._action_planes(previous_actions, stack),
                self._action_planes(actions, stack),
                self._time_planes(episode_steps, stack),
            ],
            1,
        )
        h = self.trunk(x)
        u = self.trunk_fc(h)
        g = self.trunk_planes(u).view(-1, self.global_planes, self.height, self.width)
        return th.cat([h, g], 1), u

    # ---- latent ---------------------------------------------------------------------------------------------------

    def prior_logits(self, u: th.Tensor) -> th.Tensor:
        """``(B, n_latents, n_classes)`` logits of p(z | inputs)."""
        return self.prior(u).view(-1, self.n_latents, self.n_classes)

    def posterior_logits(self, features: th.Tensor, u: th.Tensor, next_frame: th.Tensor) -> th.Tensor:
        """``(B, n_latents, n_classes)`` logits of q(z | inputs, the real next frame)."""
        maps = self.posterior_conv(th.cat([features, next_frame.to(features.dtype)], 1))
        return self.posterior_fc(th.cat([maps, u], 1)).view(-1, self.n_latents, self.n_classes)

    def _draw(self, logits: th.Tensor, generator: th.Generator | None = None) -> th.Tensor:
        """One-hot samples ``(B, n_latents, n_classes)`` with straight-through gradients (DreamerV2): the forward
        value is the hard sample, the gradient that of the probabilities."""
        probs = logits.softmax(-1)
        index = th.multinomial(probs.reshape(-1, self.n_classes), 1, generator=generator).view(probs.shape[:-1])
        hard = F.one_hot(index, self.n_classes).to(probs.dtype)
        return hard + probs - probs.detach()

    # ---- decoder and outcome heads --------------------------------------------------------------------------------

    def frame_logits(self, features: th.Tensor, u: th.Tensor, z: th.Tensor) -> th.Tensor:
        """``(B, C, H, W)`` Bernoulli logits of the next frame given the latent ``z`` ``(B, n_latents, n_classes)``."""
        z = z.flatten(1)
        laid_out = self.latent_fc(th.cat([u, z], 1)).view(-1, self.global_planes, self.height, self.width)
        return self.decoder(th.cat([features, self._planes(z, features), laid_out], 1))

    def outcome_logits(
        self, newest_frame: th.Tensor, next_frame: th.Tensor, actions: th.Tensor, episode_steps: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Reward and termination of the transition ``newest_frame`` -> ``next_frame`` under ``actions``.

        :return: reward logits ``(B, 3)`` over the clipped rewards (-1, 0, +1) and the termination logit ``(B,)``
        """
        newest_frame = newest_frame.float()
        parts = [newest_frame, next_frame.to(newest_frame.dtype), self._action_planes(actions, newest_frame)]
        if self.head_time_bits:
            parts.append(self._time_planes(episode_steps, newest_frame))
        out = self.outcome_fc(self.outcome_conv(th.cat(parts, 1)))
        return out[:, : len(REWARD_VALUES)], out[:, -1]

    # ---- training -------------------------------------------------------------------------------------------------

    def _kl(self, posterior: th.Tensor, prior: th.Tensor) -> th.Tensor:
        """KL(q || p) of logits ``(B, n_latents, n_classes)``, summed over the latents: ``(B,)`` nats."""
        log_q, log_p = posterior.log_softmax(-1), prior.log_softmax(-1)
        return (log_q.exp() * (log_q - log_p)).sum((-2, -1))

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
        The training loss of one batch of real transitions.

        :param frames: ``(B, history, C, H, W)`` the last frames, oldest first
        :param previous_actions: ``(B,)`` the action before the newest frame (0 at an episode start)
        :param actions: ``(B,)`` the transition's action
        :param episode_steps: ``(B,)`` frames since the episode began (of the newest frame)
        :param next_frame: ``(B, C, H, W)`` the real next frame, 0/1
        :param reward: ``(B,)`` the reward (clipped to [-1, 1] here)
        :param terminated: ``(B,)`` whether the step ended the episode
        :return: ``loss`` (differentiable total), ``frame`` (per-cell BCE summed over cells, batch mean), ``kl``
            (nats, summed over the latents, batch mean, before free nats), ``reward`` and ``termination``
            (weighted cross-entropies, batch means); the parts detached
        """
        features, u = self.trunk_features(frames, previous_actions, actions, episode_steps)
        target = next_frame.to(features.dtype)
        posterior, prior = self.posterior_logits(features, u, target), self.prior_logits(u)
        z = self._draw(posterior)
        frame_loss = (
            F.binary_cross_entropy_with_logits(self.frame_logits(features, u, z), target, reduction="none").flatten(1).sum(1).mean()
        )

        # KL balancing: the prior's side (posterior held fixed) weighs kl_balance, the posterior's the rest; free
        # nats on each side's batch mean, as DreamerV2 with free_avg
        kl = self._kl(posterior, prior)
        prior_side = self._kl(posterior.detach(), prior).mean().clamp(min=self.free_nats)
        posterior_side = self._kl(posterior, prior.detach()).mean().clamp(min=self.free_nats)
        kl_loss = self.kl_balance * prior_side + (1.0 - self.kl_balance) * posterior_side

        # the heads see the real next frame (teacher forcing): they learn what a real transition implies
        reward_logits, termination_logit = self.outcome_logits(frames[:, -1], target, actions, episode_steps)
        clipped = reward.to(features.dtype).clamp(-1.0, 1.0)
        reward_class = (clipped.round() + 1.0).long()
        reward_w = th.where(reward_class != 1, self.reward_weight, 1.0).to(features.dtype)
        reward_loss = (reward_w * F.cross_entropy(reward_logits, reward_class, reduction="none")).mean()
        done = terminated.to(features.dtype)
        termination_w = th.where(terminated.bool(), self.termination_weight, 1.0).to(features.dtype)
        termination_loss = (termination_w * F.binary_cross_entropy_with_logits(termination_logit, done, reduction="none")).mean()

        total = frame_loss + kl_loss + reward_loss + termination_loss
        parts = {"frame": frame_loss, "kl": kl.mean(), "reward": reward_loss, "termination": termination_loss}
        return {"loss": total, **{name: value.detach() for name, value in parts.items()}}  # the parts for logging

    # ---- sampling and likelihood ----------------------------------------------------------------------------------

    @th.no_grad()
    def sample(
        self,
        frames: th.Tensor,
        previous_actions: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        generator: th.Generator | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        Draw one next step per row: z from the prior, the frame as the decoder's logits > 0 given z (the cells are
        not drawn independently: the latent carries the step's randomness, so the frame stays coherent), then the
        outcome heads on that frame.

        :param generator: torch generator for z, on the inputs' device (None: torch's global one)
        :return: the next frame ``(B, C, H, W)`` float 0/1, the reward ``(B,)`` in {-1, 0, 1}, terminated ``(B,)`` bool
        """
        features, u = self.trunk_features(frames, previous_actions, actions, episode_steps)
        z = self._draw(self.prior_logits(u), generator)
        next_frame = (self.frame_logits(features, u, z) > 0).to(features.dtype)
        reward_logits, termination_logit = self.outcome_logits(frames[:, -1], next_frame, actions, episode_steps)
        values = th.tensor(REWARD_VALUES, dtype=features.dtype, device=features.device)
        return next_frame, values[reward_logits.argmax(-1)], termination_logit > 0  # p > 0.5 <=> logit > 0

    @th.no_grad()
    def log_likelihood_bits(
        self,
        frames: th.Tensor,
        previous_actions: th.Tensor,
        actions: th.Tensor,
        episode_steps: th.Tensor,
        next_frame: th.Tensor,
        n_samples: int = 16,
    ) -> th.Tensor:
        """
        An importance-sampled estimate of -log2 p(next_frame | inputs), the posterior as the proposal:
        p(x) ~= mean_s p(x | z_s) p(z_s) / q(z_s | x), z_s ~ q. By Jensen the estimate of log p is low on
        average (it tends to the truth as ``n_samples`` grows), so these bits are an upper bound in expectation.

        :param next_frame: ``(B, C, H, W)`` the frame to score, 0/1
        :param n_samples: latent draws per row
        :return: ``(B,)`` bits per frame
        """
        features, u = self.trunk_features(frames, previous_actions, actions, episode_steps)
        target = next_frame.to(features.dtype)
        log_q = self.posterior_logits(features, u, target).log_softmax(-1)
        log_p = self.prior_logits(u).log_softmax(-1)
        b = features.shape[0]

        # all draws of all rows in one batch of B * S, each row's draws side by side
        def repeat(x: th.Tensor) -> th.Tensor:
            return x.repeat_interleave(n_samples, 0)

        index = th.multinomial(log_q.exp().reshape(-1, self.n_classes), n_samples, replacement=True)  # (B * L, S)
        index = index.view(b, self.n_latents, n_samples).transpose(1, 2).reshape(b * n_samples, self.n_latents)
        z = F.one_hot(index, self.n_classes).to(features.dtype)
        logits = self.frame_logits(repeat(features), repeat(u), z)
        log_x = -F.binary_cross_entropy_with_logits(logits, repeat(target), reduction="none").flatten(1).sum(1)
        log_ratio = (repeat(log_p) - repeat(log_q)).gather(-1, index[..., None]).squeeze(-1).sum(1)
        log_px = th.logsumexp((log_x + log_ratio).view(b, n_samples), 1) - math.log(n_samples)
        return -log_px / math.log(2.0)
