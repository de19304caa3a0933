import numpy as np
import torch as th
from gymnasium import spaces

from sb3_dyna.buffers import RecentRealBuffer
from sb3_dyna.frames import FrameSpec
from sb3_dyna.validator import Validator, validator_loss
from tests.helpers import MovingBlockEnv
from tests.test_env_model import collect


def roc_auc(real_scores, fake_scores):
    """P(score of a random real frame > score of a random fake one): 0.5 is chance."""
    real, fake = np.asarray(real_scores)[:, None], np.asarray(fake_scores)[None, :]
    return float((real > fake).mean() + 0.5 * (real == fake).mean())


def corrupt(frames, rng):
    """Plausible-looking fakes: the block rolled sideways by 2 to 6 pixels (wrong dynamics, right appearance)."""
    shifts = rng.choice([-6, -4, -2, 2, 4, 6], size=len(frames))
    return np.stack([np.roll(f, s, axis=-1) for f, s in zip(frames, shifts)])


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
        loss, _, _ = validator_loss(validator, context, th.as_tensor(real[idx]), th.as_tensor(corrupt(real[idx], rng)), th.as_tensor(actions[idx]))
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
    _, real_logits, fake_logits = validator_loss(validator, frames, frames, fakes, th.zeros(6, dtype=th.long))
    assert len(real_logits) == 6 and len(fake_logits) == 3
