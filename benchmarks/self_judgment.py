"""
Which signal tells a sampled step that is right: the validator D, or the sampling model's own belief in its draw?
On a saved sampling model's own agent's play (``outcome_heads.play``), every outcome z of the model at every state
is a possible draw, weighted by its prior probability (as planning draws it); each is *right* when its frame (the
cells above 1/2) is exactly the real next frame. Each signal ranks the draws:

- ``validator``: D's probability that the frame is real (what planning accepts on, D > T);
- ``prior``: the prior's probability of z (how sure the model is which outcome happens);
- ``frame_confidence``: log p(drawn frame | z), the sum over cells of log max(p, 1 - p) (how sure the decoder is of
  every cell of the outcome's frame);
- ``least_sure_cell``: the smallest max(p, 1 - p) over the frame's cells (a bound that does not grow with the
  frame's size: one threshold can serve every game);
- ``model_belief``: the sum of ``prior`` and ``frame_confidence``, log p(z) + log p(frame | z), the model's log-probability of its draw;
- ``validator_and_belief``: D's log-odds added to the model's belief.

Reported for each: the prior-weighted ROC AUC against rightness (0.5: no better than chance), and the precision
(share right) of the draws it accepts when it accepts the same share as D does at the model's own threshold T, and
when it accepts half or a quarter of them, beside the share right of all draws; for ``least_sure_cell`` also the
share accepted and the precision at fixed thresholds (``LEAST_SURE_LEVELS``), alone and beside D > T
(``validator_and_sure``: DynaDQN's acceptance with ``model_kwargs`` ``min_cell_confidence``); and, for a draw
restricted to the outcomes a rule accepts (a redraw instead of a stop), the share of states that have such an
outcome and the chance that the restricted draw is right (``restricted_draw``). Exactness undercounts validity only where the game draws random numbers
(SpaceInvaders: the sticky action's other outcome), for every signal alike.

    python benchmarks/self_judgment.py --model benchmarks/results/strong_minatar/models/SpaceInvaders__dyna_sampled__s2.zip
Writes benchmarks/results/self_judgment/{model file's stem}.json (or into --out).
"""

from pathlib import Path

import numpy as np
import torch as th
from outcome_heads import write_result
from validator_choice import outcome_scores, validated_play

from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import FrameValidator
from sb3_dyna.sampled_model import OutcomeMixture

RESULTS = Path(__file__).resolve().parent / "results" / "self_judgment"
LEAST_SURE_LEVELS = (0.6, 0.75, 0.9, 0.97, 0.99)


def weighted_auc(score: np.ndarray, right: np.ndarray, weight: np.ndarray) -> float:
    """ROC AUC of ``score`` for ``right`` with each row counted ``weight`` times; tied scores count one half."""
    order = np.argsort(score, kind="stable")
    score, right, weight = score[order], right[order], weight[order]
    starts = np.flatnonzero(np.r_[True, score[1:] != score[:-1]])  # the first row of each group of equal scores
    positive = np.add.reduceat(weight * right, starts)
    negative = np.add.reduceat(weight * (1 - right), starts)
    below = np.cumsum(negative) - negative  # negative weight strictly below each group
    return float((positive * (below + negative / 2)).sum() / (positive.sum() * negative.sum()))


def precision_at(score: np.ndarray, right: np.ndarray, weight: np.ndarray, share: float) -> float:
    """The weighted share right of the highest-scored draws that together hold ``share`` of the weight."""
    order = np.argsort(-score, kind="stable")
    w, r = weight[order], right[order]
    kept = np.cumsum(w) <= share * w.sum() + 1e-12
    kept[0] = True
    return float((w[kept] * r[kept]).sum() / w[kept].sum())


def draw_signals(dynamics: OutcomeMixture, validator: FrameValidator, spec: FrameSpec, data: dict[str, th.Tensor]) -> dict[str, np.ndarray]:
    """Per (state, outcome), flattened: the prior weight, whether the outcome's frame is the real one, and each signal."""
    dynamics.eval()
    validator.eval()
    with th.no_grad():
        log_prior, logits = dynamics.outcome_frames(
            data["frames"].float(), data["previous_actions"], data["actions"], data["episode_steps"]
        )
        frames = logits > 0  # (B, K, C, H, W): each outcome's frame, as a draw emits it
        right = (frames == data["next_frames"].bool()[:, None]).flatten(2).all(2)
        cell_confidence = -th.nn.functional.softplus(-logits.abs()).flatten(2)  # log max(p, 1 - p) of each cell
        frame_confidence = cell_confidence.sum(2)
        scores = outcome_scores(validator, spec, data, frames)
    columns = {
        "weight": log_prior.exp(),
        "right": right.float(),
        "validator": scores,
        "prior": log_prior,
        "frame_confidence": frame_confidence,
        "least_sure_cell": cell_confidence.amin(2).exp(),
        "model_belief": log_prior + frame_confidence,
        "validator_and_belief": th.logit(scores.double(), eps=1e-6) + log_prior + frame_confidence,
    }
    return {name: column.flatten().double().numpy() for name, column in columns.items()}


def judge_signals(columns: dict[str, np.ndarray], threshold: float, n_outcomes: int) -> dict:
    """Each signal's weighted AUC and its precision at D's acceptance share at ``threshold``, and at 1/2 and 1/4 of
    it; and what a draw restricted to the accepted outcomes would give (``restricted_draw``)."""
    weight, right = columns["weight"], columns["right"]
    share = float((weight * (columns["validator"] > threshold)).sum() / weight.sum())
    numbers: dict = {
        "draws_right": round(float((weight * right).sum() / weight.sum()), 4),
        "validator_threshold": round(threshold, 4),
        "validator_accepts": round(share, 4),
    }
    for name in ("validator", "prior", "frame_confidence", "least_sure_cell", "model_belief", "validator_and_belief"):
        numbers[name] = {
            "auc": round(weighted_auc(columns[name], right, weight), 4),
            "precision_at_validator_share": round(precision_at(columns[name], right, weight, share), 4),
            "precision_at_half_that": round(precision_at(columns[name], right, weight, share / 2), 4),
            "precision_at_a_quarter": round(precision_at(columns[name], right, weight, share / 4), 4),
        }
    least, verdict = columns["least_sure_cell"], columns["validator"] > threshold

    def accepted(mask: np.ndarray) -> dict[str, float]:
        kept = (weight * mask).sum()
        return {
            "accepts": round(float(kept / weight.sum()), 4),
            "precision": round(float((weight * right * mask).sum() / max(kept, 1e-12)), 4),
        }

    numbers["least_sure_cell"]["at_levels"] = {str(level): accepted(least >= level) for level in LEAST_SURE_LEVELS}
    # the validator's acceptance rule with model_kwargs min_cell_confidence = level: D > T and the model sure
    numbers["validator_and_sure"] = {str(level): accepted(verdict & (least >= level)) for level in LEAST_SURE_LEVELS}

    def restricted(mask: np.ndarray) -> dict[str, float]:
        """Drawing z from the prior restricted to the outcomes in ``mask``: the share of states that have one, and
        the probability that such a draw is right (mean over those states)."""
        w, r, m = (a.reshape(-1, n_outcomes) for a in (weight, right, mask))
        kept = (w * m).sum(1)
        has = kept > 0
        right_share = (w * r * m).sum(1)[has] / kept[has]
        return {"states": round(float(has.mean()), 4), "precision": round(float(right_share.mean()), 4) if has.any() else float("nan")}

    # the outcomes D accepts, alone and with the model sure of them: a redraw among them instead of a stop
    numbers["restricted_draw"] = {
        "validator": restricted(verdict),
        **{f"validator_and_sure_{level}": restricted(verdict & (least >= level)) for level in LEAST_SURE_LEVELS},
    }
    return numbers


def main() -> None:
    args, model, env_id, data = validated_play(__doc__, RESULTS)
    assert model.validator is not None
    columns = draw_signals(model.env_model.dynamics, model.validator, model.frame_spec, data)  # type: ignore[union-attr]
    n_outcomes = model.env_model.dynamics.n_outcomes  # type: ignore[union-attr]
    write_result(args, env_id, judge_signals(columns, model.acceptance_threshold, n_outcomes))


if __name__ == "__main__":
    main()
