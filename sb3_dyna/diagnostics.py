"""
What planning rounds did, tallied over training, apart from the algorithm: the learned model's frames against the
emulator's (``ground_truth_metrics``), how many rollouts begin with the action the agent took, and how many injected
rows score or end an episode beside the recent real rows they start from. ``DynaDQN.diagnostics`` holds one; its
properties are the public API that benchmarks read.
"""

import dataclasses

import numpy as np
from stable_baselines3.common.logger import Logger

from sb3_dyna.planner import GroundTruthCounts, ImaginedTransitions

ROW_EVENTS = ("imagined", "imagined_rewarded", "imagined_terminal", "recent", "recent_rewarded", "recent_terminal")


class PlanningDiagnostics:
    """Running totals over all planning rounds so far; plain attributes, so they survive save and load."""

    truth_is_validity: bool = False  # truth judged validity (ground_truth_draws > 1), not exactness (a class default:
    # diagnostics saved before it existed read it from here)

    def __init__(self) -> None:
        self.truth_totals = {field.name: 0 for field in dataclasses.fields(GroundTruthCounts)}
        self.first_action_totals = {"rollouts": 0, "repeats": 0}  # rollouts begun with the action the agent took there
        # what the injected rows carry beside the recent real rows they start from: rewards and terminations
        self.row_event_totals = dict.fromkeys(ROW_EVENTS, 0)

    @classmethod
    def from_legacy(cls, truth: dict | None, first_action: dict | None, row_events: dict | None) -> "PlanningDiagnostics":
        """The totals of a model saved before 0.2, which kept them as private attributes of DynaDQN."""
        diagnostics = cls()
        diagnostics.truth_totals.update(truth or {})
        diagnostics.first_action_totals.update(first_action or {})
        diagnostics.row_event_totals.update(row_events or {})
        return diagnostics

    def record_round(
        self,
        imagined: ImaginedTransitions,
        start_actions: np.ndarray,
        injected: np.ndarray,
        recent_rewards: np.ndarray,
        recent_terminations: np.ndarray,
        logger: Logger,
    ) -> None:
        """
        Tally one planning round and log its shares.

        :param imagined: the round's accepted transitions
        :param start_actions: the real action taken from each start state, ``(m,)``
        :param injected: which of ``imagined``'s rows reached the replay buffer (the finite ones)
        :param recent_rewards: the rewards of the recent real rows the round could start from
        :param recent_terminations: their terminations
        """
        # a rollout that begins with the action the agent took from that state starts by repeating a real row
        repeats = int((imagined.first_actions == start_actions).sum())
        self.first_action_totals["rollouts"] += len(imagined.first_actions)
        self.first_action_totals["repeats"] += repeats
        logger.record("dyna/first_action_repeats", repeats / max(len(imagined.first_actions), 1))
        rewards, dones = imagined.rewards[injected], imagined.dones[injected]
        # a row scores when its reward rounds to -1 or 1: clipped real rewards are exact, but un-rounded regression
        # rewards are never exactly 0, and "!= 0" would count every imagined row
        counts = {
            "imagined": len(rewards),
            "imagined_rewarded": int((np.abs(rewards) >= 0.5).sum()),
            "imagined_terminal": int(dones.sum()),
            "recent": len(recent_rewards),
            "recent_rewarded": int((np.abs(recent_rewards) >= 0.5).sum()),
            "recent_terminal": int(recent_terminations.sum()),
        }
        for key, count in counts.items():
            self.row_event_totals[key] += count
        for side in ("imagined", "recent"):
            if counts[side]:
                logger.record(f"dyna/{side}_rewarded_fraction", counts[f"{side}_rewarded"] / counts[side])
                logger.record(f"dyna/{side}_terminal_fraction", counts[f"{side}_terminal"] / counts[side])
        if imagined.truth is not None:
            self._record_truth(imagined.truth, logger, imagined.truth_draws > 1)

    @staticmethod
    def log_round(imagined: ImaginedTransitions, epsilon: float, horizon: int, full_steps: int, n_imagined: int, logger: Logger) -> None:
        """A planning round's shape: epsilon and K inside it, acceptance, depth, compute against m x K, the running total."""
        logger.record("dyna/planning_exploration_rate", epsilon)
        logger.record("dyna/planning_horizon", horizon)
        logger.record("dyna/accept_rate", imagined.accept_rate)
        logger.record("dyna/unsure_fraction", imagined.unsure_steps / max(imagined.model_steps, 1))
        logger.record("dyna/mean_rollout_length", float(imagined.rollout_lengths.mean()))
        logger.record("dyna/imagined_transitions", n_imagined)
        logger.record("dyna/planning_compute_fraction", imagined.model_steps / full_steps)

    def _record_truth(self, truth: GroundTruthCounts, logger: Logger, validity: bool = False) -> None:
        """
        The round's frames against the emulator's; precision and recall also accumulate over training. With
        ``validity`` (``ground_truth_draws`` > 1) a correct step is a valid one, and its share is logged as such.
        """
        self.truth_is_validity = validity
        for field in dataclasses.fields(truth):
            self.truth_totals[field.name] = self.truth_totals.get(field.name, 0) + getattr(truth, field.name)
        if truth.judged:
            logger.record("dyna/validator_precision", truth.precision)
            logger.record("dyna/validator_recall", truth.recall)
        if truth.injected:
            share = "dyna/imagined_valid_fraction" if validity else "dyna/imagined_exact_fraction"
            logger.record(share, truth.injected_correct / truth.injected)
            logger.record("dyna/imagined_reward_error", truth.injected_reward_error / truth.injected)
            logger.record("dyna/imagined_missed_terminals", truth.injected_past_terminal / truth.injected)
            logger.record("dyna/imagined_false_terminals", truth.injected_false_terminal / truth.injected)
        if truth.injected_rewarded:
            share = "dyna/imagined_rewarded_valid_fraction" if validity else "dyna/imagined_rewarded_exact_fraction"
            logger.record(share, truth.injected_rewarded_correct / truth.injected_rewarded)

    @property
    def validator_truth_totals(self) -> dict[str, float]:
        """
        Over all planning rounds so far (``ground_truth_metrics``): the ``GroundTruthCounts`` summed (frames judged,
        correct, accepted; transitions injected, exact, their reward error and terminal mistakes), with the
        validator's precision and recall against the emulator, the share of wrong frames it accepted and, per
        injected transition, the share that was exact (``injected_valid_fraction`` instead when ground truth is
        validity, ``ground_truth_draws`` > 1), the mean reward error, the shares of missed and false terminals, and the
        share of the injected rewarded transitions that was exact (valid).
        """
        totals: dict[str, float] = dict(self.truth_totals)
        totals["precision"] = totals["accepted_correct"] / totals["accepted"] if totals["accepted"] else float("nan")
        totals["recall"] = totals["accepted_correct"] / totals["correct"] if totals["correct"] else float("nan")
        wrong = totals["judged"] - totals["correct"]  # issue 14's target: at most 10% of the wrong frames accepted
        totals["wrong_accepted_fraction"] = (totals["accepted"] - totals["accepted_correct"]) / wrong if wrong else float("nan")
        injected = totals.get("injected", 0)
        for share, count in (
            ("injected_valid_fraction" if self.truth_is_validity else "injected_exact_fraction", "injected_correct"),
            ("injected_mean_reward_error", "injected_reward_error"),
            ("injected_missed_terminal_fraction", "injected_past_terminal"),
            ("injected_false_terminal_fraction", "injected_false_terminal"),
        ):
            totals[share] = totals.get(count, 0) / injected if injected else float("nan")
        rewarded = totals.get("injected_rewarded", 0)
        share = "injected_rewarded_valid_fraction" if self.truth_is_validity else "injected_rewarded_exact_fraction"
        totals[share] = totals.get("injected_rewarded_correct", 0) / rewarded if rewarded else float("nan")
        return totals

    @property
    def first_action_repeat_fraction(self) -> float:
        """The share of rollouts whose first action is the one the agent took from that start state (NaN before the
        first round). Their first step, if accepted, repeats a real transition (exactly, in a deterministic
        environment); ``planner_kwargs['random_first_action']`` lowers the share to about 1/|A|."""
        totals = self.first_action_totals
        return totals["repeats"] / totals["rollouts"] if totals["rollouts"] else float("nan")

    @property
    def row_event_fractions(self) -> dict[str, float]:
        """
        The shares of injected imagined rows whose reward rounds to -1 or 1 and with ``done``, and the same shares
        among the recent real rows planning started from (averaged over rounds). A model that is right only where
        nothing happens feeds Q-learning fewer rewards and terminations than real play holds (NaN before the first round).
        """
        totals = self.row_event_totals
        return {
            f"{side}_{event}_fraction": totals[f"{side}_{event}"] / totals[side] if totals[side] else float("nan")
            for side in ("imagined", "recent")
            for event in ("rewarded", "terminal")
        }
