import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec
from sb3_dyna.validator import Validator, validator_loss
from tests.conftest import FAST_DYNA
from tests.helpers import MovingBlockEnv
from tests.test_env_model import collect


def roc_auc(real_scores, fake_scores):
    """P(score of a random real frame > score of a random fake one): 0.5 is chance."""
    real, fake = np.asarray(real_scores)[:, None], np.asarray(fake_scores)[None, :]
    return float((real > fake).mean() + 0.5 * (real == fake).mean())


def corrupt(frames, rng):
    """Plausible-looking fakes: the block rolled sideways by 2 to 6 pixels (wrong dynamics, right appearance)."""
    shifts = rng.choice([-6, -4, -2, 2, 4, 6], size=len(frames))
    return np.stack([np.roll(f, s, axis=-1) for f, s in zip(frames, shifts, strict=True)])


def test_validator_separates_real_from_wrong_next_frames():
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    spec = FrameSpec(spaces.Box(0, 255, (2, 24, 24), np.uint8), n_stack=2)
    env = MovingBlockEnv(size=24)

    def stacked_buffer(steps):
        single = RecentRealBuffer(steps, FrameSpec(spaces.Box(0, 255, (1, 24, 24), np.uint8), 1), 1)
        collect(env, single, steps, rng)
        previous = np.roll(single.obs[:, 0], 1, axis=0)  # frame before (first row: wraps, rarely sampled)
        obs = np.concatenate([previous, single.obs[:, 0]], axis=1)
        return obs, single.next_frames[:, 0], single.actions[:, 0]

    obs, real, actions = stacked_buffer(2000)
    validator = Validator(spec, 3, "small")
    optimizer = th.optim.Adam(validator.parameters(), lr=1e-3)
    for _ in range(600):
        idx = rng.integers(0, len(obs), 64)
        context = spec.context(th.as_tensor(obs[idx]))
        loss, *_ = validator_loss(
            validator, context, th.as_tensor(real[idx]), th.as_tensor(corrupt(real[idx], rng)), th.as_tensor(actions[idx])
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    obs, real, actions = stacked_buffer(500)  # held out
    with th.no_grad():
        context, a = spec.context(th.as_tensor(obs)), th.as_tensor(actions)
        real_scores = validator.probability(context, th.as_tensor(real), a).numpy()
        fake_scores = validator.probability(context, th.as_tensor(corrupt(real, rng)), a).numpy()
    auc = roc_auc(real_scores, fake_scores)
    assert auc > 0.9, auc
    assert (real_scores > 0.8).mean() > 0.5 and (fake_scores <= 0.8).mean() > 0.8


def test_identical_prediction_is_not_a_fake():
    spec = FrameSpec(spaces.Box(0, 1, (2, 5, 5), np.uint8), 1)
    validator = Validator(spec, 2, "small")
    frames = th.randint(0, 2, (6, 2, 5, 5), dtype=th.uint8)
    fakes = frames.clone()
    fakes[:3] = 1 - fakes[:3]  # only the first three differ from the truth
    _, real_logits, fake_logits, is_fake = validator_loss(validator, frames, frames, fakes, th.zeros(6, dtype=th.long))
    assert len(real_logits) == len(fake_logits) == 6 and is_fake.tolist() == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_fake_term_averages_over_wrong_predictions_or_the_whole_batch():
    """eq. (6)'s fake side, -log(1 - D(fake)), summed over the wrong predictions, divided by their number or by m."""
    th.manual_seed(0)
    spec = FrameSpec(spaces.Box(0, 1, (2, 5, 5), np.uint8), 1)
    validator = Validator(spec, 2, "small")
    frames = th.randint(0, 2, (8, 2, 5, 5), dtype=th.uint8)
    fakes = frames.clone()
    fakes[:2] = 1 - fakes[:2]  # 2 wrong predictions of 8
    actions = th.zeros(8, dtype=th.long)
    with th.no_grad():
        real_part = -th.log(validator.probability(frames, frames, actions)).mean()
        fake_sum = -th.log(1 - validator.probability(frames, fakes, actions))[:2].sum()
        per_fake, *_ = validator_loss(validator, frames, frames, fakes, actions, "per_fake")
        mean, *_ = validator_loss(validator, frames, frames, fakes, actions, "mean")
    assert per_fake.item() == pytest.approx((real_part + fake_sum / 2).item(), rel=1e-5)
    assert mean.item() == pytest.approx((real_part + fake_sum / 8).item(), rel=1e-5)


def test_calibrated_threshold_passes_the_chosen_share_of_unseen_real_frames():
    """
    The calibrated rule on a validator trained as DynaDQN trains it (MinAtar Breakout, learned model, every 10th real
    step held out): the threshold lets 1 - q of the held-out real frames through, measured on frames the
    calibration did not use, where the fixed T = 0.8 would let through whatever D happens to score above 0.8.
    """
    from sb3_dyna import DynaDQN, make_minatar_env

    env = make_minatar_env("MinAtar/Breakout-v1", seed=0)
    model = DynaDQN(
        "MinAtarPolicy",
        env,
        seed=0,
        validator_real_quantile=0.1,
        **{
            **FAST_DYNA,
            "validator_acceptance": "calibrated",
            "recent_buffer_size": 3000,
            "model_gradient_steps": 20,
            "validator_gradient_steps": 20,
        },
    )
    trained_on = []
    sample = model.recent_buffer.sample

    def spy(batch_size, length, rng, subset="all", replace=True, **kwargs):
        trained_on.append(subset)
        return sample(batch_size, length, rng, subset, replace, **kwargs)

    model.recent_buffer.sample = spy
    model.learn(1000)
    assert model.planner.threshold == model._acceptance_threshold != 0.8  # planning uses the calibrated value
    assert "train" in trained_on and "held_out" in trained_on  # D trains without the held-out rows
    buffer = model.recent_buffer
    rows, envs = buffer.valid_starts(1, "held_out")
    assert len(rows) and (buffer.steps[rows, envs] % buffer.HELD_OUT_EVERY == buffer.HELD_OUT_EVERY - 1).all()
    train_rows, _ = buffer.valid_starts(1, "train")
    assert len(rows) + len(train_rows) == len(buffer.valid_starts(1)[0])
    # every held-out real frame (including those calibration never drew), scored by D: about 90% pass
    spec = model.frame_spec
    with th.no_grad():
        obs = th.as_tensor(buffer.obs[rows, envs])
        scores = model.validator.probability(
            spec.context(obs), th.as_tensor(buffer.next_frames[rows, envs]), th.as_tensor(buffer.actions[rows, envs])
        )
    passed = float((scores > model.planner.threshold).float().mean())
    print(f"held-out real frames passing: {passed:.3f} at threshold {model.planner.threshold:.4f}")
    assert 0.8 <= passed <= 0.97, passed


def test_the_validator_round_reuses_the_model_rounds_predictions():
    """
    With ``keep_predictions`` the model round lends its batches to the validator round: D's first steps draw no
    windows and make no G forward of their own; only the steps beyond the lent ones sample and predict afresh.
    """
    from sb3_dyna import DynaDQN, make_minatar_env

    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        seed=0,
        learning_starts=10**6,
        model_learning_starts=10**6,
        recent_buffer_size=1000,
    )
    model.learn(600)  # fills the recent buffer; nothing trains
    trainer, rng = model.trainer, np.random.default_rng(0)
    forwards, draws = [], []
    model.env_model.register_forward_hook(lambda *_: forwards.append(1))
    sample = model.recent_buffer.sample
    model.recent_buffer.sample = lambda *args, **kwargs: draws.append(1) or sample(*args, **kwargs)
    trainer.train_model(5, 32, 1, 1e-4, rng, keep_predictions=True)
    assert (len(forwards), len(draws)) == (5, 5)
    stats = trainer.train_validator(8, 32, 0.8, rng)
    assert (len(forwards), len(draws)) == (8, 8)  # 5 lent steps, 3 sampled
    assert stats["skipped_steps"] == 0 and np.isfinite(stats["loss"])
    trainer.train_validator(2, 32, 0.8, rng)  # a lent batch serves one validator round only
    assert (len(forwards), len(draws)) == (10, 10)


def test_rollout_pairs_are_the_pairs_planning_judges():
    """
    ``validator_horizon > 1``: D's fakes are G's frames along real windows, each in its imagined context. On MinAtar
    Breakout with a briefly trained G: a rollout still on track has the real context; after its first wrong frame
    the imagined context is not the real one, and it stays fake; and D trains on these pairs.
    """
    from sb3_dyna import DynaDQN, make_minatar_env

    model = DynaDQN(
        "MinAtarPolicy",
        make_minatar_env("MinAtar/Breakout-v1", seed=0),
        seed=0,
        validator_horizon=4,
        learning_starts=10**6,
        model_learning_starts=10**6,
        recent_buffer_size=2000,
    )
    model.learn(1500)
    trainer, rng = model.trainer, np.random.default_rng(0)
    trainer.train_model(150, 32, 1, 1e-3, rng)  # a model that is right often, not always
    windows = trainer._tensors(model.recent_buffer.sample(64, 4, rng))
    real_context, real_frame, context, frame, actions, fake = trainer.rollout_pairs(windows)
    depth = th.arange(4).repeat_interleave(64)
    fake_by_rollout = fake.reshape(4, 64)
    assert fake_by_rollout.any() and not fake_by_rollout.all()  # the test sees both kinds
    assert (fake_by_rollout[1:] >= fake_by_rollout[:-1]).all()  # once wrong, a rollout stays fake
    same_context = (context == real_context).flatten(1).all(1)
    assert same_context[depth == 0].all()  # every rollout starts from the real stack
    on_track_before = th.cat([th.ones(64, dtype=th.bool), ~fake_by_rollout[:-1].reshape(-1)])
    assert same_context[on_track_before].all()  # while no frame went wrong, the imagined stack is the real one
    frame_wrong = ~(frame == real_frame).flatten(1).all(1)
    after_a_wrong_frame = th.cat([th.zeros(64, dtype=th.bool), frame_wrong[:-64]])
    assert after_a_wrong_frame.any() and not same_context[after_a_wrong_frame].any()  # the wrong frame is in the context
    assert th.equal(fake, ~on_track_before | frame_wrong)
    assert th.equal(actions, windows.actions.T.reshape(-1))
    stats = trainer.train_validator(10, 32, 0.8, rng, horizon=4)
    assert stats["skipped_steps"] == 0 and np.isfinite(stats["loss"]) and np.isfinite(stats["fake_acc"])
