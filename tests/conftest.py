import os

import pytest
import torch as th
from stable_baselines3.common.logger import configure

if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs two pytest-xdist workers on two cores: one torch thread each (and in the processes the zoo
    # tests start), or four threads would fight over two cores
    os.environ["OMP_NUM_THREADS"] = "1"
    th.set_num_threads(1)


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
    validator_acceptance="calibrated",  # a rule a user would run: D passes about 90% of held-out real frames
    buffer_size=2000,
    recent_buffer_size=500,
)
# For tests of what becomes of imagined rows (layout, storage, rewards, terminations) rather than of which rows
# the validator lets through: D still trains and scores every frame, but accepts nearly each one (T = 1e-6).
# Within a few hundred steps the calibrated rule of FAST_DYNA rightly rejects a young model's MinAtar and Atari
# frames; test_run.py's realistic test checks what D decides.
ACCEPT_EVERY_FRAME = {**FAST_DYNA, "validator_acceptance": "threshold", "validator_threshold": 1e-6}
