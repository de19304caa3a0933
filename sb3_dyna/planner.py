"""
Controlled planning (paper 3.2, Figure 3c): batched K-step rollouts of the environment model from real
start states, actions from the current Q-network, each rollout stopped at the first frame the validator
judges fake.
"""

from dataclasses import dataclass

import numpy as np
import torch as th
from torch import nn

from sb3_dyna.env_model import EnvironmentModel
from sb3_dyna.frames import FrameSpec
from sb3_dyna.validator import Validator


@dataclass
class ImaginedTransitions:
    """The accepted imagined transitions of one planning round, and what it cost."""

    obs: np.ndarray  # (N, *obs_shape), storage dtype
    next_obs: np.ndarray  # (N, *obs_shape)
    actions: np.ndarray  # (N,)
    rewards: np.ndarray  # (N,), predicted clipped rewards
    rollout_lengths: np.ndarray  # (m,), accepted steps of each rollout
    scores: np.ndarray  # (N,), validator probability of each accepted frame (1.0 without validator)
    model_steps: int  # model predictions actually computed (<= m * K)
    horizon: int  # K

    @property
    def attempted(self) -> int:
        return self.model_steps

    @property
    def accept_rate(self) -> float:
        return len(self.actions) / max(self.model_steps, 1)


class Planner:
    """
    :param spec: the frame layout
    :param env_model: the environment model G
    :param validator: the validator D, or None to accept every frame (Rollout-Dyna-DQN, Holland et al. 2018)
    :param q_net: the Q-network that chooses the actions
    :param n_actions: number of discrete actions
    :param horizon: K, the maximal rollout length
    :param threshold: T: a frame is accepted when D's probability is greater than T
    :param sticky_action_prob: probability of repeating the previous action (paper: 0.25)
    """

    def __init__(
        self,
        spec: FrameSpec,
        env_model: EnvironmentModel,
        validator: Validator | None,
        q_net: nn.Module,
        n_actions: int,
        horizon: int,
        threshold: float,
        sticky_action_prob: float,
    ) -> None:
        self.spec = spec
        self.env_model = env_model
        self.validator = validator
        self.q_net = q_net
        self.n_actions = n_actions
        self.horizon = horizon
        self.threshold = threshold
        self.sticky_action_prob = sticky_action_prob

    @th.inference_mode()
    def rollout(
        self,
        obs: np.ndarray,
        reward_history: np.ndarray,
        previous_actions: np.ndarray,
        exploration_rate: float,
        rng: np.random.Generator,
    ) -> ImaginedTransitions:
        """
        Roll out all start states together, one batched forward pass per step; rollouts stop independently.

        :param obs: m start observations in storage form
        :param reward_history: their clipped reward histories, ``(m, n_stack - 1)``
        :param previous_actions: the real action taken before each start state (the one a sticky action repeats)
        :param exploration_rate: epsilon of the epsilon-greedy action choice
        :param rng: the generator for exploration and sticky actions
        """
        spec, device = self.spec, next(self.env_model.parameters()).device
        n_rollouts = len(obs)
        state = th.as_tensor(obs, device=device)
        history = th.as_tensor(reward_history, device=device)
        previous = th.as_tensor(previous_actions, device=device).long()
        alive = th.arange(n_rollouts, device=device)  # indices of the rollouts still running
        lengths = th.zeros(n_rollouts, dtype=th.long, device=device)
        kept: list[tuple[th.Tensor, ...]] = []
        model_steps = 0
        for _ in range(self.horizon):
            n_alive = len(alive)
            model_steps += n_alive
            # epsilon-greedy on the current Q-network, then sticky actions (repeat with prob. 0.25)
            greedy = self.q_net(state).argmax(dim=1)
            explore = th.as_tensor(rng.random(n_alive) < exploration_rate, device=device)
            random_actions = th.as_tensor(rng.integers(0, self.n_actions, size=n_alive), device=device)
            sticky = th.as_tensor(rng.random(n_alive) < self.sticky_action_prob, device=device)
            actions = th.where(sticky, previous, th.where(explore, random_actions, greedy))

            step = self.env_model.imagine_step(state, history, actions)
            if self.validator is None:
                score = th.ones(n_alive, device=device)
            else:
                score = self.validator.probability(spec.context(state), step.frame, actions)
            accepted = score > self.threshold  # stop at the first frame judged fake

            kept.append((state[accepted], step.next_state[accepted], actions[accepted], step.reward[accepted], score[accepted]))
            alive = alive[accepted]
            lengths[alive] += 1
            if len(alive) == 0:
                break
            state, history, previous = step.next_state[accepted], step.next_history[accepted], actions[accepted]

        obs_, next_obs, actions_, rewards, scores = (th.cat(column).cpu().numpy() for column in zip(*kept))
        return ImaginedTransitions(
            obs=obs_,
            next_obs=next_obs,
            actions=actions_,
            rewards=rewards,
            rollout_lengths=lengths.cpu().numpy(),
            scores=scores,
            model_steps=model_steps,
            horizon=self.horizon,
        )
