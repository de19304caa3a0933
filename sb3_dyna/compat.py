"""Checks that the Stable-Baselines3 internals DynaDQN relies on are still there."""

import stable_baselines3
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecFrameStack

# (owner, attribute) pairs that DynaDQN overrides or reads; a new SB3 release that drops one breaks DynaDQN
_REQUIRED = (
    (DQN, "_setup_model"),
    (DQN, "_on_step"),
    (DQN, "_store_transition"),
    (DQN, "_setup_learn"),
    (DQN, "_excluded_save_params"),
    (DQN, "_get_torch_save_params"),
    (ReplayBuffer, "_get_samples"),
)
_REQUIRED_INSTANCE = ("_episode_num", "_total_timesteps", "_last_obs", "exploration_rate")
_checked = False


def check_sb3_internals() -> None:
    """Raise an ImportError naming what is missing when SB3 no longer has what DynaDQN relies on."""
    global _checked
    if _checked:
        return
    missing = [f"{owner.__name__}.{name}" for owner, name in _REQUIRED if not hasattr(owner, name)]
    if not hasattr(VecFrameStack, "__init__") or "stacked_obs" not in VecFrameStack.__init__.__code__.co_names:
        missing.append("VecFrameStack.stacked_obs")
    init_names = DQN.__init__.__code__.co_names + vars(DQN.__mro__[2])["__init__"].__code__.co_names
    missing += [f"DQN().{name}" for name in _REQUIRED_INSTANCE if name not in init_names]
    if missing:
        raise ImportError(
            f"sb3_dyna relies on Stable-Baselines3 internals that stable-baselines3=={stable_baselines3.__version__} "
            f"lacks: {', '.join(missing)}. Install a supported release (see setup.cfg: stable-baselines3>=2.9,<2.10)."
        )
    _checked = True
