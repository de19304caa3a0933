"""
How an observation splits into frames, and how frames move between storage (the replay buffer's dtype)
and the float tensors the environment model and the validator work on.

An observation is a stack of ``n_stack`` frames along its first axis (channel-first images, after SB3's
``VecTransposeImage``) or its last axis (vectors), newest frame last, as ``VecFrameStack`` builds it.
Four kinds of frames are supported:

- ``"pixels"``: uint8 images in 0..255 (Atari). Floats are ``pixel / 255``; the model outputs floats on that
  scale and is trained with the per-pixel squared error clipped from below (eq. 4 and ``max(loss, C)``).
- ``"binary"``: 0/1 channels (MinAtar). The model outputs logits, trained with a per-cell logistic loss;
  a predicted cell is on when its logit is positive.
- ``"vector"``: float Box observations. Squared error, predictions clipped to the space's bounds; a predicted
  vector counts as the true one when every entry is within ``VECTOR_ATOL + VECTOR_RTOL * |true|`` of it
  (continuous predictions are never exactly equal, so exact equality would call every one of them fake).
- ``"discrete"``: a Discrete observation. One-hot floats, cross-entropy, the predicted state is the argmax.
"""

from typing import Literal

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces

FrameKind = Literal["pixels", "binary", "vector", "discrete"]
VECTOR_ATOL = 0.01  # a vector frame's tolerance: absolute, in the observation's units
VECTOR_RTOL = 0.05  # and relative to each true entry (numpy.isclose's rule)


def frame_kind(observation_space: spaces.Space) -> FrameKind:
    """
    :param observation_space: the (already wrapped) observation space of the algorithm
    :return: the kind of frames it holds
    """
    if isinstance(observation_space, spaces.Discrete):
        return "discrete"
    if not isinstance(observation_space, spaces.Box):
        raise TypeError(
            f"DynaDQN's environment model supports Box and Discrete observations, got {type(observation_space).__name__}. "
            "Set planning_horizon=0 to train without planning."
        )
    integer = np.issubdtype(observation_space.dtype, np.integer) or observation_space.dtype == np.bool_
    if integer and np.all(observation_space.low == 0) and np.all(observation_space.high == 255):
        return "pixels"
    if integer and np.all(observation_space.low == 0) and np.all(observation_space.high == 1):
        return "binary"
    if integer:
        raise TypeError(
            f"Integer Box observations must span 0..255 (pixels) or 0..1 (binary) for the environment model, "
            f"got low={observation_space.low.min()}, high={observation_space.high.max()}."
        )
    return "vector"


class FrameSpec:
    """
    The frame layout of an observation space.

    :param observation_space: the algorithm's observation space (channel-first for images)
    :param n_stack: number of frames stacked in one observation (``VecFrameStack``'s ``n_stack``, 1 if none)
    :param frame_loss_clip: ``C`` of the clipped frame loss ``max(loss, C)`` for pixel frames,
        on the 0..255 scale per pixel (paper: 15); converted to the 0..1 float scale here
    """

    def __init__(self, observation_space: spaces.Space, n_stack: int = 1, frame_loss_clip: float = 15.0) -> None:
        self.kind = frame_kind(observation_space)
        self.observation_space = observation_space
        self.n_stack = n_stack
        # Squared error per pixel on the 0..1 scale equals the 0..255 one divided by 255^2
        self.frame_loss_clip = frame_loss_clip / 255.0**2
        if self.kind == "discrete":
            if n_stack != 1:
                raise ValueError(f"frame_stack={n_stack}: a Discrete observation holds one frame, use frame_stack=1")
            assert isinstance(observation_space, spaces.Discrete)
            self.n_states = int(observation_space.n)
            self.obs_shape: tuple[int, ...] = (1,)
            self.frame_shape: tuple[int, ...] = (1,)
            self.is_image = False
            self.float_frame_size = self.n_states
            return
        assert isinstance(observation_space, spaces.Box)  # frame_kind admits Box and Discrete only
        shape = tuple(observation_space.shape)
        self.obs_shape = shape
        self.is_image = len(shape) == 3
        if len(shape) not in (1, 3):
            raise ValueError(f"Observations of shape {shape} are not supported: use a flat vector or a (C, H, W) image")
        stacked = shape[0] if self.is_image else shape[-1]
        if n_stack < 1 or stacked % n_stack != 0:
            raise ValueError(
                f"frame_stack={n_stack} does not divide the observation's "
                f"{'channel count' if self.is_image else 'length'} {stacked}: "
                "use the n_stack of VecFrameStack (or 1 for unstacked observations)"
            )
        self.frame_size = stacked // n_stack  # channels (images) or entries (vectors) per frame
        self.frame_shape = (self.frame_size, *shape[1:]) if self.is_image else (self.frame_size,)
        self.float_frame_size = self.frame_size
        self.dtype: np.dtype = np.dtype(observation_space.dtype)
        if self.kind == "vector":
            self._low = th.as_tensor(np.asarray(observation_space.low, dtype=np.float32))[-self.frame_size :]
            self._high = th.as_tensor(np.asarray(observation_space.high, dtype=np.float32))[-self.frame_size :]

    @property
    def n_context(self) -> int:
        """Frames the validator is conditioned on: the last three of a 4-stack (eq. 6), at least one."""
        return max(self.n_stack - 1, 1)

    # --- storage -> float -------------------------------------------------------------------------
    def to_float(self, obs: th.Tensor) -> th.Tensor:
        """Observations or frames in storage form to the float input of the networks."""
        if self.kind == "pixels":
            return obs.float() / 255.0
        if self.kind == "discrete":
            return F.one_hot(obs.long().reshape(-1), self.n_states).float()
        return obs.float()

    # --- raw network output -> float / storage --------------------------------------------------------
    def soft(self, raw: th.Tensor) -> th.Tensor:
        """The differentiable float frame fed back into the model during multi-step training."""
        if self.kind == "binary":
            return th.sigmoid(raw)
        if self.kind == "discrete":
            return th.softmax(raw, dim=-1)
        return raw

    def decode(self, raw: th.Tensor) -> th.Tensor:
        """A predicted frame in storage form: what the replay buffer receives and the validator judges."""
        if self.kind == "pixels":
            return (raw * 255.0).round_().clamp_(0, 255).to(th.uint8)  # uint8 storage would truncate otherwise
        if self.kind == "binary":
            return (raw > 0).to(_torch_dtype(self.dtype))
        if self.kind == "discrete":
            return raw.argmax(dim=-1, keepdim=True)
        return th.maximum(th.minimum(raw, self._high.to(raw.device)), self._low.to(raw.device))

    # --- frame stacks -------------------------------------------------------------------------------------
    def newest(self, obs: th.Tensor | np.ndarray) -> th.Tensor | np.ndarray:
        """The newest frame of a batch of observations."""
        if self.kind == "discrete" or self.n_stack == 1:
            return obs
        return obs[:, -self.frame_size :] if self.is_image else obs[..., -self.frame_size :]

    def context(self, obs: th.Tensor) -> th.Tensor:
        """The frames the validator conditions on (the newest ``n_context`` of the stack)."""
        if self.kind == "discrete" or self.n_stack == 1:
            return obs
        width = self.n_context * self.frame_size
        return obs[:, -width:] if self.is_image else obs[..., -width:]

    def shift(self, obs: th.Tensor, frame: th.Tensor) -> th.Tensor:
        """The next stack: drop the oldest frame, append ``frame`` as the newest (works in storage or float form)."""
        if self.n_stack == 1:
            return frame
        dim = 1 if self.is_image else -1
        rest = obs[:, self.frame_size :] if self.is_image else obs[..., self.frame_size :]
        return th.cat([rest, frame], dim=dim)

    def frames_match(self, predicted: th.Tensor, true: th.Tensor) -> th.Tensor:
        """
        Per sample: is a predicted frame (storage form) the true one? Exactly, for binary and discrete frames; for
        pixels, every pixel within the frame loss's tolerance (squared error <= C on the 0..255 scale, the errors the
        clipped loss of eq. 4 ignores); for vectors, every entry within ``VECTOR_ATOL + VECTOR_RTOL * |true|``.
        """
        if self.kind == "pixels":
            squared = (predicted.float() - true.float()) ** 2
            return (squared <= self.frame_loss_clip * 255.0**2).flatten(1).all(1)
        if self.kind == "vector":
            true = true.to(predicted.dtype)
            return ((predicted - true).abs() <= VECTOR_ATOL + VECTOR_RTOL * true.abs()).flatten(1).all(1)
        return (predicted == true.to(predicted.dtype)).flatten(1).all(1)

    # --- loss ---------------------------------------------------------------------------------------------
    def frame_loss(self, raw: th.Tensor, target: th.Tensor) -> th.Tensor:
        """
        Per-sample frame loss ``||f_hat - f||^2`` of eq. (4), summed over the frame.

        :param raw: the model's raw frame output
        :param target: the true next frame in storage form
        :return: one loss per sample
        """
        if self.kind == "pixels":
            squared = (raw - target.float() / 255.0) ** 2
            # max(loss, C): errors below C give no gradient, so the model concentrates on the
            # small, important areas (the ball in Pong) instead of polishing the background
            return th.clamp(squared, min=self.frame_loss_clip).flatten(1).sum(1)
        if self.kind == "binary":
            return F.binary_cross_entropy_with_logits(raw, target.float(), reduction="none").flatten(1).sum(1)
        if self.kind == "discrete":
            return F.cross_entropy(raw, target.long().reshape(-1), reduction="none")
        return ((raw - target.float()) ** 2).flatten(1).sum(1)


def _torch_dtype(np_dtype: np.dtype) -> th.dtype:
    return th.from_numpy(np.zeros(1, dtype=np_dtype)).dtype
