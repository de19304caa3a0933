import gymnasium as gym
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.envs import IdentityEnv

from sb3_dyna import DynaDQN
from sb3_dyna.buffers import DynaReplayBuffer


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"planning_horizon": -1}, "planning_horizon"),
        ({"planning_horizon": 2.5}, "planning_horizon"),
        ({"validator_threshold": 1.5}, "validator_threshold"),
        ({"validator_threshold": 0.0}, "validator_threshold"),
        ({"n_rollouts": 0}, "n_rollouts"),
        ({"planning_freq": 0}, "planning_freq"),
        ({"sticky_action_prob": -0.1}, "sticky_action_prob"),
        ({"imagined_train_freq": 0}, "imagined_train_freq"),
        ({"recent_buffer_size": 4}, "recent_buffer_size"),
        ({"model_arch": "resnet"}, "model_arch"),
        ({"model_arch": "nature"}, "model_arch='nature' needs image observations"),
        ({"model_curriculum": (1, 3), "model_curriculum_switch": (5, 10)}, "model_curriculum_switch"),
        ({"model_learning_rate": (1e-4, 1e-5)}, "model_learning_rate"),
        ({"model_batch_size": (32, 8)}, r"model_batch_size=\(32, 8\) must be an integer >= 1 or one per model_curriculum stage"),
        ({"model_batch_size": 0}, "model_batch_size=0 must be an integer >= 1"),
        ({"exploration_strategy": "boltzmann"}, "exploration_strategy"),
        ({"sa_beta": 0}, "sa_beta"),
        ({"sa_total_episodes": 0}, "sa_total_episodes"),
        ({"exploration_final_eps": 2.0}, "exploration_final_eps"),
        ({"frame_stack": 3}, "frame_stack=3 does not divide"),
        (
            {"optimize_memory_usage": True, "imagined_buffer_size": None, "replay_buffer_kwargs": {"handle_timeout_termination": False}},
            "optimize_memory_usage=True with planning needs imagined transitions stored apart",
        ),
        ({"imagined_batch_fraction": 1.0}, "imagined_batch_fraction=1.0 must be 'proportional' or in"),
        ({"n_steps": 3}, "n_steps"),
        ({"replay_buffer_class": ReplayBuffer}, "replay_buffer_class"),
        ({"model_predict_termination": "yes"}, r"model_predict_termination='yes' must be True, False or None \(by observation"),
        ({"model_round_reward": 1}, "model_round_reward=1 must be True or False"),
        ({"validator_horizon": 0}, "validator_horizon=0 must be an integer from 1"),
        ({"model_termination_threshold": 1.0}, "model_termination_threshold=1.0 must be in"),
        ({"model_termination_weight": 0}, r"model_termination_weight=0 must be None \(by observation\) or a number > 0"),
        ({"model_outcome_margin": 0.7}, r"model_outcome_margin=0.7 must be None \(accept every outcome\) or in \(0, 0.5\)"),
        (
            {"model_outcome_head": "pixels"},
            r"model_outcome_head='pixels' must be 'auto' \(by observation\), 'bottleneck' \(the paper's heads\) or 'frames'",
        ),
        ({"model_outcome_learning_rate": 0}, "model_outcome_learning_rate=0 must be a number > 0"),
        (
            {"model_training_kwargs": {"outcome_reset_interval": 0}},
            r"model_training_kwargs\['outcome_reset_interval'\]=0 must be None \(never\) or a number of model updates >= 1",
        ),
        (
            {"model_outcome_head": "bottleneck", "model_training_kwargs": {"outcome_reset_interval": 500}},
            r"outcome_reset_interval'\]=500 re-initialises the model's outcome heads, and EnvironmentModel .* has none apart",
        ),
        (
            {"model_training_kwargs": {"outcome_batch_size": 0}},
            r"model_training_kwargs\['outcome_batch_size'\]=0 must be None \(the model's batch alone\) or a number of windows >= 1",
        ),
        (
            {"model_training_kwargs": {"outcome_reset_updates": 0}},
            r"model_training_kwargs\['outcome_reset_updates'\]=0 must be an integer >= 1",
        ),
    ],
)
def test_bad_settings_raise_before_training(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DynaDQN("MlpPolicy", "CartPole-v1", **kwargs)


def test_continuous_actions_are_refused():
    with pytest.raises(TypeError, match="Discrete action space"):
        DynaDQN("MlpPolicy", "Pendulum-v1")


def test_dict_observations_are_refused_for_planning():
    class DictEnv(gym.Env):
        observation_space = spaces.Dict({"a": spaces.Box(0, 1, (2,))})
        action_space = spaces.Discrete(2)

    with pytest.raises(TypeError, match="Dict"):
        DynaDQN("MultiInputPolicy", DictEnv())
    DynaDQN("MultiInputPolicy", DictEnv(), planning_horizon=0)  # plain DQN is fine


def test_small_images_refuse_the_nature_model():
    from stable_baselines3.common.envs import FakeImageEnv

    with pytest.raises(ValueError, match="at least 36"):
        DynaDQN("CnnPolicy", FakeImageEnv(screen_height=20, screen_width=20), model_arch="nature")


def test_settings_that_need_no_planning_are_accepted():
    model = DynaDQN(
        "MlpPolicy",
        IdentityEnv(4),
        planning_horizon=0,
        optimize_memory_usage=True,
        replay_buffer_kwargs={"handle_timeout_termination": False},
    )
    assert not isinstance(model.replay_buffer, DynaReplayBuffer)
