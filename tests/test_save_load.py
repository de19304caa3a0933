import os

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.envs import IdentityEnv

from sb3_dyna import DynaDQN
from tests.conftest import FAST_DYNA


def trained(seed=0, steps=300, **kwargs):
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=seed, **{**FAST_DYNA, **kwargs})
    return model.learn(steps)


def assert_same_modules(a, b):
    for name in ("policy", "env_model", "validator"):
        for (key, x), y in zip(getattr(a, name).state_dict().items(), getattr(b, name).state_dict().values(), strict=True):
            th.testing.assert_close(x, y, msg=f"{name}.{key}")


def test_save_load_round_trip(tmp_path):
    model = trained()
    model.save(tmp_path / "dyna")
    loaded = DynaDQN.load(tmp_path / "dyna", env=model.get_env())
    assert_same_modules(model, loaded)
    for name in ("env_model_optimizer", "validator_optimizer"):
        saved, restored = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert saved["param_groups"][0]["lr"] == restored["param_groups"][0]["lr"]
        th.testing.assert_close(saved["state"][0]["exp_avg"], restored["state"][0]["exp_avg"])
    for attr in ("_n_model_updates", "_n_imagined", "exploration_rate", "_episode_num", "planning_horizon", "sa_beta"):
        assert getattr(loaded, attr) == getattr(model, attr), attr
    obs = model.get_env().reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    # the same imagined frames from the same start states
    with th.no_grad():
        start = th.as_tensor(np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32))
        actions = th.arange(16) % 2
        for m in (model, loaded):
            m.env_model.eval()
        a = model.env_model(start, th.zeros(16, 0), actions)[:2]
        b = loaded.env_model(start, th.zeros(16, 0), actions)[:2]
    th.testing.assert_close(a, b)


def test_load_without_env_and_continue(tmp_path):
    model = trained()
    model.save(tmp_path / "dyna.zip")
    loaded = DynaDQN.load(tmp_path / "dyna.zip")
    assert loaded.get_env() is None
    loaded.set_env(model.get_env())
    before = loaded.num_timesteps
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == before + 200
    assert loaded._n_model_updates > model._n_model_updates  # curriculum position carried on


def test_continuation_matches_uninterrupted_run(tmp_path):
    """learn(300) + save/load + learn(300, reset_num_timesteps=False) keeps counters and curriculum."""
    model = trained(steps=300)
    model.save(tmp_path / "a")
    model.save_recent_buffer(tmp_path / "recent.pkl")
    model.save_replay_buffer(tmp_path / "replay.pkl")
    loaded = DynaDQN.load(tmp_path / "a", env=model.get_env())
    loaded.load_recent_buffer(tmp_path / "recent.pkl")
    loaded.load_replay_buffer(tmp_path / "replay.pkl")
    for x, y in zip(loaded.replay_buffer.stored_imagined(), model.replay_buffer.stored_imagined(), strict=True):
        assert len(x)
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(loaded.recent_buffer.obs, model.recent_buffer.obs)
    assert loaded._next_plan == model._next_plan and loaded._next_model_update == model._next_model_update
    cut_episode, first_row = model.recent_buffer._episode.copy(), model.recent_buffer.pos
    loaded.learn(300, reset_num_timesteps=False)
    assert loaded.num_timesteps == 600 and loaded._n_imagined > model._n_imagined
    # learn() after load reset the environment: the first row recorded after it starts a new episode, so no model
    # training window runs from the episode cut at the save into the one after the reset
    assert (loaded.recent_buffer.episode_ids[first_row] != cut_episode).all()
    assert loaded.recent_buffer.steps[first_row, 0] == model.recent_buffer._step


def test_save_is_atomic(tmp_path, monkeypatch):
    model = trained(steps=150)
    path = tmp_path / "model.zip"
    model.save(path)
    good = path.read_bytes()

    def crash(*args, **kwargs):
        raise OSError("No space left on device")

    monkeypatch.setattr("stable_baselines3.common.base_class.save_to_zip_file", crash)
    with pytest.raises(OSError):
        model.save(path)
    assert path.read_bytes() == good  # the previous checkpoint is intact
    assert os.listdir(tmp_path) == ["model.zip"]  # no temporary file left behind
    DynaDQN.load(path)


def test_save_creates_missing_folders(tmp_path):
    model = trained(steps=150)
    model.save(tmp_path / "runs" / "seed0" / "model")
    assert os.listdir(tmp_path / "runs" / "seed0") == ["model.zip"]
    DynaDQN.load(tmp_path / "runs" / "seed0" / "model")


def test_load_with_other_spaces_fails_clearly(tmp_path):
    model = trained(steps=150)
    model.save(tmp_path / "m")
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        DynaDQN.load(tmp_path / "m", env=IdentityEnv(5))


def test_recent_buffer_shape_check(tmp_path):
    model = trained(steps=150)
    other = DynaDQN("MlpPolicy", IdentityEnv(5), **FAST_DYNA)
    other.save_recent_buffer(tmp_path / "other.pkl")
    with pytest.raises(ValueError, match="recent buffer"):
        model.load_recent_buffer(tmp_path / "other.pkl")


def test_a_zip_whose_model_optimizer_had_one_group_loads_with_its_moments_where_the_parameters_are_now(tmp_path):
    """The sampling model's outcome heads got a parameter group of their own after its first zips were saved with
    one: such a zip loads, each parameter's Adam moments move with it, and the heads keep their own rate."""
    from sb3_dyna.sampled_model import SampledWorldModel

    kwargs = dict(model_class=SampledWorldModel, model_kwargs={"history": 2, "hidden": 8}, **FAST_DYNA)
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **kwargs).learn(300)
    assert model.n_model_updates > 0 and len(model.env_model_optimizer.param_groups) == 2
    # what the first release saved: one Adam over parameters() in their order, its moments those of this run
    parameters = list(model.env_model.parameters())
    single = th.optim.Adam(parameters, lr=1e-3)
    now = model.env_model_optimizer.state_dict()
    order = [p for group in model.env_model_optimizer.param_groups for p in group["params"]]
    moments = {id(p): now["state"][i] for i, p in enumerate(order)}
    single.load_state_dict(
        {"state": {k: moments[id(p)] for k, p in enumerate(parameters)}, "param_groups": [{**single.state_dict()["param_groups"][0]}]}
    )
    model.env_model_optimizer = single
    model.save(tmp_path / "one_group.zip")
    loaded = DynaDQN.load(tmp_path / "one_group.zip", env=gym.make("CartPole-v1"))
    groups = loaded.env_model_optimizer.param_groups
    assert len(groups) == 2 and groups[1]["lr"] == loaded.settings.model_training.outcome_learning_rate
    state = loaded.env_model_optimizer.state
    for saved, restored in zip(parameters, loaded.env_model.parameters(), strict=True):
        th.testing.assert_close(state[restored]["exp_avg"], moments[id(saved)]["exp_avg"])
