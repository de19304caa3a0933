"""Training steps of the environment model (eq. 4, with its curriculum) and of the validator (eq. 6)."""

import math
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np
import torch as th

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.interfaces import FrameValidator, WorldModel
from sb3_dyna.schedules import curriculum_stage
from sb3_dyna.settings import ModelTrainingSettings, ValidatorTrainingSettings, values_per_stage
from sb3_dyna.simulators import roll_along
from sb3_dyna.validator import validator_loss

CALIBRATION_FRAMES = 512  # held-out real frames scored per calibration (half set the threshold, half check it)


def fused_adam(params: Any, lr: float, device: th.device, betas: tuple[float, float] = (0.9, 0.999)) -> th.optim.Adam:
    """
    Adam for G or D with the fused kernel where torch has one (one pass over the parameters instead of a loop of
    small ops: on 2 CPU cores the MinAtar model's step took 3.4 ms instead of 21.9 ms). The Q-network keeps SB3's
    own optimizer, so the DQN of the switch stays SB3's DQN.

    :param params: parameters or parameter groups, as ``th.optim.Adam`` takes them
    """
    fused = True if device.type in ("cpu", "cuda") else None
    return th.optim.Adam(params, lr=lr, betas=betas, fused=fused)


def reinitialise(modules: list[th.nn.Module]) -> None:
    """Fresh weights for every layer of ``modules`` (each layer's own ``reset_parameters``, torch's generator)."""
    for layer in (layer for module in modules for layer in module.modules()):
        reset = getattr(layer, "reset_parameters", None)
        if callable(reset):
            reset()


class RoundResult(NamedTuple):
    """What one training round of G and D did."""

    metrics: dict[str, float]  # for the logger's dyna/ group: model_loss, frame_loss, ..., validator_loss, ...
    diverged: bool  # no step of the round was finite, or the networks themselves hold NaN or inf
    threshold: float | None  # the calibrated acceptance threshold, when the round calibrated it


class DynamicsTrainer:
    """
    Trains G and D on windows of the recent real-state buffer. Holds no counters of its own:
    the algorithm passes the curriculum horizon and learning rate, so everything it needs survives save/load.

    A gradient step whose loss or gradient is not finite is skipped (the networks and Adam states stay as they
    were), so one bad batch costs one step and nothing needs copying for a rollback. Losses are summed on the
    device and read once per round.

    The validator's fakes are G's one-step predictions. The model round makes them anyway (the first step of each
    K-step loss starts from real stacks), so with ``keep_predictions`` it lends its batches to the validator round
    that follows: D's first steps then cost no G forward and no sampling (on MinAtar that forward was 40% of D's
    round).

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
        env_model: WorldModel,
        validator: FrameValidator | None,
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
        self._lent: list[tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]] = []  # (context, real, fake, action) batches

    def training_round(
        self,
        training: ModelTrainingSettings,
        validator: ValidatorTrainingSettings,
        n_updates: int,
        threshold: float,
        calibrated: bool,
        rng: np.random.Generator,
    ) -> RoundResult | None:
        """
        One round: ``training.gradient_steps`` updates of G at the curriculum stage ``n_updates`` reaches (and, in
        the round that reaches each multiple of ``training.outcome_reset_interval``, G's outcome heads re-initialised
        and retrained: ``reset_outcome_heads``), then D's updates on G's predictions of the same batches, then
        (``calibrated``) D's threshold from held-out real frames.

        :param n_updates: G's updates so far in its curriculum (since it was created)
        :param threshold: T, for D's accuracy metrics
        :param calibrated: the held-out rows stay unseen by D (and by G, which lends D its batches), and calibrate T
        :return: the round's metrics, or None when no window of the stage's length is stored yet
        """
        stage = curriculum_stage(n_updates, training.curriculum_switch)
        stages = len(training.curriculum)
        horizon = training.curriculum[stage]
        subset = "train" if calibrated else "all"
        batch_size = int(values_per_stage(training.batch_size, stages)[stage])
        model_stats = self.train_model(
            training.gradient_steps,
            batch_size,
            horizon,
            float(values_per_stage(training.learning_rate, stages)[stage]),
            rng,
            subset=subset,
            keep_predictions=self.validator is not None and validator.horizon == 1 and validator.batch_size == batch_size,
            outcome_batch_size=training.outcome_batch_size,
        )
        if model_stats is None:
            return None
        reset_stats = None
        interval = training.outcome_reset_interval
        if interval is not None and (n_updates + training.gradient_steps) // interval > n_updates // interval:
            first_batch = int(values_per_stage(training.batch_size, stages)[0])
            reset_stats = self.reset_outcome_heads(training.outcome_reset_updates, first_batch, training.outcome_learning_rate, rng, subset)
        validator_stats = self.train_validator(
            validator.gradient_steps, validator.batch_size, threshold, rng, validator.fake_term, subset=subset, horizon=validator.horizon
        )
        losses = [model_stats["loss"]] + ([validator_stats["loss"]] if validator_stats else [])
        if not all(math.isfinite(loss) for loss in losses) or not self.networks_finite():
            return RoundResult({}, True, None)
        metrics = {
            "model_loss": model_stats["loss"],
            "frame_loss": model_stats["frame_loss"],
            "reward_loss": model_stats["reward_loss"],
            "termination_loss": model_stats["termination_loss"],
            "curriculum_k": horizon,
            "skipped_steps": model_stats["skipped_steps"] + (validator_stats["skipped_steps"] if validator_stats else 0),
        }
        if reset_stats is not None:
            metrics["outcome_reset_loss"] = reset_stats["loss"]
            metrics["skipped_steps"] += reset_stats["skipped_steps"]
        new_threshold = None
        if validator_stats and calibrated:
            calibration = self.calibrate_threshold(validator.real_quantile, CALIBRATION_FRAMES, rng)
            if calibration is not None:
                new_threshold, metrics["validator_heldout_real_acc"] = calibration
        if validator_stats:
            metrics.update(
                validator_loss=validator_stats["loss"],
                validator_real_acc=validator_stats["real_acc"],
                validator_fake_acc=validator_stats["fake_acc"],
            )
        return RoundResult(metrics, False, new_threshold)

    def networks_finite(self) -> bool:
        """Every parameter of G and D is finite (one host sync)."""
        networks = [network for network in (self.env_model, self.validator) if network is not None]
        return bool(th.stack([th.isfinite(p).all() for network in networks for p in network.parameters()]).all())

    def _tensors(self, windows):
        return windows.to(self.device)

    def _start(self, windows):
        """Rollout states at real windows; a model with memory (``context_frames``) also gets the windows."""
        if self.context_frames is None:
            return self.env_model.start(windows.obs, windows.reward_history)
        return self.env_model.start(windows.obs, windows.reward_history, windows)

    @property
    def context_frames(self) -> int | None:
        """The frames before a window's start the model reads (``WorldModel.context_frames``)."""
        return getattr(self.env_model, "context_frames", None)

    def train_model(
        self,
        gradient_steps: int,
        batch_size: int,
        horizon: int,
        learning_rate: float,
        rng: np.random.Generator,
        subset: str = "all",
        keep_predictions: bool = False,
        outcome_batch_size: int | None = None,
    ) -> dict[str, float] | None:
        """
        ``gradient_steps`` updates of the K-step loss (eq. 4) with ``K = horizon``.

        :param subset: the recent rows G trains on (``RecentRealBuffer.valid_starts``)
        :param keep_predictions: keep each batch's one-step predictions for the next ``train_validator``
        :param outcome_batch_size: one-step windows of their own on which G's outcome heads also learn in each update
            (``WorldModel.outcome_loss``; None: none)
        :return: mean losses, or None when the buffer holds no window of that length yet
        """
        # the curriculum's rate (1e-4 for 1-step, 1e-5 after: paper) moves the frame model's group
        # (EnvironmentModel.parameter_groups); a TransitionOutcome's keeps its own
        self.model_optimizer.param_groups[0]["lr"] = learning_rate
        self.env_model.train()
        self._lent = []
        sums, taken = th.zeros(4, device=self.device), 0
        for _ in range(gradient_steps):
            windows = self.recent_buffer.sample(batch_size, horizon, rng, subset, context_frames=self.context_frames)
            if windows is None:
                return None
            w = self._tensors(windows)
            parts = self.env_model.loss(w)
            loss = parts.loss
            if outcome_batch_size is not None:
                # the rare events' rows come one or two to G's batch; the heads are cheap, so they see more rows
                heads = self.recent_buffer.sample(outcome_batch_size, 1, rng, subset, context_frames=self.context_frames)
                assert heads is not None  # one-step windows exist wherever windows of the stage's length do
                loss = loss + self.env_model.outcome_loss(self._tensors(heads))
            if keep_predictions and parts.first_frame is not None:
                self._lent.append(self._one_step_pairs(w, parts.first_frame))
            if self._step(self.model_optimizer, loss, self.env_model.parameters()):
                sums += th.stack([parts.loss.detach(), parts.frame, parts.reward, parts.termination])
                taken += 1
        means = (sums / taken).tolist() if taken else [float("nan")] * 4
        return {
            **dict(zip(("loss", "frame_loss", "reward_loss", "termination_loss"), means, strict=True)),
            "skipped_steps": gradient_steps - taken,
        }

    def _step(self, optimizer: th.optim.Optimizer, loss: th.Tensor, parameters: Iterable[th.nn.Parameter]) -> bool:
        """One clipped gradient step; skipped (False) when the loss or the gradient is not finite."""
        optimizer.zero_grad()
        loss.backward()
        norm = th.nn.utils.clip_grad_norm_(parameters, self.max_grad_norm)
        if not th.isfinite(norm):  # a NaN or inf loss gives a non-finite norm too; the step's one host sync
            optimizer.zero_grad()
            return False
        optimizer.step()
        return True

    def reset_outcome_heads(
        self, updates: int, batch_size: int, learning_rate: float, rng: np.random.Generator, subset: str = "all"
    ) -> dict[str, float] | None:
        """
        Re-initialise G's outcome heads (``WorldModel.outcome_modules``) and train them alone for ``updates`` steps
        of ``WorldModel.outcome_loss`` on one-step windows of the recent buffer, with an Adam of their own; G's
        optimizer forgets their moments, so its next steps start them afresh. The rest of G is left as it was.

        A remedy for heads stuck on their first data (primacy bias, Nikishin et al. 2022). On Asterix online (seeds
        1-2, 2,000 updates a reset) it did not stop the heads taking an enemy's hit for a gold; heads need more
        updates than that to learn the rare classes (``benchmarks/results/studies/sampled_model.md``).

        :param updates: gradient steps of the re-initialised heads
        :param batch_size: windows per step
        :param learning_rate: their Adam's learning rate (``outcome_learning_rate``)
        :param rng: draws the windows
        :param subset: the recent rows they train on (``RecentRealBuffer.valid_starts``)
        :return: the burst's mean ``loss`` and its ``skipped_steps``, or None when the buffer holds no window yet
            (nothing is reset)
        """
        modules = self.env_model.outcome_modules()
        if not modules:
            raise ValueError(f"{type(self.env_model).__name__} has no outcome heads apart (WorldModel.outcome_modules) to reset")
        windows = self.recent_buffer.sample(batch_size, 1, rng, subset, context_frames=self.context_frames)
        if windows is None:
            return None
        reinitialise(modules)  # torch's generator, which DynaDQN seeds
        parameters = [p for module in modules for p in module.parameters()]
        for p in parameters:
            self.model_optimizer.state.pop(p, None)
        optimizer = fused_adam(parameters, learning_rate, self.device)
        self.env_model.train()
        total, taken = th.zeros((), device=self.device), 0
        for step in range(updates):
            if step:  # the first batch is the one that showed the buffer holds windows
                windows = self.recent_buffer.sample(batch_size, 1, rng, subset, context_frames=self.context_frames)
            assert windows is not None  # the buffer only grows
            loss = self.env_model.outcome_loss(self._tensors(windows))
            if self._step(optimizer, loss, parameters):
                total += loss.detach()
                taken += 1
        return {"loss": float(total) / taken if taken else float("nan"), "skipped_steps": updates - taken}

    def train_validator(
        self,
        gradient_steps: int,
        batch_size: int,
        threshold: float,
        rng: np.random.Generator,
        fake_term: str = "per_fake",
        subset: str = "all",
        horizon: int = 1,
    ) -> dict[str, float] | None:
        """
        ``gradient_steps`` updates of eq. (6): real 5-frame windows against G's predictions for the same windows,
        first on the batches the model round lent (``keep_predictions``), then on freshly sampled ones.

        :param threshold: T, for the accuracy metrics (a real frame counts as recognised when D > T)
        :param fake_term: how the fake side of the loss is averaged (``validator_loss``)
        :param subset: the recent rows D trains on: ``"all"``, or ``"train"`` to keep the held-out ones unseen
            (the model round that lends its batches must have sampled the same subset)
        :param horizon: 1: fakes are G's one-step predictions from real stacks (eq. 6); H > 1: ``rollout_pairs``
        :return: the mean loss and accuracies, or None when the buffer is empty
        """
        if self.validator is None or self.validator_optimizer is None:
            return None
        self.validator.train()
        sums, taken = th.zeros(4, device=self.device), 0  # loss, real frames recognised, fakes recognised, fakes
        lent, self._lent = self._lent[:gradient_steps], []
        for step in range(gradient_steps):
            fake_context, is_fake = None, None
            if step < len(lent):
                context, real, fake, action = lent[step]
            elif horizon > 1:
                windows = self.recent_buffer.sample(-(-batch_size // horizon), horizon, rng, subset, context_frames=self.context_frames)
                if windows is None:
                    return None
                context, real, fake_context, fake, action, is_fake = self.rollout_pairs(self._tensors(windows))
            else:
                windows = self.recent_buffer.sample(batch_size, 1, rng, subset, context_frames=self.context_frames)
                if windows is None:
                    return None
                w = self._tensors(windows)
                with th.no_grad():
                    fake = self.env_model.predict_frames(self._start(w), w.actions[:, 0])
                context, real, fake, action = self._one_step_pairs(w, fake)
            loss, real_logits, fake_logits, fake_mask = validator_loss(
                self.validator, context, real, fake, action, fake_term, fake_context, is_fake
            )
            if self._step(self.validator_optimizer, loss, self.validator.parameters()):
                real_hits = (th.sigmoid(real_logits) > threshold).float().mean()
                fake_hits = ((th.sigmoid(fake_logits) <= threshold).float() * fake_mask).sum()
                sums += th.stack([loss.detach(), real_hits, fake_hits, fake_mask.sum()])
                taken += 1
        loss_sum, real_sum, fake_hits, fakes = sums.tolist()
        return {
            "loss": loss_sum / taken if taken else float("nan"),
            "real_acc": real_sum / taken if taken else float("nan"),
            "fake_acc": fake_hits / fakes if fakes else float("nan"),
            "skipped_steps": gradient_steps - taken,
        }

    def _one_step_pairs(self, w, frames: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Eq. (6)'s inputs for one-step windows: the real context, real next frame, G's frame in the form planning
        stores it (what D judges), and the action."""
        return self.env_model.spec.context(w.obs), w.next_frames[:, 0], frames, w.actions[:, 0]

    @th.no_grad()
    def rollout_pairs(self, w):
        """
        The pairs planning asks D about, with the real pairs beside them: G rolled out along each real window's
        actions, as the planner rolls it (``WorldModel.step``, storage form). At every depth k: the real context and
        frame k, and the imagined context and G's frame k, which counts as fake when it or any earlier frame of its
        rollout is not the real one (``FrameSpec.frames_match``), the ground truth's definition of a wrong frame.

        :return: real contexts, real frames, imagined contexts, imagined frames, actions, fake marks (depths stacked)
        """
        spec = self.env_model.spec
        state = self._start(w)
        real_state, imagined_obs = w.obs, state.obs
        on_track = th.ones(len(w.obs), dtype=th.bool, device=self.device)
        pairs = []
        for k, step in enumerate(roll_along(self.env_model, state, w.actions)):
            on_track = on_track & spec.frames_match(step.frame, w.next_frames[:, k])
            pairs.append(
                (spec.context(real_state), w.next_frames[:, k], spec.context(imagined_obs), step.frame, w.actions[:, k], ~on_track)
            )
            real_state, imagined_obs = spec.shift(real_state, w.next_frames[:, k]), step.next_state.obs
        return tuple(th.cat(parts) for parts in zip(*pairs, strict=True))

    @th.no_grad()
    def calibrate_threshold(self, quantile: float, n_frames: int, rng: np.random.Generator) -> tuple[float, float] | None:
        """
        The acceptance threshold at which ``1 - quantile`` of real frames pass: the ``quantile``-quantile of D's
        scores of held-out real frames (rows it never trains on), from one half of up to ``n_frames`` distinct ones;
        the other, disjoint half measures the share of unseen real frames that then pass.

        :return: the threshold and the held-out acceptance, or None before there are held-out frames
        """
        windows = self.recent_buffer.sample(n_frames, 1, rng, "held_out", replace=False, context_frames=self.context_frames)
        if windows is None or self.validator is None or len(windows.obs) < 2:
            return None
        w = self._tensors(windows)
        self.validator.eval()
        scores = self.validator.probability(self.env_model.spec.context(w.obs), w.next_frames[:, 0], w.actions[:, 0])
        half = len(scores) // 2
        calibration, check = scores[:half], scores[half:]
        # a frame passes when D scores it at least as high as the quantile (planning accepts score > threshold, so the
        # threshold is the next float below it: ties, common among MinAtar's repeated frames, pass), inside (0, 1) as T
        level = th.quantile(calibration, quantile)
        threshold = float(th.nextafter(level, th.zeros_like(level)).clamp(1e-6, 1 - 1e-6))
        return threshold, float((check > threshold).float().mean())
