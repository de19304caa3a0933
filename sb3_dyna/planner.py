"""
Controlled planning (paper 3.2, Figure 3c): batched K-step rollouts of the environment model from real
start states, actions from the current Q-network, each rollout stopped at the first frame the validator
judges fake. With an emulator the same rollouts are taken by the real environment (the perfect-model ceiling),
or the emulator steps beside the model and judges its frames (ground truth).
"""

from dataclasses import dataclass

import numpy as np
import torch as th
from torch import nn

from sb3_dyna.emulator import Emulator
from sb3_dyna.env_model import EnvironmentModel, shift_reward_history
from sb3_dyna.frames import FrameSpec
from sb3_dyna.validator import Validator


@dataclass
class ImaginedTransitions:
    """The accepted imagined transitions of one planning round, what it cost, and how they compare with the truth."""

    obs: np.ndarray  # (N, *obs_shape), storage dtype
    next_obs: np.ndarray  # (N, *obs_shape)
    actions: np.ndarray  # (N,)
    rewards: np.ndarray  # (N,), predicted clipped rewards (the emulator's own when it plans)
    dones: np.ndarray  # (N,), terminations: the emulator's, or the learned model's termination head (else all False)
    rollouts: np.ndarray  # (N,), the start state (0..m-1) each transition's rollout began from
    rollout_lengths: np.ndarray  # (m,), accepted steps of each rollout
    scores: np.ndarray  # (N,), validator probability of each accepted frame (1.0 without validator)
    model_steps: int  # model predictions actually computed (<= m * K)
    horizon: int  # K
    first_actions: np.ndarray  # (m,), the first action of every rollout, accepted or not
    truth: "GroundTruthCounts | None" = None  # with an emulator in lockstep beside the learned model

    @property
    def attempted(self) -> int:
        return self.model_steps

    @property
    def accept_rate(self) -> float:
        return len(self.actions) / max(self.model_steps, 1)


@dataclass
class GroundTruthCounts:
    """
    The learned model's frames judged against the emulator's over one planning round. A frame is *correct* when
    it and every earlier frame of its rollout match the emulator's (``FrameSpec.frames_match``) and the real
    episode has not ended before it; *accepted* is the validator's verdict (D > T) on every frame it was asked about.
    """

    judged: int = 0  # frames the validator scored
    correct: int = 0
    accepted: int = 0
    accepted_correct: int = 0
    injected: int = 0  # transitions that reached the replay buffer
    injected_correct: int = 0
    injected_reward_error: float = 0.0  # sum of |predicted - true clipped reward| over the injected ones
    injected_past_terminal: int = 0  # injected transitions whose real counterpart ended the episode, without done
    injected_false_terminal: int = 0  # injected transitions marked done whose real counterpart did not end it

    @property
    def precision(self) -> float:
        return self.accepted_correct / self.accepted if self.accepted else float("nan")

    @property
    def recall(self) -> float:
        return self.accepted_correct / self.correct if self.correct else float("nan")


def ground_truth_mode(setting: bool | str) -> str | None:
    """The acceptance rule a ``ground_truth_acceptance`` setting names: None (D decides), "frame" or "transition"."""
    if isinstance(setting, (bool, np.bool_)):
        return "frame" if setting else None
    if setting in ("frame", "transition"):
        return setting  # type: ignore[return-value]
    raise ValueError(f"ground_truth_acceptance={setting!r} must be False, 'frame' (True) or 'transition'")


class Planner:
    """
    :param spec: the frame layout
    :param env_model: the environment model G (None when the emulator takes every step)
    :param validator: the validator D, or None to accept every frame (Rollout-Dyna-DQN, Holland et al. 2018)
    :param q_net: the Q-network that chooses the actions
    :param n_actions: number of discrete actions
    :param horizon: K, the maximal rollout length
    :param threshold: T: a frame is accepted when D's probability is greater than T
    :param sticky_action_prob: probability of repeating the previous action (paper: 0.25)
    :param exploration_floor: rollouts choose at random with probability ``max(exploration_rate, floor)``
        (``exploration_rate``); 0: the live epsilon (paper)
    :param emulator: the real environment's emulator: it takes the steps itself (``env_model=None``, the
        perfect-model ceiling) or steps in lockstep beside G to judge its frames
    :param ground_truth_acceptance: accept G's steps while they are correct (needs the emulator), not by D:
        ``"frame"`` (or True) judges the frame only (the model's outcome margin still applies), ``"transition"``
        decides alone on the frame, the reward (it rounds to the true clipped reward; the row stores the model's
        reward, exactly the true one with ``round_reward``) and the termination (the model's equals the emulator's);
        False asks D
    :param random_first_action: the first action of every rollout is uniformly random (a counterfactual of the
        real agent's choice, so rollouts leave the states the buffer already holds); later ones follow the rule above
    """

    def __init__(
        self,
        spec: FrameSpec,
        env_model: EnvironmentModel | None,
        validator: Validator | None,
        q_net: nn.Module,
        n_actions: int,
        horizon: int,
        threshold: float,
        sticky_action_prob: float = 0.25,
        exploration_floor: float = 0.0,
        random_first_action: bool = False,
        emulator: Emulator | None = None,
        ground_truth_acceptance: bool | str = False,
    ) -> None:
        self.spec = spec
        self.env_model = env_model
        self.validator = validator
        self.q_net = q_net
        self.n_actions = n_actions
        self.horizon = horizon
        self.threshold = threshold
        self.sticky_action_prob = sticky_action_prob
        self.exploration_floor = exploration_floor
        self.emulator = emulator
        self.ground_truth_acceptance = ground_truth_mode(ground_truth_acceptance)
        self.random_first_action = random_first_action

    def exploration_rate(self, live_rate: float) -> float:
        """Epsilon of the rollouts' epsilon-greedy choice, from the agent's live epsilon: at least the floor."""
        return max(live_rate, self.exploration_floor)

    @th.inference_mode()
    def rollout(
        self,
        obs: np.ndarray,
        reward_history: np.ndarray,
        previous_actions: np.ndarray,
        exploration_rate: float,
        rng: np.random.Generator,
        snapshots: list[bytes] | None = None,
    ) -> ImaginedTransitions:
        """
        Roll out all start states together, one batched forward pass per step; rollouts stop independently.

        :param obs: m start observations in storage form
        :param reward_history: their clipped reward histories, ``(m, n_stack - 1)``
        :param previous_actions: the real action taken before each start state (the one a sticky action repeats)
        :param exploration_rate: epsilon of the epsilon-greedy action choice
        :param rng: the generator for exploration and sticky actions
        :param snapshots: the emulator states of the start observations (needed with an emulator)
        """
        learned = self.env_model is not None
        spec, device = self.spec, next((self.env_model if learned else self.q_net).parameters()).device  # type: ignore[union-attr]
        n_rollouts = len(obs)
        if (not learned or self.ground_truth_acceptance) and self.emulator is None:
            raise ValueError("planning without a learned model, or with ground-truth acceptance, needs an emulator")
        games = None
        if self.emulator is not None:
            if snapshots is None:
                raise ValueError("planning with an emulator needs the snapshots of the start states")
            games = [self.emulator.restore(snapshot) for snapshot in snapshots]
        judging = learned and games is not None  # the emulator steps beside the learned model
        tallies: list[th.Tensor] = []  # per step, the GroundTruthCounts fields, summed once at the end (no host sync)
        state = th.as_tensor(obs, device=device)
        history = th.as_tensor(reward_history, device=device)
        previous = th.as_tensor(previous_actions, device=device).long()
        alive = th.arange(n_rollouts, device=device)  # indices of the rollouts still running
        on_track = th.ones(n_rollouts, dtype=th.bool, device=device)  # every frame so far correct, episode not over
        lengths = th.zeros(n_rollouts, dtype=th.long, device=device)
        kept: list[tuple[th.Tensor, ...]] = []
        model_steps = 0
        for k in range(self.horizon):
            n_alive = len(alive)
            model_steps += n_alive
            # epsilon-greedy on the current Q-network, then sticky actions (repeat with prob. 0.25)
            greedy = self.q_net(state).argmax(dim=1)
            explore = th.as_tensor(rng.random(n_alive) < exploration_rate, device=device)
            random_actions = th.as_tensor(rng.integers(0, self.n_actions, size=n_alive), device=device)
            sticky = th.as_tensor(rng.random(n_alive) < self.sticky_action_prob, device=device)
            actions = th.where(sticky, previous, th.where(explore, random_actions, greedy))
            if k == 0:
                if self.random_first_action:
                    actions = random_actions
                first_actions = actions

            if games is not None:  # the emulator steps the same rollouts with the same actions (host side)
                alive_list = alive.cpu().tolist()
                real = self.emulator.step([games[i] for i in alive_list], actions.cpu().numpy())  # type: ignore[union-attr]
                true_frame = th.as_tensor(real.frames, device=device)
                true_reward = th.as_tensor(real.rewards, device=device)
                true_done = th.as_tensor(real.terminated, device=device)
            if learned:
                step = self.env_model.imagine_step(state, history, actions)  # type: ignore[union-attr]
                frame, reward, next_state, next_history = step.frame, step.reward, step.next_state, step.next_history
                done, sure = step.terminated, step.sure  # all False / all True without a termination head / margin
            else:  # the perfect model: the emulator's own frame, reward and termination
                frame, reward, done = true_frame.to(state.dtype), true_reward, true_done
                next_state = spec.shift(state, frame)
                next_history = shift_reward_history(history, reward.clamp(-1.0, 1.0))
                sure = th.ones(n_alive, dtype=th.bool, device=device)
            if self.validator is None or not learned:
                score = th.ones(n_alive, device=device)
            else:
                score = self.validator.probability(spec.context(state), frame, actions)
            verdict = score > self.threshold
            accepted = verdict & sure  # stop at the first frame judged fake (or outcome the model is unsure of)

            if judging:
                correct = on_track[alive] & spec.frames_match(frame, true_frame)
                judged = th.full_like(correct, self.validator is not None)  # the validator's verdicts, where it gave one
                verdict = verdict & judged
                if self.ground_truth_acceptance == "frame":  # in place of D; the outcome margin still applies
                    accepted = correct & sure
                reward_error = (reward - true_reward.clamp(-1.0, 1.0)).abs()
                if self.ground_truth_acceptance == "transition":  # frame, reward class and termination all right
                    accepted = correct & (reward_error < 0.5) & (done == true_done)
                on_track[alive] = correct & ~true_done  # past a real termination there is no ground truth
                fields = [judged, judged & correct, verdict, verdict & correct, accepted, accepted & correct]
                tallies.append(th.stack([*(f.sum().double() for f in fields), reward_error[accepted].sum().double(),
                                         (accepted & true_done & ~done).sum().double(), (accepted & done & ~true_done).sum().double()]))  # fmt: skip

            kept.append((state[accepted], next_state[accepted], actions[accepted], reward[accepted], done[accepted], alive[accepted], score[accepted]))
            lengths[alive[accepted]] += 1
            going = accepted & ~done  # a rollout ends at its first rejected frame or at a termination
            alive = alive[going]
            if len(alive) == 0:
                break
            state, history, previous = next_state[going], next_history[going], actions[going]

        obs_, next_obs, actions_, rewards, dones, rollouts, scores = (th.cat(column).cpu().numpy() for column in zip(*kept))
        truth = None
        if judging:
            *counts, reward_error, past_terminal, false_terminal = th.stack(tallies).sum(0).tolist()
            truth = GroundTruthCounts(*(int(c) for c in counts), reward_error, int(past_terminal), int(false_terminal))
        return ImaginedTransitions(
            obs=obs_,
            next_obs=next_obs,
            actions=actions_,
            rewards=rewards,
            dones=dones,
            rollouts=rollouts,
            rollout_lengths=lengths.cpu().numpy(),
            scores=scores,
            model_steps=model_steps,
            horizon=self.horizon,
            first_actions=first_actions.cpu().numpy(),
            truth=truth,
        )
