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

from sb3_dyna.acceptance import default_acceptance
from sb3_dyna.buffers import RecentRealBuffer, Windows
from sb3_dyna.emulator import Emulator
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import AcceptanceRule, FrameValidator, JudgedStep, WorldModel
from sb3_dyna.simulators import EmulatorSimulator, LearnedSimulator, ValidityJudge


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
    truth_draws: int = 1  # N of ``ground_truth_draws``: 1, truth's *correct* is exact; more, it is *valid*
    unsure_steps: int = 0  # model steps the simulator did not vouch for (``SimulatedStep.sure`` False)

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
    episode has not ended before it, or, with ``ground_truth_draws`` N > 1, when every step of its rollout so far is
    *valid* (``ValidityJudge``); *accepted* is the validator's verdict (D > T) on every frame it was asked about.
    """

    judged: int = 0  # frames the validator scored
    correct: int = 0
    accepted: int = 0
    accepted_correct: int = 0
    injected: int = 0  # transitions that reached the replay buffer
    injected_correct: int = 0
    injected_reward_error: float = 0.0  # sum of |predicted - true clipped reward| over the injected ones (with
    # validity, over those judged: a rollout's steps after its first invalid one have no emulator step to compare with)
    injected_past_terminal: int = 0  # injected transitions whose real counterpart ended the episode, without done
    injected_false_terminal: int = 0  # injected transitions marked done whose real counterpart did not end it
    injected_rewarded: int = 0  # injected transitions whose reward rounds to -1 or 1
    injected_rewarded_correct: int = 0  # those also correct, reward and termination the emulator's: what a rare event's value comes from

    @property
    def precision(self) -> float:
        return self.accepted_correct / self.accepted if self.accepted else float("nan")

    @property
    def recall(self) -> float:
        return self.accepted_correct / self.correct if self.correct else float("nan")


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
        False asks D (``sb3_dyna.acceptance.GroundTruthAcceptance``)
    :param acceptance: the acceptance rule, in place of the one ``ground_truth_acceptance`` names
    :param ground_truth_draws: N: with the emulator beside the learned model, a step counts as correct when it is
        *valid*, equal (frame, reward rounded, termination) to one of N draws of the game with fresh random numbers
        (``ValidityJudge``); 1 (the default): its frame equals the game's own next frame (exactness)
    :param random_first_action: the first action of every rollout is uniformly random (a counterfactual of the
        real agent's choice, so rollouts leave the states the buffer already holds); later ones follow the rule above

    DynaDQN also sets ``recent_buffer``, the recent real transitions the start states are drawn from, for a planner
    subclass that reads more of them than the starts (``benchmarks/diagnostic_planners.py`` has one).
    """

    recent_buffer: RecentRealBuffer | None = None

    def __init__(
        self,
        spec: FrameSpec,
        env_model: WorldModel | None,
        validator: FrameValidator | None,
        q_net: nn.Module,
        n_actions: int,
        horizon: int,
        threshold: float,
        sticky_action_prob: float = 0.25,
        exploration_floor: float = 0.0,
        random_first_action: bool = False,
        emulator: Emulator | None = None,
        ground_truth_acceptance: bool | str = False,
        acceptance: AcceptanceRule | None = None,
        ground_truth_draws: int = 1,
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
        self.random_first_action = random_first_action
        self.ground_truth_draws = ground_truth_draws
        self.judge: ValidityJudge | None = None  # kept across rounds: its tallies of unseen outcomes add up
        self.acceptance = acceptance if acceptance is not None else default_acceptance(ground_truth_acceptance)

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
        context: Windows | None = None,
    ) -> ImaginedTransitions:
        """
        Roll out all start states together, one batched step per depth; rollouts stop independently, at the first
        step the acceptance rule rejects or at a termination.

        :param obs: m start observations in storage form
        :param reward_history: their clipped reward histories, ``(m, n_stack - 1)``
        :param previous_actions: the real action taken before each start state (the one a sticky action repeats)
        :param exploration_rate: epsilon of the epsilon-greedy action choice
        :param rng: the generator for exploration and sticky actions
        :param snapshots: the emulator states of the start observations (needed with an emulator)
        :param context: the start windows, for a model with memory (``WorldModel.context_frames``)
        """
        learned = self.env_model is not None
        spec, device = self.spec, next((self.env_model if learned else self.q_net).parameters()).device  # type: ignore[union-attr]
        n_rollouts = len(obs)
        if (not learned or self.acceptance.needs_ground_truth) and self.emulator is None:
            raise ValueError("planning without a learned model, or with ground-truth acceptance, needs an emulator")
        emulated = None if self.emulator is None else EmulatorSimulator(self.emulator, spec)
        if learned and self.emulator is not None and self.ground_truth_draws > 1:
            if self.judge is None or self.judge.emulator is not self.emulator:
                self.judge = ValidityJudge(self.emulator, spec, self.ground_truth_draws)
            emulated = self.judge
        simulator = LearnedSimulator(self.env_model) if learned else emulated  # type: ignore[arg-type]
        truth = emulated if learned else None  # the emulator steps beside the learned model and judges its frames
        obs_t, history_t = th.as_tensor(obs, device=device), th.as_tensor(reward_history, device=device)
        context_t = None if context is None else context.to(device)
        state = simulator.start(obs_t, history_t, snapshots, context_t)  # type: ignore[union-attr]
        if truth is not None:
            truth.start(obs_t, history_t, snapshots)
        tallies: list[th.Tensor] = []  # per step, the GroundTruthCounts fields, summed once at the end (no host sync)
        previous = th.as_tensor(previous_actions, device=device).long()
        alive = th.arange(n_rollouts, device=device)  # indices of the rollouts still running
        on_track = th.ones(n_rollouts, dtype=th.bool, device=device)  # every frame so far correct, episode not over
        lengths = th.zeros(n_rollouts, dtype=th.long, device=device)
        kept: list[tuple[th.Tensor, ...]] = []
        model_steps = 0
        unsure = th.zeros((), dtype=th.long, device=device)  # summed on the device, read once at the end
        for k in range(self.horizon):
            n_alive = len(alive)
            model_steps += n_alive
            # epsilon-greedy on the current Q-network, then sticky actions (repeat with prob. 0.25)
            greedy = self.q_net(state.obs).argmax(dim=1)
            explore = th.as_tensor(rng.random(n_alive) < exploration_rate, device=device)
            random_actions = th.as_tensor(rng.integers(0, self.n_actions, size=n_alive), device=device)
            sticky = th.as_tensor(rng.random(n_alive) < self.sticky_action_prob, device=device)
            actions = th.where(sticky, previous, th.where(explore, random_actions, greedy))
            if k == 0:
                if self.random_first_action:
                    actions = random_actions
                first_actions = actions

            judging = isinstance(truth, ValidityJudge)
            real = truth.step(state, actions) if truth is not None and not judging else None  # host side, before the model's step
            step = simulator.step(state, actions)  # type: ignore[union-attr]
            valid = None
            if judging:
                valid, real = truth.judge(actions, step, on_track[alive])  # type: ignore[union-attr]
            if self.validator is None or not learned:
                score = th.ones(n_alive, device=device)
            else:
                score = self.validator.probability(spec.context(state.obs), step.frame, actions)
            verdict = score > self.threshold
            correct = None
            if real is not None:
                matched = spec.frames_match(step.frame, real.frame) if valid is None else valid
                correct = on_track[alive] & matched
            judged = JudgedStep(
                step, k, actions, score, verdict, correct, None if real is None else real.reward, None if real is None else real.terminated
            )
            accepted = self.acceptance.accept(judged)  # stop at the first step the rule rejects
            unsure += (~step.sure).sum()

            if real is not None:
                assert correct is not None
                asked = th.full_like(correct, self.validator is not None)  # the validator's verdicts, where it gave one
                verdict = verdict & asked
                reward_error = (step.reward - real.reward.clamp(-1.0, 1.0)).abs()
                rewarded = step.reward.abs() >= 0.5  # as the row counts (Diagnostics): un-rounded rewards are never 0
                # a rewarded row is right when its frame chain is (exact, or valid, which includes the outcome) and its
                # rounded reward and its termination are the emulator's
                same_outcome = (step.reward.clamp(-1.0, 1.0).round() == real.reward.clamp(-1.0, 1.0)) & (step.terminated == real.terminated)
                rewarded_right = rewarded & correct & same_outcome
                # the outcome's errors count where the emulator's step is the rollout's: every step against the game's
                # own future, or, with validity, the steps judged (a rollout found invalid is not judged again)
                outcome_known = accepted if valid is None else accepted & on_track[alive]
                on_track[alive] = correct & ~real.terminated  # past a real termination there is no ground truth
                fields = [asked, asked & correct, verdict, verdict & correct, accepted, accepted & correct]
                tallies.append(
                    th.stack(
                        [
                            *(f.sum().double() for f in fields),
                            reward_error[outcome_known].sum().double(),
                            (outcome_known & real.terminated & ~step.terminated).sum().double(),
                            (outcome_known & step.terminated & ~real.terminated).sum().double(),
                            (accepted & rewarded).sum().double(),
                            (accepted & rewarded_right).sum().double(),
                        ]
                    )
                )

            done = step.terminated
            kept.append(
                (
                    state.obs[accepted],
                    step.next_state.obs[accepted],
                    actions[accepted],
                    step.reward[accepted],
                    done[accepted],
                    alive[accepted],
                    score[accepted],
                )
            )
            lengths[alive[accepted]] += 1
            going = accepted & ~done  # a rollout ends at its first rejected step or at a termination
            alive = alive[going]
            if len(alive) == 0:
                break
            if emulated is not None:  # the games on the host follow the rollouts still going (the model's state is indexed below)
                emulated.keep(th.nonzero(going).squeeze(1))
            state, previous = step.next_state.select(going), actions[going]

        obs_, next_obs, actions_, rewards, dones, rollouts, scores = (th.cat(column).cpu().numpy() for column in zip(*kept, strict=True))
        counts = None
        if tallies:
            *totals, reward_error, past_terminal, false_terminal, rewarded, rewarded_correct = th.stack(tallies).sum(0).tolist()
            names = ("judged", "correct", "accepted", "accepted_correct", "injected", "injected_correct")
            counts = GroundTruthCounts(
                **{name: int(c) for name, c in zip(names, totals, strict=True)},
                injected_reward_error=reward_error,
                injected_past_terminal=int(past_terminal),
                injected_false_terminal=int(false_terminal),
                injected_rewarded=int(rewarded),
                injected_rewarded_correct=int(rewarded_correct),
            )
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
            truth=counts,
            truth_draws=self.ground_truth_draws if isinstance(truth, ValidityJudge) else 1,
            unsure_steps=int(unsure.item()),
        )
