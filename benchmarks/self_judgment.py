"""
Which signal tells a sampled step that is right: the validator D, or the sampling model's own belief in its draw?
On a saved sampling model's own agent's play (``outcome_heads.play``), every outcome z of the model at every state
is a possible draw, weighted by its prior probability (as planning draws it); each is *right* when its frame (the
cells above 1/2) is exactly the real next frame. Each signal ranks the draws:

- ``validator``: D's logit that the frame is real (planning accepts on its probability, D > T);
- ``prior``: the prior's log-probability of z (how sure the model is which outcome happens);
- ``frame_confidence``: log p(drawn frame | z), the sum over cells of log max(p, 1 - p) (how sure the decoder is of
  every cell of the outcome's frame);
- ``least_sure_cell``: the log of the smallest max(p, 1 - p) over the frame's cells (a bound that does not grow
  with the frame's size: one threshold can serve every game; ``model_kwargs`` ``min_cell_confidence`` reads it);
- ``model_belief``: the sum of ``prior`` and ``frame_confidence``, the model's log-probability of its draw;
- ``validator_and_belief``: D's logit added to the model's belief.

Every signal is computed in float64 from logits, so saturated probabilities do not tie. Reported for each: the
prior-weighted ROC AUC against rightness (0.5: no better than chance, ties count one half), and the precision (share
right) of the draws it ranks highest when it accepts the same share as D does at the model's own threshold T, half
that share or a quarter of it. Beside them, what the rules accept as masks (``accepted``: share of the draws,
share of those right): D > T alone (``validator_alone``), the least sure cell at fixed levels (``LEAST_SURE_LEVELS``),
and both (``validator_and_sure``: DynaDQN's acceptance with ``min_cell_confidence``); and, for a draw restricted to
the outcomes a rule accepts (a redraw instead of a stop), the share of states that have such an outcome and the
chance that the restricted draw is right (``restricted_draw``). Exactness undercounts validity on every MinAtar
game (sticky actions everywhere; Asterix and Seaquest also spawn at random), for every signal alike.

    python benchmarks/self_judgment.py --model benchmarks/results/strong_minatar/models/SpaceInvaders__dyna_sampled__s2.zip
Writes benchmarks/results/self_judgment/{model file's stem}.json (or into --out); the table of them:
``python benchmarks/sampled_table.py --self-judgment``.
"""

import math
from pathlib import Path

import numpy as np
import torch as th
import torch.nn.functional as F
from outcome_heads import write_result
from validator_choice import outcome_logits, validated_play

from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import FrameValidator
from sb3_dyna.outcome_mixture import OutcomeMixture, least_sure_cell

RESULTS = Path(__file__).resolve().parent / "results" / "self_judgment"
LEAST_SURE_LEVELS = (0.6, 0.75, 0.9, 0.97, 0.99, 0.999)
SIGNALS = ("validator", "prior", "frame_confidence", "least_sure_cell", "model_belief", "validator_and_belief")


def weighted_auc(score: np.ndarray, right: np.ndarray, weight: np.ndarray) -> float:
    """
    ROC AUC of ``score`` for ``right``, each row counted ``weight`` times: the weighted chance that a right row
    scores above a wrong one, ties counting one half.

    :param score: ``(n,)`` the signal
    :param right: ``(n,)`` 1 for a right row, 0 for a wrong one
    :param weight: ``(n,)`` each row's weight (its prior probability)
    :return: the AUC, or NaN when every row is right or every row wrong
    """
    order = np.argsort(score, kind="stable")
    score, right, weight = score[order], right[order], weight[order]
    starts = np.flatnonzero(np.r_[True, score[1:] != score[:-1]])  # the first row of each group of equal scores
    positive = np.add.reduceat(weight * right, starts)
    negative = np.add.reduceat(weight * (1 - right), starts)
    if positive.sum() == 0 or negative.sum() == 0:
        return float("nan")
    below = np.cumsum(negative) - negative  # negative weight strictly below each group
    return float((positive * (below + negative / 2)).sum() / (positive.sum() * negative.sum()))


def precision_at(score: np.ndarray, right: np.ndarray, weight: np.ndarray, share: float) -> float:
    """
    The weighted share right of the highest-scored rows that together hold ``share`` of the weight; the group of
    equal scores the cut falls in counts with the fraction of its weight the cut takes (no order among ties).

    :param score: ``(n,)`` the signal
    :param right: ``(n,)`` 1 for a right row, 0 for a wrong one
    :param weight: ``(n,)`` each row's weight
    :param share: the share of the total weight accepted, in (0, 1]
    :return: the precision of the accepted weight
    """
    order = np.argsort(-score, kind="stable")
    score, right, weight = score[order], right[order], weight[order]
    starts = np.flatnonzero(np.r_[True, score[1:] != score[:-1]])
    group_weight = np.add.reduceat(weight, starts)
    group_right = np.add.reduceat(weight * right, starts)
    target = share * weight.sum()
    before = np.cumsum(group_weight) - group_weight  # the weight of the higher groups
    # the share of each group accepted (a group of no weight, prior mass that underflowed, adds nothing)
    taken = np.clip(np.divide(target - before, group_weight, out=np.zeros_like(group_weight), where=group_weight > 0), 0.0, 1.0)
    return float((taken * group_right).sum() / (taken * group_weight).sum())


def draw_signals(dynamics: OutcomeMixture, validator: FrameValidator, spec: FrameSpec, data: dict[str, th.Tensor]) -> dict[str, np.ndarray]:
    """
    Every outcome of every state as a possible draw, flattened row-major from ``(B, K)`` (state, then outcome).

    :param dynamics: the sampling model's network
    :param validator: its validator D
    :param spec: its frame layout
    :param data: ``outcome_heads.play``'s transitions
    :return: ``weight`` (the prior probability), ``right`` (the frame is the real next frame) and each of ``SIGNALS``
    """
    dynamics.eval()
    validator.eval()
    with th.no_grad():
        log_prior, logits = dynamics.outcome_frames(
            data["frames"].float(), data["previous_actions"], data["actions"], data["episode_steps"]
        )
        frames = logits > 0  # (B, K, C, H, W): each outcome's frame, as a draw emits it
        right = (frames == data["next_frames"].bool()[:, None]).flatten(2).all(2)
        d_logits = outcome_logits(validator, spec, data, frames).double()
        log_prior = log_prior.double()
        cell_confidence = -F.softplus(-logits.double().abs()).flatten(2)  # log max(p, 1 - p) of each cell
        frame_confidence = cell_confidence.sum(2)
    columns = {
        "weight": log_prior.exp(),
        "right": right.double(),
        "validator": d_logits,
        "prior": log_prior,
        "frame_confidence": frame_confidence,
        "least_sure_cell": least_sure_cell(logits.double()),  # what min_cell_confidence reads
        "model_belief": log_prior + frame_confidence,
        "validator_and_belief": d_logits + log_prior + frame_confidence,
    }
    return {name: column.flatten().cpu().numpy() for name, column in columns.items()}


def judge_signals(columns: dict[str, np.ndarray], threshold: float, n_outcomes: int) -> dict:
    """
    What each signal and each acceptance rule makes of the draws (see the module docstring).

    :param columns: ``draw_signals``' columns
    :param threshold: D's acceptance threshold T (a draw passes when its probability is above it)
    :param n_outcomes: K, the outcomes per state (the columns' row-major layout)
    :return: ``draws_right``, D's threshold and accepted share, each signal's ``auc`` and precisions, and the
        rules' ``accepted`` numbers (``validator_alone``, ``least_sure_cell.at_levels``, ``validator_and_sure``,
        ``restricted_draw``)
    """
    weight, right = columns["weight"], columns["right"]
    verdict = 1 / (1 + np.exp(-columns["validator"])) > threshold
    share = float((weight * verdict).sum() / weight.sum())
    numbers: dict = {
        "draws_right": round(float((weight * right).sum() / weight.sum()), 4),
        "validator_threshold": round(threshold, 4),
        "validator_accepts": round(share, 4),
    }
    for name in SIGNALS:
        numbers[name] = {
            "auc": round(weighted_auc(columns[name], right, weight), 4),
            "precision_at_validator_share": round(precision_at(columns[name], right, weight, share), 4),
            "precision_at_half_that": round(precision_at(columns[name], right, weight, share / 2), 4),
            "precision_at_a_quarter": round(precision_at(columns[name], right, weight, share / 4), 4),
        }

    def accepted(mask: np.ndarray) -> dict[str, float]:
        """A rule's share of the draws and the share of those right."""
        kept = (weight * mask).sum()
        precision = (weight * right * mask).sum() / kept if kept > 0 else float("nan")
        return {"accepts": round(float(kept / weight.sum()), 4), "precision": round(float(precision), 4)}

    def restricted(mask: np.ndarray) -> dict[str, float]:
        """Drawing z from the prior restricted to the outcomes in ``mask``: the share of states that have one, and
        the chance that such a draw is right (mean over those states)."""
        w, r, m = (a.reshape(-1, n_outcomes) for a in (weight, right, mask))
        kept = (w * m).sum(1)
        has = kept > 0
        precision = ((w * r * m).sum(1)[has] / kept[has]).mean() if has.any() else float("nan")
        return {"states": round(float(has.mean()), 4), "precision": round(float(precision), 4)}

    sure = {level: columns["least_sure_cell"] >= math.log(level) for level in LEAST_SURE_LEVELS}
    numbers["validator_alone"] = accepted(verdict)
    numbers["least_sure_cell"]["at_levels"] = {str(level): accepted(mask) for level, mask in sure.items()}
    # the validator's acceptance rule with model_kwargs min_cell_confidence = level: D > T and the model sure
    numbers["validator_and_sure"] = {str(level): accepted(verdict & mask) for level, mask in sure.items()}
    # the outcomes D accepts, alone and with the model sure of them: a redraw among them instead of a stop
    numbers["restricted_draw"] = {
        "validator": restricted(verdict),
        **{f"validator_and_sure_{level}": restricted(verdict & mask) for level, mask in sure.items()},
    }
    return numbers


def main() -> None:
    args, model, env_id, data = validated_play(__doc__, RESULTS)
    assert model.validator is not None
    dynamics = model.env_model.dynamics  # type: ignore[union-attr]
    columns = draw_signals(dynamics, model.validator, model.frame_spec, data)
    write_result(args, env_id, judge_signals(columns, model.acceptance_threshold, dynamics.n_outcomes))


if __name__ == "__main__":
    main()
