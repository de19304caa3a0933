"""
Can the validator pick the real outcome where the prior does not? On a saved sampling model's own agent's play
(``outcome_heads.play``), every one of the model's outcomes (its frame: the cells above 1/2) is scored by the
model's validator D; per kind of step (rewarded, terminal, other) this reports the probability that a step drawn

- ``prior``: as planning draws it (z from the prior),
- ``reweighted``: with the prior reweighted by D's odds, ``prior(z) D / (1 - D)`` (a discriminator's density-ratio
  correction of its generator, as in discriminator rejection sampling, Azadi et al. 2019),
- ``best``: the outcome D scores highest,

has exactly the real next frame (the steps that matter, collisions, are nearly deterministic: exactness there is
validity), and how often some outcome has it at all.

    python benchmarks/validator_choice.py --model benchmarks/results/strong_minatar/models/Asterix__dyna_sampled_head_reset__s2.zip
Writes benchmarks/results/validator_choice/{model file's stem}.json (or into --out).
"""

import argparse
from pathlib import Path

import torch as th
from outcome_heads import load_sampling_model, play, play_arguments, write_result

from sb3_dyna import DynaDQN
from sb3_dyna.frames import FrameSpec
from sb3_dyna.interfaces import FrameValidator
from sb3_dyna.outcome_mixture import OutcomeMixture

RESULTS = Path(__file__).resolve().parent / "results" / "validator_choice"
CHUNK = 4096  # rows per validator call


def outcome_logits(validator: FrameValidator, spec: FrameSpec, data: dict[str, th.Tensor], frames: th.Tensor) -> th.Tensor:
    """
    D's logit that each outcome's frame is the real next frame (its probability is their sigmoid; the logits do not
    saturate, so a ranking on them has no ties where the probabilities round to 1).

    :param validator: the model's validator D
    :param spec: the model's frame layout (the context D reads from the newest frame)
    :param data: ``outcome_heads.play``'s transitions
    :param frames: ``(B, K, C, H, W)`` each state's K outcome frames
    :return: ``(B, K)`` logits
    """
    batch, k = frames.shape[:2]
    newest = data["frames"][:, -1]  # storage form, as the planner's states
    context, actions = spec.context(newest).repeat_interleave(k, 0), data["actions"].repeat_interleave(k, 0)
    candidates = frames.flatten(0, 1).to(newest.dtype)
    return th.cat(
        [validator(context[i : i + CHUNK], candidates[i : i + CHUNK], actions[i : i + CHUNK]) for i in range(0, batch * k, CHUNK)]
    ).view(batch, k)


def validated_play(description: str | None, results: Path) -> tuple[argparse.Namespace, DynaDQN, str, dict[str, th.Tensor]]:
    """
    A probe's options parsed (``outcome_heads.play_arguments``), its ``--model`` loaded, and that model's agent's play.
    A model without a validator, or one that draws the event first (its outcomes are the event's), is refused.

    :param description: the probe's help text
    :param results: the default ``--out`` folder
    :return: the options, the model, its environment id and ``outcome_heads.play``'s transitions
    """
    parser = play_arguments(description, results)
    args = parser.parse_args()
    model, env_id = load_sampling_model(args, parser)
    if model.validator is None:
        parser.error(f"--model {args.model}: it plans without a validator (use_validator=False)")
    if model.env_model.dynamics.event_first:  # type: ignore[union-attr]
        parser.error(f"--model {args.model}: its model draws the event first (event_first): its outcomes are each event's")
    return args, model, env_id, play(model, env_id, args.steps, args.epsilon, args.seed)


def judge_outcomes(dynamics: OutcomeMixture, validator: FrameValidator, spec: FrameSpec, data: dict[str, th.Tensor]) -> dict:
    """
    Per kind of step (rewarded, terminal, other): how often some outcome's frame is the real next frame, and the
    probability that a draw is the real frame from the prior, from the prior reweighted by D's odds, and from D's
    best outcome; D's mean score of the real outcomes and of the others.

    :param data: ``outcome_heads.play``'s transitions
    """
    dynamics.eval()
    validator.eval()
    kinds = {"rewarded": data["rewards"] != 0, "terminal": data["terminated"]}
    kinds["other"] = ~(kinds["rewarded"] | kinds["terminal"])
    numbers: dict = {"transitions": len(data["rewards"])}
    with th.no_grad():
        log_prior, logits = dynamics.outcome_frames(
            data["frames"].float(), data["previous_actions"], data["actions"], data["episode_steps"]
        )
        frames = logits > 0  # (B, K, C, H, W): each outcome's frame, as a draw emits it
        is_real = (frames == data["next_frames"].bool()[:, None]).flatten(2).all(2).float()  # (B, K)
        scores = outcome_logits(validator, spec, data, frames).sigmoid()
        clamped = scores.clamp(1e-6, 1 - 1e-6)
        reweighted = (log_prior + (clamped / (1 - clamped)).log()).softmax(1)
        best = scores.argmax(1)
    for name, rows in kinds.items():
        if not rows.any():
            continue
        real, others = is_real[rows], 1 - is_real[rows]
        numbers[name] = {
            "steps": int(rows.sum()),
            "some_outcome_real": round(real.amax(1).mean().item(), 4),
            "prior": round((log_prior[rows].exp() * real).sum(1).mean().item(), 4),
            "reweighted": round((reweighted[rows] * real).sum(1).mean().item(), 4),
            "best": round(real.gather(1, best[rows, None]).mean().item(), 4),
            "real_outcomes_score": round((scores[rows] * real).sum().item() / max(real.sum().item(), 1), 4),
            "other_outcomes_score": round((scores[rows] * others).sum().item() / max(others.sum().item(), 1), 4),
        }
    return numbers


def main() -> None:
    args, model, env_id, data = validated_play(__doc__, RESULTS)
    assert model.validator is not None
    numbers = judge_outcomes(model.env_model.dynamics, model.validator, model.frame_spec, data)  # type: ignore[union-attr]
    write_result(args, env_id, numbers)


if __name__ == "__main__":
    main()
