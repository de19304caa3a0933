# Rollout-Dyna-DQN (Holland et al. 2018): dyna_dqn.yml with the validator off, same class, same settings otherwise.
# Generated from dyna_dqn.yml by python -m sb3_dyna.zoo_variants; edit dyna_dqn.yml and regenerate.
atari:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.95
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    curriculum:
    - 1
    - 3
    - 5
    curriculum_switch:
    - 3000
    - 6000
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
PongNoFrameskip-v4:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.95
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    curriculum:
    - 1
    - 3
    - 5
    curriculum_switch:
    - 3000
    - 6000
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
SpaceInvadersNoFrameskip-v4:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.95
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    curriculum:
    - 1
    - 3
    - 5
    curriculum_switch:
    - 3000
    - 6000
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MsPacmanNoFrameskip-v4:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.95
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    curriculum:
    - 1
    - 3
    - 5
    curriculum_switch:
    - 3000
    - 6000
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
QbertNoFrameskip-v4:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.95
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    curriculum:
    - 1
    - 3
    - 5
    curriculum_switch:
    - 3000
    - 6000
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
minatar:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MinAtar/Breakout-v1:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MinAtar/Freeway-v1:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MinAtar/Asterix-v1:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MinAtar/SpaceInvaders-v1:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
MinAtar/Seaquest-v1:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1000
  target_update_interval: 1000
  train_freq: 4
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000
  use_validator: false
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
CartPole-v1:
  policy: MlpPolicy
  n_timesteps: 50000.0
  learning_rate: 0.0023
  batch_size: 64
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 10
  train_freq: 256
  gradient_steps: 128
  exploration_strategy: linear
  exploration_fraction: 0.16
  exploration_final_eps: 0.04
  policy_kwargs: dict(net_arch=[256, 256])
  use_validator: false
Acrobot-v1:
  policy: MlpPolicy
  n_timesteps: 100000.0
  learning_rate: 0.00063
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_strategy: linear
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  policy_kwargs: dict(net_arch=[256, 256])
  use_validator: false
