# Dyna-Validator tuned on MinAtar Breakout at the strong protocol (the grid's dyna_validator_tuned; benchmarks/results/tuning/Breakout__dvs_x4_sure_lr4_1step.md): dyna_dqn_strong.yml with its settings, same class, same settings otherwise.
# Generated from dyna_dqn_strong.yml by python -m sb3_dyna.zoo_variants; edit dyna_dqn_strong.yml and regenerate.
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
  planning_horizon: 5
  n_rollouts: 100
  planning_freq: 250
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
    predict_termination: true
    round_reward: true
    termination_weight: 10.0
    outcome_margin: 0.2
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate: 0.0001
    batch_size: 32
    curriculum_switch: []
    curriculum:
    - 1
  validator_training_kwargs:
    learning_rate: 0.0002
    real_quantile: 0.1858095438689481
  recent_buffer_kwargs:
    buffer_size: 10000
  validator_acceptance: calibrated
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
  planning_horizon: 5
  n_rollouts: 100
  planning_freq: 250
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
    predict_termination: true
    round_reward: true
    termination_weight: 10.0
    outcome_margin: 0.2
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate: 0.0001
    batch_size: 32
    curriculum_switch: []
    curriculum:
    - 1
  validator_training_kwargs:
    learning_rate: 0.0002
    real_quantile: 0.1858095438689481
  recent_buffer_kwargs:
    buffer_size: 10000
  validator_acceptance: calibrated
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
  planning_horizon: 5
  n_rollouts: 100
  planning_freq: 250
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
    predict_termination: true
    round_reward: true
    termination_weight: 10.0
    outcome_margin: 0.2
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate: 0.0001
    batch_size: 32
    curriculum_switch: []
    curriculum:
    - 1
  validator_training_kwargs:
    learning_rate: 0.0002
    real_quantile: 0.1858095438689481
  recent_buffer_kwargs:
    buffer_size: 10000
  validator_acceptance: calibrated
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
  planning_horizon: 5
  n_rollouts: 100
  planning_freq: 250
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
    predict_termination: true
    round_reward: true
    termination_weight: 10.0
    outcome_margin: 0.2
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate: 0.0001
    batch_size: 32
    curriculum_switch: []
    curriculum:
    - 1
  validator_training_kwargs:
    learning_rate: 0.0002
    real_quantile: 0.1858095438689481
  recent_buffer_kwargs:
    buffer_size: 10000
  validator_acceptance: calibrated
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
  planning_horizon: 5
  n_rollouts: 100
  planning_freq: 250
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: spread
    buffer_size: null
  model_kwargs:
    arch: small
    predict_termination: true
    round_reward: true
    termination_weight: 10.0
    outcome_margin: 0.2
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    learning_rate: 0.0001
    batch_size: 32
    curriculum_switch: []
    curriculum:
    - 1
  validator_training_kwargs:
    learning_rate: 0.0002
    real_quantile: 0.1858095438689481
  recent_buffer_kwargs:
    buffer_size: 10000
  validator_acceptance: calibrated
