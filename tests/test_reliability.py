"""The promises of a long run: same seed same run, divergence contained, bounded memory, SB3 internals checked."""

import csv

import numpy as np
import psutil
import pytest
import torch as th
from stable_baselines3.common.logger import configure

import sb3_dyna.compat
from sb3_dyna import DynaDQN
from tests.conftest import FAST_DYNA


def seeded_run(tmp_path, name, steps=500):
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=7, **FAST_DYNA)
    model.set_logger(configure(str(tmp_path / name), ["csv"]))
    model.learn(steps, log_interval=1)
    with open(tmp_path / name / "progress.csv") as file:
        rows = [{k: v for k, v in row.items() if not k.startswith("time/")} for row in csv.DictReader(file)]
    return model, rows


def test_same_seed_same_run(tmp_path):
    a, log_a = seeded_run(tmp_path, "a")
    b, log_b = seeded_run(tmp_path, "b")
    assert a._n_imagined > 0
    for name in ("policy", "env_model", "validator"):
        for x, y in zip(getattr(a, name).state_dict().values(), getattr(b, name).state_dict().values(), strict=True):
            assert th.equal(x, y), name
    for x, y in zip(a.replay_buffer.stored_imagined(), b.replay_buffer.stored_imagined(), strict=True):
        assert len(x) and np.array_equal(x, y)
    assert log_a == log_b and len(log_a) > 3


def test_divergence_is_contained(tmp_path):
    # the paper's reward head (a regression, whose output can go NaN; the class read from the frames cannot)
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, model_kwargs={"outcome_head": "bottleneck"}, **FAST_DYNA)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(300)
    good = {k: v.clone() for k, v in model.env_model.state_dict().items()}
    with th.no_grad():
        model.env_model.reward_head.bias.fill_(float("nan"))  # the model diverged
    updates = model._n_model_updates
    model.train_dynamics()
    assert not model._dynamics_healthy
    assert model._n_model_updates == updates  # the diverged round does not count
    # re-created: finite, fresh weights (not the diverged ones, not the last good ones), fresh Adam state
    assert all(th.isfinite(value).all() for value in model.env_model.state_dict().values())
    assert not th.equal(model.env_model.encoder_fc[0].weight, good["encoder_fc.0.weight"])
    assert not model.env_model_optimizer.state
    assert model._curriculum_start == updates  # the new model starts the curriculum from its 1-step stage
    model.logger.dump(model.num_timesteps)
    with open(tmp_path / "progress.csv") as file:
        assert any(row.get("dyna/dynamics_diverged") == "1" for row in csv.DictReader(file))
    # while unhealthy, no planning; and NaN rewards from a broken model never reach the replay buffer
    imagined_before = model._n_imagined
    model._next_plan = 0
    model._on_step()
    assert model._n_imagined == imagined_before
    with th.no_grad():
        model.env_model.reward_head.bias.fill_(float("nan"))
    model.plan()
    assert np.isfinite(model.replay_buffer.rewards).all()
    # the next finite round resumes planning
    model.env_model.load_state_dict(good)
    model.train_dynamics()
    assert model._dynamics_healthy


@pytest.mark.slow
def test_memory_stays_bounded():
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **{**FAST_DYNA, "planning_freq": 20})
    process = psutil.Process()
    model.learn(1000)
    start = process.memory_info().rss
    model.learn(3000, reset_num_timesteps=False)
    growth_mb = (process.memory_info().rss - start) / 2**20
    assert model._n_imagined > 1000
    assert growth_mb < 30, f"resident memory grew {growth_mb:.1f} MB over 3000 steps"


def test_missing_sb3_internal_is_reported(monkeypatch):
    monkeypatch.setattr(sb3_dyna.compat, "_checked", False)
    monkeypatch.setattr(sb3_dyna.compat, "_REQUIRED", (*sb3_dyna.compat._REQUIRED, (DynaDQN.__mro__[1], "_a_removed_method")))
    with pytest.raises(ImportError, match="_a_removed_method"):
        DynaDQN("MlpPolicy", "CartPole-v1")


def test_a_non_finite_step_is_skipped_without_touching_the_networks(monkeypatch):
    """One bad batch costs one gradient step: the round goes on from unchanged weights, nothing is re-created."""
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **FAST_DYNA)
    model.learn(300)
    real_loss, calls = model.env_model.loss, []

    def first_loss_nan(*args, **kwargs):
        parts = real_loss(*args, **kwargs)
        calls.append(1)
        return parts._replace(loss=parts.loss * float("nan")) if len(calls) == 1 else parts

    monkeypatch.setattr(model.env_model, "loss", first_loss_nan)
    before = {k: v.clone() for k, v in model.env_model.state_dict().items()}
    stats = model.trainer.train_model(1, 32, 1, 1e-4, np.random.default_rng(0))
    assert stats["skipped_steps"] == 1 and all(th.equal(v, before[k]) for k, v in model.env_model.state_dict().items())
    updates = model._n_model_updates
    model.train_dynamics()  # the next steps are finite: a healthy round, the weights moved on from where they were
    assert model._dynamics_healthy and model._n_model_updates == updates + model.settings.model_training.gradient_steps
    assert all(th.isfinite(v).all() for v in model.env_model.state_dict().values())
