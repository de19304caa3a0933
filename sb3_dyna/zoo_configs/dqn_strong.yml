# The strong DQN: dyna_dqn_strong.yml with planning off (planning_horizon: 0), same class, same settings otherwise.
# Generated from dyna_dqn_strong.yml by python -m sb3_dyna.zoo_variants; edit dyna_dqn_strong.yml and regenerate.
atari_strong:
  env_wrapper:
  - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.0001
  batch_size: 32
  gamma: 0.99
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 0.1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  gamma: 0.99
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 0.1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  gamma: 0.99
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 0.1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  gamma: 0.99
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 0.1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  gamma: 0.99
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 0.1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: nature
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
minatar_strong:
  env_wrapper:
  - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: 100000.0
  buffer_size: 100000
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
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
  learning_rate: 0.00025
  batch_size: 32
  gamma: 0.99
  learning_starts: 5000
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_strategy: linear
  exploration_fraction: 1.0
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  planning_horizon: 0
  n_rollouts: 100
  planning_freq: 1000
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 1
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate:
    - 0.0001
    - 1.0e-05
    - 1.0e-05
    batch_size: 32
    curriculum_switch:
    - 3000
    - 6000
  validator_training_kwargs:
    learning_rate: 0.0002
  recent_buffer_kwargs:
    buffer_size: 10000
