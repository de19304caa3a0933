"""
Acceptance rules (``sb3_dyna.interfaces.AcceptanceRule``): which imagined steps reach the replay buffer. A rollout
ends at the first step its rule rejects.

- ``ValidatorAcceptance``: the validator's verdict, D > T (T fixed, the paper, or calibrated on held-out real frames),
  and a step the model vouches for (``SimulatedStep.sure``: the paper's model sure of the outcome,
  ``model_kwargs['outcome_margin']``; the sampling model sure of every cell, ``model_kwargs['min_cell_confidence']``);
  without a validator every frame passes its verdict (Rollout-Dyna-DQN), and the model's word alone decides;
- ``AcceptAll``: every step, the model's doubts included;
- ``GroundTruthAcceptance``: a perfect validator, from the emulator stepping beside the model.
"""

import torch as th

from sb3_dyna.interfaces import AcceptanceRule, JudgedStep


class ValidatorAcceptance(AcceptanceRule):
    """The paper's rule: accept while D judges the frame real (score > T) and the model vouches for the step."""

    def accept(self, judged: JudgedStep) -> th.Tensor:
        return judged.verdict & judged.step.sure


class AcceptAll(AcceptanceRule):
    """Every imagined step is accepted: rollouts run to K or to a predicted termination."""

    def accept(self, judged: JudgedStep) -> th.Tensor:
        return th.ones_like(judged.step.sure)


class GroundTruthAcceptance(AcceptanceRule):
    """
    Accept a learned step while its frame, and every earlier one of its rollout, is the emulator's.

    :param mode: ``"frame"`` judges the frame only (the model's outcome margin still applies); ``"transition"`` also
        asks that the reward round to the true clipped reward and the termination be the emulator's
    """

    needs_ground_truth = True

    def __init__(self, mode: str = "frame") -> None:
        if mode not in ("frame", "transition"):
            raise ValueError(f"GroundTruthAcceptance(mode={mode!r}): use 'frame' or 'transition'")
        self.mode = mode

    def accept(self, judged: JudgedStep) -> th.Tensor:
        assert judged.correct is not None and judged.true_reward is not None and judged.true_terminated is not None
        if self.mode == "frame":
            return judged.correct & judged.step.sure
        reward_ok = (judged.step.reward - judged.true_reward.clamp(-1.0, 1.0)).abs() < 0.5
        return judged.correct & reward_ok & (judged.step.terminated == judged.true_terminated)


def ground_truth_mode(setting: bool | str) -> str | None:
    """The rule a ``ground_truth_acceptance`` setting names: None (the validator decides), "frame" or "transition"."""
    if isinstance(setting, bool) or type(setting).__name__ == "bool_":
        return "frame" if setting else None
    if setting in ("frame", "transition"):
        return setting  # type: ignore[return-value]
    raise ValueError(f"ground_truth_acceptance={setting!r} must be False, 'frame' (True) or 'transition'")


def default_acceptance(ground_truth_acceptance: bool | str) -> AcceptanceRule:
    """The rule DynaDQN's switches name: ground truth where asked for, else the validator's verdict."""
    mode = ground_truth_mode(ground_truth_acceptance)
    return ValidatorAcceptance() if mode is None else GroundTruthAcceptance(mode)
