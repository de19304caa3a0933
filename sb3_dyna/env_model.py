"""
The action-conditional environment model of paper 2.1 (Oh et al. 2015, with the reward head of
Leibfried et al. 2016), its architecture presets, and its K-step training loss (eq. 4). An optional termination
head predicts whether the episode ends, so imagined rows can carry ``done`` as real rows do. With
``outcome_head="frames"`` the reward and the termination are read from the transition's frames instead
(``TransitionOutcome``: the stack, the next frame and the action), so an exact frame comes with its outcome.

Data flow of one prediction::

    stacked frames S_k ──conv encoder──► flatten ⊕ reward history ──fc──► h
    one-hot a_k ──────────────────────────────────────────────────────► W_a a
                                       (W_h h) ⊙ (W_a a)   (multiplicative action interaction)
                                                 │ fc
                                  ┌──────────────┴──────────────┐
                        fc + deconv decoder               reward head (and termination head)
                         next frame f_{k+1}                 r_{k+1}   (P(episode ends))
"""

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.buffers import Windows
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import ModelLoss, ModelState, SimulatedStep, WorldModel

# (out_channels, kernel, stride, padding) per conv layer, the hidden width and the action-factor width
ConvSpec = tuple[tuple[int, int, int, int], ...]


@dataclass(frozen=True)
class ModelArch:
    """An architecture preset of the environment model (and, with ``validator_convs``, of the validator)."""

    convs: ConvSpec
    hidden: int
    factor: int
    validator_convs: ConvSpec
    skips: bool = False  # add each encoder layer's output to its mirrored decoder layer's input (U-Net style)
    # squeeze the last conv layer's channels to this many with a 1x1 conv before the fc layers, and back after them
    # (their cost scales with it); with skips, the full-channel maps still reach the decoder
    fc_channels: int | None = None


MODEL_ARCHS: dict[str, ModelArch] = {
    # Oh et al. 2015 reference sizes at 84 x 84 grey input: the GPU setting (about 0.5 s per batch-32 update on 2 CPU cores)
    "oh2015": ModelArch(
        convs=((64, 8, 2, 3), (128, 6, 2, 2), (128, 6, 2, 2), (128, 4, 2, 1)),
        hidden=2048,
        factor=2048,
        validator_convs=((32, 8, 4, 0), (64, 4, 2, 0), (64, 3, 1, 0)),
    ),
    # Nature-CNN-sized encoder with its mirror decoder: the CPU default for Atari-sized images. The skips
    # carry where things are past the fc bottleneck: on real Freeway frames, after 400 updates the 1-step
    # error was 0.89x copy-last's with them (tests/test_env_model.py) and 1.01x without (300 updates)
    "nature": ModelArch(
        convs=((32, 8, 4, 0), (64, 4, 2, 0), (64, 3, 1, 0)),
        hidden=512,
        factor=512,
        validator_convs=((32, 8, 4, 0), (64, 4, 2, 0), (64, 3, 1, 0)),
        skips=True,
    ),
    # Small images such as MinAtar's 10 x 10 x C: stride-1 3x3 convolutions keep every cell. With the skips,
    # 2,000 1-step updates at lr 1e-4 predicted 77% of held-out MinAtar Breakout next frames exactly, 26% without
    "small": ModelArch(
        convs=((32, 3, 1, 1), (32, 3, 1, 1)),
        hidden=256,
        factor=256,
        validator_convs=((16, 3, 1, 1),),
        skips=True,
    ),
    # Vector and Discrete observations
    "mlp": ModelArch(convs=(), hidden=256, factor=256, validator_convs=()),
}
MIN_NATURE_SIZE = 36  # the Nature encoder needs at least 36 x 36 pixels


def resolve_arch(name: str, spec: FrameSpec) -> str:
    """
    :param name: ``"auto"`` or a key of ``MODEL_ARCHS``
    :param spec: the frame layout of the observations
    :return: the preset to build, checked against the observation
    """
    if name not in ("auto", *MODEL_ARCHS):
        raise ValueError(f"model_arch={name!r} is unknown: use 'auto' or one of {sorted(MODEL_ARCHS)}")
    if name == "auto":
        if not spec.is_image:
            return "mlp"
        return "nature" if min(spec.obs_shape[1:]) >= MIN_NATURE_SIZE else "small"
    if name != "mlp" and not spec.is_image:
        raise ValueError(f"model_arch={name!r} needs image observations (C, H, W), got shape {spec.obs_shape}: use 'mlp' or 'auto'")
    if name in ("nature", "oh2015") and min(spec.obs_shape[1:]) < MIN_NATURE_SIZE:
        raise ValueError(
            f"model_arch={name!r} needs images of at least {MIN_NATURE_SIZE} x {MIN_NATURE_SIZE}, "
            f"got {spec.obs_shape[1:]}: use 'small' or 'auto'"
        )
    return name


def outcome_defaults(
    spec: FrameSpec, predict_termination: bool | None, termination_weight: float | None, outcome_head: str
) -> tuple[bool, float, str]:
    """
    The settings left to the observation (None, ``"auto"``) made concrete: state vectors read their reward and
    termination from the transition's two states, with a termination head weighted 10x (CartPole, 20k steps, the
    defaults otherwise: 83% of imagined rows valid against 42% with the paper's heads and no termination);
    images keep the paper's model (no termination head, the bottleneck's reward head).
    """
    vector = spec.kind == "vector"
    return (
        vector if predict_termination is None else predict_termination,
        (10.0 if vector else 1.0) if termination_weight is None else termination_weight,
        ("frames" if vector else "bottleneck") if outcome_head == "auto" else outcome_head,
    )


def conv_encoder(
    in_channels: int, convs: ConvSpec, height: int, width: int, activation: type[nn.Module] = nn.ReLU
) -> tuple[nn.Sequential, list[tuple[int, int]]]:
    """A conv stack and the spatial size of each layer's input and of the final output."""
    layers: list[nn.Module] = []
    sizes = [(height, width)]
    for out_channels, kernel, stride, padding in convs:
        layers += [nn.Conv2d(in_channels, out_channels, kernel, stride, padding), activation()]
        height = (height + 2 * padding - kernel) // stride + 1
        width = (width + 2 * padding - kernel) // stride + 1
        if height < 1 or width < 1:
            raise ValueError(f"the conv stack {convs} shrinks the image below 1 x 1")
        sizes.append((height, width))
        in_channels = out_channels
    return nn.Sequential(*layers), sizes


def shift_reward_history(history: th.Tensor, reward: th.Tensor) -> th.Tensor:
    """The reward history of the next stack: drop the oldest reward, append the (clipped) newest."""
    if history.shape[1] == 0:
        return history
    return th.cat([history[:, 1:], reward.clamp(-1.0, 1.0).unsqueeze(1)], dim=1)


class Prediction(NamedTuple):
    """The raw outputs of one forward pass of the model."""

    frame: th.Tensor  # the raw next-frame output (see ``FrameSpec.decode``)
    reward: th.Tensor | None  # the predicted clipped reward, ``(B,)``; None when ``TransitionOutcome`` predicts it
    termination: th.Tensor | None  # the logit of "this transition ends the episode", ``(B,)``; None without the head


class ImaginedStep(NamedTuple):
    """One predicted transition in storage form, as planning stores it."""

    frame: th.Tensor  # the predicted next frame
    reward: th.Tensor  # the predicted reward, clipped to [-1, 1] (and rounded with ``round_reward``)
    next_state: th.Tensor  # the next stack: the current one shifted, plus ``frame``
    next_history: th.Tensor  # the reward history of ``next_state``
    terminated: th.Tensor  # the predicted termination (bool); all False without a termination head
    sure: th.Tensor  # the model is sure of the step's outcome (``outcome_margin``); all True without a margin


REWARD_CLASSES = 3  # clipped rewards -1, 0, 1


class TransitionOutcome(nn.Module):
    """
    The reward class (-1, 0, 1) and the termination of a transition read from its frames: ``R(s, a, s')``, trained on
    real next frames and applied to predicted ones. The bottleneck heads of Oh et al. see only the hidden vector h,
    and with the skip connections the decoder draws where things are without it: on MinAtar SpaceInvaders a 100k-step
    grid agent's model drew 58% of the next frames of scoring steps exactly, while its whole transition, rounded
    reward included, was right on 0.7% (results/strong_minatar/diagnosis_SpaceInvaders.md). What ends an episode or
    scores is visible in s and s'.

    :param spec: the frame layout of the observations
    :param n_actions: number of discrete actions
    :param convs: the conv layers over the stack, the next frame and the action planes (images)
    :param hidden: the width of the fc layer (vectors)
    :param predict_termination: also predict the termination logit
    """

    def __init__(self, spec: FrameSpec, n_actions: int, convs: ConvSpec, hidden: int, predict_termination: bool) -> None:
        super().__init__()
        self.spec, self.n_actions, self.predict_termination = spec, n_actions, predict_termination
        if spec.is_image:
            channels, height, width = spec.obs_shape
            self.encoder, _ = conv_encoder(channels + spec.frame_size + n_actions, convs, height, width)
            features = 2 * convs[-1][0]  # max- and mean-pooled over the image: where it happens does not matter
        else:
            inputs = spec.float_frame_size * (spec.n_stack + 1) + n_actions
            self.encoder = nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
            features = hidden
        self.head = nn.Linear(features, REWARD_CLASSES + int(predict_termination))

    def forward(self, obs: th.Tensor, next_frame: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        """
        :param obs: float observations (``FrameSpec.to_float``)
        :param next_frame: the float next frame (``FrameSpec.to_float`` of storage form)
        :param actions: integer actions, ``(B,)``
        :return: the reward-class logits ``(B, 3)`` and the termination logit ``(B,)`` (None without it)
        """
        one_hot = F.one_hot(actions.long(), self.n_actions).float()
        if self.spec.is_image:
            planes = one_hot[:, :, None, None].expand(-1, -1, *obs.shape[2:])
            x = self.encoder(th.cat([obs, next_frame, planes], dim=1))
            x = th.cat([x.amax(dim=(2, 3)), x.mean(dim=(2, 3))], dim=1)
        else:
            x = self.encoder(th.cat([obs.flatten(1), next_frame.flatten(1), one_hot], dim=1))
        out = self.head(x)
        return out[:, :REWARD_CLASSES], out[:, REWARD_CLASSES] if self.predict_termination else None


def reward_classes(rewards: th.Tensor) -> th.Tensor:
    """Clipped rewards as class indices 0, 1, 2 (for -1, 0, 1)."""
    return rewards.clamp(-1.0, 1.0).round().long() + 1


class EnvironmentModel(WorldModel):
    """
    Predicts the next frame and the (clipped) reward from a stack of frames, the reward history of the
    transitions inside the stack and the action: the paper's model G, the default ``WorldModel``. Its memory
    (``ModelState.memory``) is that reward history.

    :param spec: the frame layout of the observations
    :param n_actions: number of discrete actions
    :param arch: a preset name of ``MODEL_ARCHS``, or ``"auto"`` (by observation space: ``resolve_arch``)
    :param predict_delta: for pixel and vector frames, output the change to the newest input frame
        (``f_{k+1} = f_k + delta``), so an untrained model starts as "copy the last frame";
        False outputs the frame itself, as Oh et al. do
    :param predict_termination: add a head that predicts whether a transition ends the episode (trained on
        terminations, not on time-limit truncations); an imagined step is terminal when its probability is above
        ``termination_threshold``; None: by observation (``outcome_defaults``)
    :param round_reward: imagined rewards are the prediction rounded to the nearest of -1, 0, 1, the values clipped
        real rewards take (a regression alone leaves small non-zero rewards on every imagined row)
    :param termination_threshold: the head's probability above which an imagined step ends the episode
    :param termination_weight: the weight of terminal transitions in the head's cross-entropy (``pos_weight``):
        terminations are a few % of transitions, and fewer as the agent improves, so an unweighted head can learn
        "never"; None: by observation (``outcome_defaults``)
    :param outcome_margin: an imagined step is *sure* when its clipped reward lies within this of -1, 0 or 1 (with
        ``outcome_head="frames"``: its reward class has a probability of at least 1 - margin) and (with the
        termination head) its termination probability within this of 0 or 1; planning stops a rollout before a step
        that is not (None: every step is sure). A frame validator never sees the outcome, and a row that bootstraps
        through a real termination, or keeps a reward of 0.5, is wrong however right its frame is
    :param outcome_head: ``"bottleneck"``: reward (and termination) heads on the hidden vector, as Oh et al. and
        Leibfried et al.; ``"frames"``: a ``TransitionOutcome`` reads them from the stack, the predicted next frame and
        the action, the reward as a class of -1, 0, 1 (imagined rewards then take those values); ``"auto"``: by
        observation (``outcome_defaults``)
    """

    def __init__(
        self,
        spec: FrameSpec,
        n_actions: int,
        arch: str = "auto",
        predict_delta: bool = True,
        predict_termination: bool | None = None,
        round_reward: bool = False,
        termination_threshold: float = 0.5,
        termination_weight: float | None = None,
        outcome_margin: float | None = None,
        outcome_head: str = "auto",
    ) -> None:
        super().__init__(spec, n_actions)
        if outcome_head not in ("auto", "bottleneck", "frames"):
            raise ValueError(f"model_outcome_head={outcome_head!r} must be 'auto', 'bottleneck' or 'frames'")
        predict_termination, termination_weight, outcome_head = outcome_defaults(
            spec, predict_termination, termination_weight, outcome_head
        )
        self.predict_termination = predict_termination
        arch = resolve_arch(arch, spec)
        self.predict_delta = predict_delta and spec.kind in ("pixels", "vector")
        self.round_reward = round_reward
        self.termination_logit = math.log(termination_threshold / (1.0 - termination_threshold))  # p > t as a logit
        self.termination_weight = termination_weight
        self.outcome_margin = outcome_margin
        self.arch_name = arch
        preset = MODEL_ARCHS[arch]
        self.skips = preset.skips
        self.reward_history = max(spec.n_stack - 1, 0)  # rewards of the transitions inside the stack
        if spec.is_image:
            channels, height, width = spec.obs_shape
            self.encoder, self._sizes = conv_encoder(channels, preset.convs, height, width)
            last_channels = preset.convs[-1][0]
            fc_channels = preset.fc_channels or last_channels
            self.squeeze = nn.Sequential(nn.Conv2d(last_channels, fc_channels, 1), nn.ReLU()) if preset.fc_channels else nn.Identity()
            self.unsqueeze = nn.Sequential(nn.Conv2d(fc_channels, last_channels, 1), nn.ReLU()) if preset.fc_channels else nn.Identity()
            self._conv_out = (fc_channels, *self._sizes[-1])
            flat = fc_channels * self._sizes[-1][0] * self._sizes[-1][1]
        else:
            self.encoder = nn.Sequential(nn.Linear(spec.float_frame_size * spec.n_stack, preset.hidden), nn.ReLU())
            flat = preset.hidden
        self.encoder_fc = nn.Sequential(nn.Linear(flat + self.reward_history, preset.hidden), nn.ReLU())
        # Multiplicative action interaction (Oh et al.): (W_h h) * (W_a a), then W_d back to the hidden width
        self.state_factor = nn.Linear(preset.hidden, preset.factor)
        self.action_factor = nn.Linear(n_actions, preset.factor, bias=False)
        self.decoder_fc = nn.Sequential(nn.Linear(preset.factor, preset.hidden), nn.ReLU())
        self.outcome = None
        self.reward_head = self.termination_head = None
        if outcome_head == "frames":
            self.outcome = TransitionOutcome(spec, n_actions, preset.convs, preset.hidden, predict_termination)
        else:
            self.reward_head = nn.Linear(preset.hidden, 1)
            self.termination_head = nn.Linear(preset.hidden, 1) if predict_termination else None
        if spec.is_image:
            self.decoder_in = nn.Sequential(nn.Linear(preset.hidden, flat), nn.ReLU())
            deconvs = []
            in_channels = [spec.obs_shape[0]] + [c[0] for c in preset.convs[:-1]]
            for index in reversed(range(len(preset.convs))):
                out_channels, kernel, stride, padding = preset.convs[index]
                target = spec.frame_size if index == 0 else in_channels[index]
                deconvs.append(nn.ConvTranspose2d(out_channels, target, kernel, stride, padding))
            self.deconvs = nn.ModuleList(deconvs)
        else:
            self.decoder_out = nn.Linear(preset.hidden, spec.float_frame_size)

    def parameter_groups(self, outcome_learning_rate: float) -> list[dict]:
        """
        The optimizer's parameter groups: first the frame model's (the curriculum sets its learning rate, the
        trainer moves ``param_groups[0]``), then a ``TransitionOutcome``'s at its own rate, when there is one.
        """
        if self.outcome is None:
            return [{"params": list(self.parameters())}]
        apart = {id(parameter) for parameter in self.outcome.parameters()}
        return [
            {"params": [p for p in self.parameters() if id(p) not in apart]},
            {"params": list(self.outcome.parameters()), "lr": outcome_learning_rate},
        ]

    def outcome_modules(self) -> list[nn.Module]:
        """The ``TransitionOutcome`` network, when the outcome is read from the frames (``outcome_head="frames"``)."""
        return [] if self.outcome is None else [self.outcome]

    def outcome_loss(self, windows: Windows) -> th.Tensor:
        """
        The ``TransitionOutcome``'s loss alone, on the real stacks and next frames of one-step windows (as
        ``multi_step_loss`` trains it): the reward class's cross-entropy and the termination's (``termination_loss``).

        :param windows: one-step real windows, tensors on the device
        :return: the loss (batch mean, differentiable)
        """
        assert self.outcome is not None, "outcome_modules is empty without a TransitionOutcome"
        w: Any = windows
        logits, termination = self.outcome(self.spec.to_float(w.obs), self.spec.to_float(w.next_frames[:, 0]), w.actions[:, 0])
        loss = F.cross_entropy(logits, reward_classes(w.rewards[:, 0]))
        return loss if termination is None else loss + self.termination_loss(termination, w.terminations[:, 0])

    def termination_loss(self, logit: th.Tensor, terminated: th.Tensor) -> th.Tensor:
        """The termination head's cross-entropy, terminal transitions weighted ``termination_weight`` (batch mean)."""
        weight = None if self.termination_weight == 1.0 else logit.new_tensor(self.termination_weight)
        return F.binary_cross_entropy_with_logits(logit, terminated.float(), pos_weight=weight)

    def forward(self, obs: th.Tensor, reward_history: th.Tensor, actions: th.Tensor) -> Prediction:
        """
        :param obs: float observations (``FrameSpec.to_float``), shape ``(B, *obs_shape)`` or ``(B, n)``
        :param reward_history: clipped rewards of the transitions inside the stack, shape ``(B, n_stack - 1)``
        :param actions: integer actions, shape ``(B,)``
        :return: the raw next-frame output, the predicted reward and the termination logit
        """
        skips = []
        features = obs
        for layer in self.encoder:
            features = layer(features)
            if self.skips and isinstance(layer, nn.ReLU):  # each conv layer's activated output
                skips.append(features)
        if self.spec.is_image:
            features = self.squeeze(features)
        features = features.flatten(1)
        hidden = self.encoder_fc(th.cat([features, reward_history], dim=1) if self.reward_history else features)
        one_hot = F.one_hot(actions.long(), self.n_actions).float()
        hidden = self.decoder_fc(self.state_factor(hidden) * self.action_factor(one_hot))
        reward = None if self.reward_head is None else self.reward_head(hidden).squeeze(1)
        termination = None if self.termination_head is None else self.termination_head(hidden).squeeze(1)
        if self.spec.is_image:
            x = self.unsqueeze(self.decoder_in(hidden).view(-1, *self._conv_out))
            for step, deconv in enumerate(self.deconvs):
                twin = len(self.deconvs) - 1 - step
                if self.skips:
                    x = x + skips[twin]
                # the mirrored layer restores exactly the size its encoder twin received, for any H x W
                x = deconv(x, output_size=self._sizes[twin])
                if step < len(self.deconvs) - 1:
                    x = F.relu(x)
        else:
            x = self.decoder_out(hidden)
        if self.predict_delta:
            x = x + self.spec.newest(obs)
        return Prediction(x, reward, termination)

    def step(self, state: ModelState, actions: th.Tensor) -> SimulatedStep:
        """One imagined step (``WorldModel``): ``imagine_step`` on the state's stacks and reward histories."""
        assert isinstance(state.memory, th.Tensor)  # this model's memory is the reward history alone
        step = self.imagine_step(state.obs, state.memory, actions)
        return SimulatedStep(step.frame, step.reward, step.terminated, step.sure, ModelState(step.next_state, step.next_history))

    def predict_frames(self, state: ModelState, actions: th.Tensor) -> th.Tensor:
        """The next frames alone (the validator's fakes), without the outcome network."""
        return self.spec.decode(self(self.spec.to_float(state.obs), state.memory, actions).frame)

    def loss(self, windows: Windows) -> ModelLoss:
        """The K-step loss of eq. (4) on real windows (``multi_step_loss``), its one-step frames in storage form."""
        w: Any = windows  # tensors, as the trainer passes them
        parts = multi_step_loss(self, w.obs, w.reward_history, w.actions, w.rewards, w.next_frames, w.terminations)
        assert parts.first_frame is not None
        return parts._replace(first_frame=self.spec.decode(parts.first_frame))

    def imagine_step(self, state: th.Tensor, reward_history: th.Tensor, actions: th.Tensor) -> ImaginedStep:
        """
        Predict one step from observations in storage form and decode it back to storage form.

        :param state: observations in storage form, ``(B, *obs_shape)``
        :param reward_history: their clipped reward histories, ``(B, n_stack - 1)``
        :param actions: integer actions, ``(B,)``
        """
        obs = self.spec.to_float(state)
        raw, reward, termination = self(obs, reward_history, actions)
        frame = self.spec.decode(raw)
        sure = th.ones_like(actions, dtype=th.bool)
        if self.outcome is not None:  # the outcome of the frame the model drew, as the replay buffer will hold it
            logits, termination = self.outcome(obs, self.spec.to_float(frame), actions)
            confidence, classes = th.softmax(logits, dim=1).max(dim=1)
            reward = (classes - 1).to(obs.dtype)
            if self.outcome_margin is not None:
                sure = confidence >= 1.0 - self.outcome_margin
        else:
            reward = reward.clamp(-1.0, 1.0)
            if self.outcome_margin is not None:
                sure = (reward - reward.round()).abs() <= self.outcome_margin
        if self.outcome_margin is not None:
            if termination is not None:
                probability = th.sigmoid(termination)
                sure &= th.minimum(probability, 1.0 - probability) <= self.outcome_margin
        if self.round_reward:
            reward = reward.round()
        terminated = th.zeros_like(actions, dtype=th.bool) if termination is None else termination > self.termination_logit
        return ImaginedStep(frame, reward, self.spec.shift(state, frame), shift_reward_history(reward_history, reward), terminated, sure)


def multi_step_loss(
    model: EnvironmentModel,
    obs: th.Tensor,
    reward_history: th.Tensor,
    actions: th.Tensor,
    rewards: th.Tensor,
    next_frames: th.Tensor,
    terminations: th.Tensor | None = None,
) -> ModelLoss:
    """
    The K-step objective of eq. (4), predictions fed back into the model:
    ``L_K = 1/(2K) sum_k ( ||f_hat_k - f_k||^2 + (r_hat_k - r_k)^2 )``, frame term clipped as ``max(loss, C)``.
    With a termination head, its binary cross-entropy joins each step's sum (not in the paper, whose model
    predicts no terminations). With a ``TransitionOutcome`` the reward term is the cross-entropy of the reward
    class, and the outcome is learnt on the real stacks and real next frames of the window at every step.

    :param model: the environment model
    :param obs: start observations in storage form, ``(B, *obs_shape)``
    :param reward_history: clipped reward history of the start stacks, ``(B, n_stack - 1)``
    :param actions: the K actions taken, ``(B, K)``
    :param rewards: the K clipped rewards received, ``(B, K)``
    :param next_frames: the K true next frames in storage form, ``(B, K, *frame_shape)``
    :param terminations: whether each of the K transitions ended the episode, ``(B, K)`` (needed with the head)
    :return: the loss and its parts (``first_frame``: the raw one-step output)
    """
    spec = model.spec
    horizon = actions.shape[1]
    x = spec.to_float(obs)
    frame_loss = th.zeros((), device=obs.device)
    reward_loss = th.zeros((), device=obs.device)
    termination_loss = th.zeros((), device=obs.device)
    first_frame = None
    real = x  # the real stack at step k, where TransitionOutcome learns (on real frames, not the fed-back ones)
    for k in range(horizon):
        raw, reward, termination = model(x, reward_history, actions[:, k])
        if k == 0:
            first_frame = raw.detach()
        frame_loss = frame_loss + spec.frame_loss(raw, next_frames[:, k]).mean()
        if model.outcome is not None:
            real_next = spec.to_float(next_frames[:, k])
            logits, termination = model.outcome(real, real_next, actions[:, k])
            reward_loss = reward_loss + F.cross_entropy(logits, reward_classes(rewards[:, k]))
            reward = rewards[:, k]  # the reward history of the fed-back stack: the outcome is not part of the prediction
            real = spec.shift(real, real_next)
        else:
            reward_loss = reward_loss + F.mse_loss(reward, rewards[:, k])
        if termination is not None:
            if terminations is None:
                raise ValueError("a model with a termination head needs the terminations of its training windows")
            termination_loss = termination_loss + model.termination_loss(termination, terminations[:, k])
        # multi-step training: the predicted frame joins the last frames of the stack (paper 2.1)
        x = spec.shift(x, spec.soft(raw))
        reward_history = shift_reward_history(reward_history, reward)
    loss = (frame_loss + reward_loss + termination_loss) / (2 * horizon)  # eq. (4)
    return ModelLoss(loss, frame_loss.detach() / horizon, reward_loss.detach() / horizon, termination_loss.detach() / horizon, first_frame)
