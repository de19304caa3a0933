# Dyna-Validator (DynaDQN) for rl_zoo3:  sb3-dyna train --algo dyna_dqn --env ENV -conf zoo_configs/dyna_dqn.yml
# Paper settings (Zhang et al. 2023, section 3): buffer 500k, gamma 0.95, eps_0 1.0, eps_f 0.01, beta 0.5,
# lr 1e-4, T 0.8, m 100, K in {10, 50, 100}. Where a CPU-friendly value is used instead, the paper's is beside it.
# The same keys with planning_horizon: 0 are dqn.yml, with use_validator: false rollout_dyna_dqn.yml.

atari: &atari
  env_wrapper:
    - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: CnnPolicy
  n_timesteps: !!float 1e5       # the Atari-100k protocol: 100k agent steps = 400k frames
  buffer_size: 100000            # paper: 500000 (about 28 GB of uint8 stacks without optimize_memory_usage)
  learning_rate: !!float 1e-4
  batch_size: 32
  gamma: 0.95
  # data-efficient settings (Data-Efficient Rainbow style): RL Zoo's learning_starts=100k never trains in 100k steps
  learning_starts: 1600
  target_update_interval: 2000
  train_freq: 4                  # paper: "every 4 steps of real and model experience"
  gradient_steps: 1
  exploration_strategy: sa_greedy
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  sa_beta: 0.5
  planning_horizon: 10
  n_rollouts: 100
  planning_freq: 1000            # the paper does not state it; m*K per 1000 real steps keeps CPU cost near 2x DQN
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  frame_loss_clip: 15.0
  planner_kwargs:
    sticky_action_prob: 0.25
  imagined_kwargs:
    update_schedule: burst       # how the published paper-settings grid ran; the class default is spread
    buffer_size: null            # imagined rows share the replay buffer, as these grids ran (the class default keeps them apart)
  model_kwargs:
    arch: nature                 # paper: oh2015 (about 0.5 s per update on 2 CPU cores; use it on a GPU)
  # the schedule these grids ran; the class default trains every 500 steps at twice these rates (same progress per real step)
  model_training_kwargs:
    learning_starts: 1600
    train_freq: 250
    gradient_steps: 25
    batch_size: 32               # paper: 32, 32, then 8 at the 5-step stage (the class default); the published grid ran 32 throughout
    curriculum: [1, 3, 5]
    curriculum_switch: [3000, 6000]  # as the published grid ran; the paper: 125k 1-step updates first (the class default)
    learning_rate: [!!float 1e-4, !!float 1e-5, !!float 1e-5]
  validator_training_kwargs:
    learning_rate: !!float 2e-4
  recent_buffer_kwargs:
    buffer_size: 10000

PongNoFrameskip-v4:
  <<: *atari
SpaceInvadersNoFrameskip-v4:
  <<: *atari
MsPacmanNoFrameskip-v4:
  <<: *atari
QbertNoFrameskip-v4:
  <<: *atari

# MinAtar (10 x 10 x C binary frames): the small-image model preset and the MinAtar reference Q-network
minatar: &minatar
  env_wrapper:
    - sb3_dyna.envs.MinAtarWrapper
  policy: MinAtarPolicy
  n_timesteps: !!float 1e5
  buffer_size: 100000            # paper: 500000; MinAtar frames are tiny, but 100k covers the whole run
  learning_rate: !!float 1e-4
  batch_size: 32
  gamma: 0.99                    # MinAtar reference value; paper (Atari): 0.95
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
  use_validator: true
  validator_threshold: 0.8
  imagined_train_freq: 4
  imagined_kwargs:
    update_schedule: burst
    buffer_size: null
  model_kwargs:
    arch: small
  # the schedule these grids ran; the class default trains every 500 steps at twice these rates (same progress per real step)
  model_training_kwargs:
    learning_starts: 1000
    train_freq: 250
    gradient_steps: 25
    batch_size: 32               # paper: 32, 32, then 8 at the 5-step stage (the class default); the published grid ran 32 throughout
    learning_rate: [!!float 1e-4, !!float 1e-5, !!float 1e-5]
  validator_training_kwargs:
    learning_rate: !!float 2e-4
  recent_buffer_kwargs:
    buffer_size: 10000

MinAtar/Breakout-v1:
  <<: *minatar
MinAtar/Freeway-v1:
  <<: *minatar
MinAtar/Asterix-v1:
  <<: *minatar
MinAtar/SpaceInvaders-v1:
  <<: *minatar
MinAtar/Seaquest-v1:
  <<: *minatar

# Classic control (vector observations): RL Zoo's tuned DQN settings (rl_zoo3 hyperparams/dqn.yml), the Dyna
# loop at the class defaults: the MLP world model reading reward and termination from the transition's two states,
# the threshold calibrated on held-out real states (validator_acceptance: auto). SB3's DQN defaults learn nothing
# here in 20k steps (greedy return 9.4 on CartPole, with and without planning; 150 with these at 20k steps)
CartPole-v1:
  policy: MlpPolicy
  n_timesteps: !!float 5e4
  learning_rate: !!float 2.3e-3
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
  policy_kwargs: "dict(net_arch=[256, 256])"
Acrobot-v1:
  policy: MlpPolicy
  n_timesteps: !!float 1e5
  learning_rate: !!float 6.3e-4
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
  policy_kwargs: "dict(net_arch=[256, 256])"
