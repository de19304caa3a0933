"""The behavioural checks SB3 applies to its own DQN, run through the same test body for DQN and DynaDQN."""

import numpy as np
import pytest
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnv

from sb3_dyna import DynaDQN
from tests.conftest import FAST_DYNA

ALGOS = {"DQN": (DQN, {"learning_starts": 100, "buffer_size": 2000}), "DynaDQN": (DynaDQN, FAST_DYNA)}


@pytest.fixture(params=list(ALGOS))
def algo(request):
    return ALGOS[request.param]


@pytest.mark.parametrize("env_id", ["CartPole-v1", "image", "identity"])
def test_run(algo, env_id):
    cls, kwargs = algo
    env = {
        "CartPole-v1": "CartPole-v1",
        "image": FakeImageEnv(screen_height=40, screen_width=40, n_channels=2),
        "identity": IdentityEnv(10),
    }[env_id]
    model = cls("CnnPolicy" if env_id == "image" else "MlpPolicy", env, seed=0, **kwargs)
    model.learn(300)
    assert model.num_timesteps == 300


def test_save_load_with_and_without_env(algo, tmp_path):
    cls, kwargs = algo
    model = cls("MlpPolicy", "CartPole-v1", seed=0, **kwargs).learn(250)
    obs = model.get_env().reset()
    action = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "m")
    for env in (None, model.get_env()):
        loaded = cls.load(tmp_path / "m", env=env)
        np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], action)
    loaded.set_env(make_vec_env("CartPole-v1", n_envs=1))
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps >= 350  # SB3 collects in chunks of train_freq
    wider = cls.load(tmp_path / "m", env=make_vec_env("CartPole-v1", n_envs=2))  # another n_envs: load, as in SB3
    wider.learn(200, reset_num_timesteps=False)
    assert wider.n_envs == 2 and wider.num_timesteps >= 450


def test_predict_single_and_batched(algo):
    cls, kwargs = algo
    model = cls("MlpPolicy", "CartPole-v1", seed=0, **kwargs)
    single, _ = model.predict(np.zeros(4, np.float32), deterministic=True)
    batch, _ = model.predict(np.zeros((5, 4), np.float32), deterministic=True)
    assert np.shape(single) == () and batch.shape == (5,)


def test_multiple_envs_progress_bar_and_early_stop(algo):
    cls, kwargs = algo
    model = cls("MlpPolicy", make_vec_env("CartPole-v1", n_envs=4, seed=0), seed=0, **kwargs)
    model.learn(4000, callback=StopTrainingOnMaxEpisodes(max_episodes=5), progress_bar=True)
    assert model.num_timesteps < 4000
