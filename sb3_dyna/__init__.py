"""sb3-dyna: Dyna-Validator (Zhang et al., IJCCC 2023) for Stable-Baselines3."""

from sb3_dyna.buffers import DynaReplayBuffer, RecentRealBuffer
from sb3_dyna.callbacks import ModelLearningCallback
from sb3_dyna.dyna_dqn import DynaDQN
from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.envs import MinAtarWrapper, make_atari_vec_env, make_minatar_env
from sb3_dyna.frame_buffer import FrameStackDynaReplayBuffer, FrameStackReplayBuffer
from sb3_dyna.planner import Planner
from sb3_dyna.policies import MinAtarCNN, MinAtarPolicy
from sb3_dyna.sampled_model import SampledWorldModel
from sb3_dyna.schedules import SAGreedySchedule
from sb3_dyna.validator import Validator

__version__ = "0.1.0"

__all__ = [
    "DynaDQN",
    "DynaReplayBuffer",
    "EnvironmentModel",
    "FrameStackDynaReplayBuffer",
    "FrameStackReplayBuffer",
    "MinAtarCNN",
    "MinAtarPolicy",
    "MinAtarWrapper",
    "ModelLearningCallback",
    "Planner",
    "RecentRealBuffer",
    "SAGreedySchedule",
    "SampledWorldModel",
    "Validator",
    "make_atari_vec_env",
    "make_minatar_env",
]
