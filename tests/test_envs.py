import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import make_minatar_env
from sb3_dyna.envs import MINATAR_MAX_EPISODE_STEPS

NO_OP = 0


class NoOpAgent:
    """A Seaquest submarine that never moves stays at the surface and never dies: MinAtar never ends its episode."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full(len(observation), NO_OP), None


def time_limits(vec_env):
    limits, env = [], vec_env.envs[0]
    while hasattr(env, "env"):
        if isinstance(env, TimeLimit):
            limits.append(env._max_episode_steps)
        env = env.env
    return limits


def test_minatar_episodes_have_a_default_time_limit():
    assert time_limits(make_minatar_env("MinAtar/Breakout-v1")) == [MINATAR_MAX_EPISODE_STEPS]
    assert time_limits(make_minatar_env("MinAtar/Breakout-v1", max_episode_steps=None)) == []


def test_truncated_episodes_are_counted_by_evaluate_policy():
    # the limit must sit inside SB3's Monitor, otherwise evaluate_policy never sees an episode end and never returns
    env = make_minatar_env("MinAtar/Seaquest-v1", seed=0, max_episode_steps=200)
    returns, lengths = evaluate_policy(NoOpAgent(), env, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [200, 200] and returns == [0.0, 0.0]


def test_truncation_is_not_termination():
    env = make_minatar_env("MinAtar/Seaquest-v1", seed=0, max_episode_steps=50)
    env.reset()
    for _ in range(49):
        _, _, done, _ = env.step(np.array([NO_OP]))
        assert not done[0]
    _, _, done, infos = env.step(np.array([NO_OP]))
    assert done[0] and infos[0]["TimeLimit.truncated"]  # SB3 bootstraps from the terminal observation


@pytest.mark.parametrize("bad", [0, -5, 2.5, "10000"])
def test_bad_time_limit_names_the_setting(bad):
    with pytest.raises(ValueError, match="max_episode_steps"):
        make_minatar_env("MinAtar/Breakout-v1", max_episode_steps=bad)


def test_time_limit_has_one_place():
    with pytest.raises(ValueError, match=r"env_kwargs\['max_episode_steps'\]"):
        make_minatar_env("MinAtar/Breakout-v1", env_kwargs={"max_episode_steps": 100})
