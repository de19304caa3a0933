"""
The validator D of paper 2.2: a conv + fc classifier with a sigmoid output that judges whether a frame
``f_{k+1}`` is real or predicted, given the history frames ``f_{k-2..k}`` and the action (eq. 6).
"""

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_dyna.env_model import MODEL_ARCHS, conv_encoder
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import FrameValidator


class LeakyReLU(nn.LeakyReLU):
    """LeakyReLU(0.2), the DCGAN discriminator's activation: with plain ReLU, D's units died in our Pong runs
    and D collapsed to a constant 0.5 (loss 2 ln 2) that rejects every frame at T = 0.8."""

    def __init__(self) -> None:
        super().__init__(0.2)


VALIDATOR_FAKE_TERMS = ("per_fake", "mean")


class Validator(FrameValidator):
    """
    The paper's validator D: a conv + fc classifier of the context, the candidate frame and the action (DCGAN-style
    LeakyReLU), the default ``FrameValidator``.

    :param spec: the frame layout of the observations
    :param n_actions: number of discrete actions
    :param arch: the environment model's preset; the validator uses its ``validator_convs``
    :param hidden: width of the fully connected layer
    """

    def __init__(self, spec: FrameSpec, n_actions: int, arch: str, hidden: int = 256) -> None:
        super().__init__()
        self.spec = spec
        self.n_actions = n_actions
        if spec.is_image:
            _, height, width = spec.obs_shape
            in_channels = (spec.n_context + 1) * spec.frame_size
            convs = MODEL_ARCHS[arch].validator_convs
            self.features: nn.Module
            self.features, sizes = conv_encoder(in_channels, convs, height, width, activation=LeakyReLU)
            flat = convs[-1][0] * sizes[-1][0] * sizes[-1][1]
        else:
            self.features = nn.Identity()
            flat = (spec.n_context + 1) * spec.float_frame_size
        self.head = nn.Sequential(nn.Linear(flat + n_actions, hidden), LeakyReLU(), nn.Linear(hidden, 1))

    def forward(self, context: th.Tensor, frame: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param context: the conditioning frames in storage form (``FrameSpec.context``)
        :param frame: the candidate next frame in storage form
        :param actions: integer actions, ``(B,)``
        :return: the logit of "real"; ``sigmoid`` of it is D's probability
        """
        spec = self.spec
        x = th.cat([spec.to_float(context), spec.to_float(frame)], dim=1)
        features = self.features(x).flatten(1)
        one_hot = F.one_hot(actions.long(), self.n_actions).float()
        return self.head(th.cat([features, one_hot], dim=1)).squeeze(1)


def validator_loss(
    validator: FrameValidator,
    context: th.Tensor,
    real_frames: th.Tensor,
    fake_frames: th.Tensor,
    actions: th.Tensor,
    fake_term: str = "per_fake",
    fake_context: th.Tensor | None = None,
    is_fake: th.Tensor | None = None,
) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """
    The conditioned GAN objective of eq. (6), as a loss to minimise:
    ``-1/m sum [ log D(f_5 | f_2..4, a) + log(1 - D(G(f_1..4, a) | f_2..4, a)) ]``.

    A prediction that is the real frame is a real frame, not a fake one: it is left out of the fake term (this
    happens often with MinAtar's binary frames, rarely with Atari pixels). "Is" as the ground truth has it
    (``FrameSpec.frames_match``): exactly for binary frames, within the clipped loss's tolerance for pixels and
    within the vector tolerance for vectors, whose predictions are never identical.
    How the remaining fake terms are averaged (``fake_term``):

    - ``"per_fake"``: over the wrong predictions only. As the model improves, the few wrong ones weigh as much as
      a whole batch, and D's scores of real frames fall with them;
    - ``"mean"``: over the whole batch, as eq. (6) writes it (1/m): an exact prediction adds nothing to the fake
      side, so the fake side weakens as the model gets better.

    :param validator: D
    :param context: the conditioning frames ``f_2..f_4`` in storage form
    :param real_frames: the real next frames ``f_5``
    :param fake_frames: the model's predictions ``G(f_1..f_4, a)`` in storage form
    :param actions: the actions ``a``
    :param fake_term: ``"per_fake"`` or ``"mean"`` (above)
    :param fake_context: the frames the fakes are conditioned on, when they are not the real ones (a prediction
        deep in a rollout, in its imagined context, as planning asks D about it); default ``context``
    :param is_fake: which fakes count as fake (default: those that differ from the real frame)
    :return: the loss, the real and fake logits (detached) for accuracy metrics, and which fakes count as fake
        (1.0 / 0.0: a mask rather than a selection, so no step waits for the device to count them)
    """
    real_logits = validator(context, real_frames, actions)
    fake_logits = validator(context if fake_context is None else fake_context, fake_frames, actions)
    if is_fake is None:  # the ground truth's notion of a right frame: exact, or within the frames' tolerance
        is_fake = ~validator.spec.frames_match(fake_frames, real_frames)
    is_fake = is_fake.float()
    real_term = F.binary_cross_entropy_with_logits(real_logits, th.ones_like(real_logits))
    fake_terms = F.binary_cross_entropy_with_logits(fake_logits, th.zeros_like(fake_logits), reduction="none")
    normaliser = is_fake.sum().clamp(min=1.0) if fake_term == "per_fake" else float(len(fake_terms))
    fake = (fake_terms * is_fake).sum() / normaliser
    return real_term + fake, real_logits.detach(), fake_logits.detach(), is_fake
