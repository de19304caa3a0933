"""The class docstring of ``DynaDQN``, SB3-style, kept apart from the class that only wires its parts."""

# the class docstring, SB3-style; its lines for DynaDQN's own settings are made from their declarations
DYNADQN_DOC = """
Dyna-Validator (Zhang et al., IJCCC 2023): DQN whose replay buffer also receives imagined transitions.

A learned action-conditional model of the next frame and reward (Oh et al. 2015) is rolled out up to
``planning_horizon`` (K) steps from ``n_rollouts`` (m) recent real states; a GAN-style validator stops
each rollout at the first frame it judges fake (probability <= ``validator_threshold``, T), and only
the accepted prefix enters the replay buffer. Exploration follows SA-greedy (eq. 2).

The paper's three methods come out of this class by switches, under otherwise identical settings:

- Dyna-Validator: the defaults;
- Rollout-Dyna-DQN (Holland et al. 2018): ``use_validator=False`` (every rollout runs K steps);
- DQN: ``planning_horizon=0`` (no model, no planning; SA-greedy or ``exploration_strategy="linear"``).

Two more switches measure what planning can buy (on MinAtar, ALE Atari, or any simulator given as ``emulator_class``):
``planning_model="emulator"`` plans with the real environment restored to each start state (the perfect-model
ceiling), and ``ground_truth_acceptance=True`` keeps the learned model but accepts its frames while they are
the emulator's (a perfect validator).

The method switches are flat keyword arguments; every other setting of DynaDQN's own is grouped, one
``*_kwargs`` dictionary per component as SB3's ``policy_kwargs``, and declared once in ``sb3_dyna.settings``
(where this docstring's lines for them come from). The flat names of earlier releases (``model_train_freq=500``)
still work and warn, naming the new place (``model_training_kwargs={"train_freq": 500}``).

The DQN parameters are SB3's (see ``stable_baselines3.DQN``); the defaults below that differ from
SB3's follow the paper (``exploration_final_eps=0.01``) or bound memory on CPU (``buffer_size``).

:param policy: the policy model to use (MlpPolicy, CnnPolicy, MinAtarPolicy, ...)
:param env: the environment to learn from (if registered in Gym, can be str)
:param learning_rate: learning rate of the Q-network (paper: 1e-4)
:param buffer_size: size of the replay buffer (paper: 500k; at the defaults a full 500k Atari buffer peaked at 5.05 GB
    of resident memory, each frame stored once)
:param learning_starts: how many steps of the model to collect transitions for before Q-learning starts
:param batch_size: minibatch size of each Q-learning gradient update
:param tau: the soft update coefficient ("Polyak update", between 0 and 1), 1 for a hard update
:param gamma: the discount factor (paper: 0.95)
:param train_freq: update the Q-network every ``train_freq`` real steps
:param gradient_steps: how many Q-learning gradient steps to do after each rollout
:param replay_buffer_class: replay buffer class; with planning it must subclass ``DynaReplayBuffer``. None picks
    ``FrameStackReplayBuffer`` (each frame stored once) for image observations a ``VecFrameStack`` stacks, with
    planning too when ``imagined_kwargs['buffer_size']`` keeps imagined transitions apart; else SB3's (or
    ``DynaReplayBuffer`` with planning)
:param replay_buffer_kwargs: keyword arguments to pass to the replay buffer on creation
:param optimize_memory_usage: SB3's memory-efficient buffer; with planning it needs ``imagined_kwargs['buffer_size']``
:param n_steps: n-step returns; only 1 with planning (imagined rows would break the n-step sums)
:param target_update_interval: update the target network every ``target_update_interval`` environment steps
:param exploration_fraction: fraction of training over which epsilon decreases (``"linear"`` strategy only)
:param exploration_initial_eps: initial exploration rate (eps_0 of eq. 2)
:param exploration_final_eps: final exploration rate (eps_f of eq. 2)
:param max_grad_norm: the maximum value for the gradient clipping (Q-network, model and validator)
{dyna_settings}
:param model_class: the environment model G, a ``sb3_dyna.interfaces.WorldModel`` built as
    ``model_class(frame_spec, n_actions, **model_kwargs)``: ``sb3_dyna.env_model.EnvironmentModel`` (Oh et al. 2015,
    the default; by name ``"oh2015"``), ``sb3_dyna.sampled_model.SampledWorldModel`` (``"sampled"``: draws one
    plausible next frame, for MinAtar's binary frames, grey Atari frames and state vectors), or a class of one's own
:param validator_class: the validator D, built as ``validator_class(frame_spec, n_actions, arch, **validator_kwargs)``
:param validator_kwargs: keyword arguments of ``validator_class`` (``Validator``: ``hidden``)
:param planner_class: the planner, built as ``planner_class(frame_spec, env_model, validator, q_net, n_actions,
    horizon, threshold, **planner_kwargs, emulator=..., ground_truth_acceptance=..., acceptance=...)``
:param acceptance_class: the ``sb3_dyna.interfaces.AcceptanceRule`` that decides which imagined steps are kept,
    built as ``acceptance_class(**acceptance_kwargs)``; None: the one the switches name (the validator's verdict,
    ``sb3_dyna.acceptance.ValidatorAcceptance``, or ``GroundTruthAcceptance`` with ``ground_truth_acceptance``)
:param acceptance_kwargs: keyword arguments of ``acceptance_class``
:param frame_stack: frames per observation; None reads ``n_stack`` from a ``VecFrameStack`` of ``env`` (else 1)
:param stats_window_size: window size for the rollout logging
:param tensorboard_log: the log location for tensorboard (if None, no logging)
:param policy_kwargs: additional arguments to be passed to the policy on creation
:param verbose: verbosity level: 0 no output, 1 info messages (such as device or wrappers used), 2 debug
:param seed: seed for the pseudo random generators
:param device: device (cpu, cuda, ...) on which the code should be run; "auto" uses the GPU if possible
:param _init_setup_model: whether or not to build the network at the creation of the instance
:param deprecated_kwargs: the flat names of earlier releases (``sb3_dyna.settings.LEGACY_NAMES``)
"""
