import pytest
from stable_baselines3.common.logger import configure


@pytest.fixture
def memory_logger(tmp_path):
    """An SB3 logger writing csv, so tests can read back what was logged."""
    return configure(str(tmp_path / "log"), ["csv"])


# Settings that make planning happen within a few hundred steps
FAST_DYNA = dict(
    learning_starts=100,
    model_learning_starts=100,
    model_train_freq=50,
    model_gradient_steps=5,
    validator_gradient_steps=5,
    planning_freq=50,
    n_rollouts=8,
    planning_horizon=3,
    model_curriculum_switch=(10, 20),
    validator_threshold=0.01,  # accept nearly everything so injection is exercised
    buffer_size=2000,
    recent_buffer_size=500,
)
