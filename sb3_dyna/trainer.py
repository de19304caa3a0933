"""Training steps of the environment model (eq. 4, with its curriculum) and of the validator (eq. 6)."""

import numpy as np
import torch as th

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.env_model import EnvironmentModel, multi_step_loss
from sb3_dyna.validator import Validator, validator_loss


class DynamicsTrainer:
    """
    Trains G and D on windows of the recent real-state buffer. Holds no counters of its own:
    the algorithm passes the curriculum horizon and learning rate, so everything it needs survives save/load.

    :param env_model: G
    :param validator: D, or None when planning runs without a validator
    :param model_optimizer: G's optimizer
    :param validator_optimizer: D's optimizer (None without a validator)
    :param recent_buffer: where the real windows come from
    :param device: the device of the networks
    :param max_grad_norm: gradient-norm clip of both networks
    """

    def __init__(
        self,
        env_model: EnvironmentModel,
        validator: Validator | None,
        model_optimizer: th.optim.Optimizer,
        validator_optimizer: th.optim.Optimizer | None,
        recent_buffer: RecentRealBuffer,
        device: th.device,
        max_grad_norm: float = 10.0,
    ) -> None:
        self.env_model = env_model
        self.validator = validator
        self.model_optimizer = model_optimizer
        self.validator_optimizer = validator_optimizer
        self.recent_buffer = recent_buffer
        self.device = device
        self.max_grad_norm = max_grad_norm

    def _tensors(self, windows):
        return windows._replace(**{name: th.as_tensor(value, device=self.device) for name, value in windows._asdict().items()})

    def train_model(
        self, gradient_steps: int, batch_size: int, horizon: int, learning_rate: float, rng: np.random.Generator
    ) -> dict[str, float] | None:
        """
        ``gradient_steps`` updates of the K-step loss (eq. 4) with ``K = horizon``.

        :return: mean losses, or None when the buffer holds no window of that length yet
        """
        for group in self.model_optimizer.param_groups:
            group["lr"] = learning_rate  # the curriculum's rate: 1e-4 for 1-step, 1e-5 after (paper)
        self.env_model.train()
        totals, frames, rewards, terminations = [], [], [], []
        for _ in range(gradient_steps):
            windows = self.recent_buffer.sample(batch_size, horizon, rng)
            if windows is None:
                return None
            w = self._tensors(windows)
            loss, frame_loss, reward_loss, termination_loss = multi_step_loss(
                self.env_model, w.obs, w.reward_history, w.actions, w.rewards, w.next_frames, w.terminations
            )
            if not th.isfinite(loss):
                return dict.fromkeys(("loss", "frame_loss", "reward_loss", "termination_loss"), float("nan"))
            self.model_optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.env_model.parameters(), self.max_grad_norm)
            self.model_optimizer.step()
            totals.append(loss.item())
            frames.append(frame_loss.item())
            rewards.append(reward_loss.item())
            terminations.append(termination_loss.item())
        return {"loss": float(np.mean(totals)), "frame_loss": float(np.mean(frames)), "reward_loss": float(np.mean(rewards)),
                "termination_loss": float(np.mean(terminations))}  # fmt: skip

    def train_validator(
        self,
        gradient_steps: int,
        batch_size: int,
        threshold: float,
        rng: np.random.Generator,
        fake_term: str = "per_fake",
        subset: str = "all",
    ) -> dict[str, float] | None:
        """
        ``gradient_steps`` updates of eq. (6): real 5-frame windows against G's predictions for the same windows.

        :param threshold: T, for the accuracy metrics (a real frame counts as recognised when D > T)
        :param fake_term: how the fake side of the loss is averaged (``validator_loss``)
        :param subset: the recent rows D trains on: ``"all"``, or ``"train"`` to keep the held-out ones unseen
        :return: the mean loss and accuracies, or None when the buffer is empty
        """
        if self.validator is None or self.validator_optimizer is None:
            return None
        spec = self.env_model.spec
        self.validator.train()
        losses, real_acc, fake_acc = [], [], []
        for _ in range(gradient_steps):
            windows = self.recent_buffer.sample(batch_size, 1, rng, subset)
            if windows is None:
                return None
            w = self._tensors(windows)
            with th.no_grad():
                fake = spec.decode(self.env_model(spec.to_float(w.obs), w.reward_history, w.actions[:, 0]).frame)  # D judges frames in the form planning stores them
            loss, real_logits, fake_logits = validator_loss(self.validator, spec.context(w.obs), w.next_frames[:, 0], fake, w.actions[:, 0], fake_term)
            if not th.isfinite(loss):
                return {"loss": float("nan"), "real_acc": float("nan"), "fake_acc": float("nan")}
            self.validator_optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.validator.parameters(), self.max_grad_norm)
            self.validator_optimizer.step()
            losses.append(loss.item())
            real_acc.append((th.sigmoid(real_logits) > threshold).float().mean().item())
            if len(fake_logits):
                fake_acc.append((th.sigmoid(fake_logits) <= threshold).float().mean().item())
        return {
            "loss": float(np.mean(losses)),
            "real_acc": float(np.mean(real_acc)),
            "fake_acc": float(np.mean(fake_acc)) if fake_acc else float("nan"),
        }

    @th.no_grad()
    def calibrate_threshold(self, quantile: float, n_frames: int, rng: np.random.Generator) -> tuple[float, float] | None:
        """
        The acceptance threshold at which ``1 - quantile`` of real frames pass: the ``quantile``-quantile of D's
        scores of held-out real frames (rows it never trains on), from one half of ``n_frames`` of them; the
        other half measures the share of unseen real frames that then pass.

        :return: the threshold and the held-out acceptance, or None before there are held-out frames
        """
        windows = self.recent_buffer.sample(n_frames, 1, rng, "held_out")
        if windows is None or self.validator is None:
            return None
        w = self._tensors(windows)
        self.validator.eval()
        scores = self.validator.probability(self.env_model.spec.context(w.obs), w.next_frames[:, 0], w.actions[:, 0])
        calibration, check = scores[: n_frames // 2], scores[n_frames // 2 :]
        # a frame passes when D scores it at least as high as the quantile (planning accepts score > threshold, so the
        # threshold is the next float below it: ties, common among MinAtar's repeated frames, pass), inside (0, 1) as T
        level = th.quantile(calibration, quantile)
        threshold = float(th.nextafter(level, th.zeros_like(level)).clamp(1e-6, 1 - 1e-6))
        return threshold, float((check > threshold).float().mean())
