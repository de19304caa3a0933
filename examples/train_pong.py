"""Train Dyna-Validator on Pong with the plain Python API (no rl_zoo3)."""

from stable_baselines3.common.callbacks import EvalCallback

from sb3_dyna import DynaDQN, make_atari_vec_env

env = make_atari_vec_env("PongNoFrameskip-v4", n_envs=1, seed=0)
eval_env = make_atari_vec_env("PongNoFrameskip-v4", n_envs=1, seed=100, wrapper_kwargs={"terminal_on_life_loss": False})

model = DynaDQN(
    "CnnPolicy",
    env,
    gamma=0.95,  # the paper's settings
    learning_rate=1e-4,
    sa_beta=0.5,
    validator_threshold=0.8,
    n_rollouts=100,
    planning_horizon=10,
    learning_starts=1600,  # data-efficient settings for a 100k-step budget
    target_update_interval=2000,
    tensorboard_log="tb",
    verbose=1,
    seed=0,
)
model.learn(100_000, callback=EvalCallback(eval_env, eval_freq=10_000, n_eval_episodes=3), progress_bar=True)
model.save("dyna_pong")
