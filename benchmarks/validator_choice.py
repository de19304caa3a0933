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
import json
from pathlib import Path

import torch as th
from machine import provenance
from outcome_heads import play

from sb3_dyna import DynaDQN
from sb3_dyna.sampled_model import SampledWorldModel

RESULTS = Path(__file__).resolve().parent / "results" / "validator_choice"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="a DynaDQN zip with model_class=sampled and a validator, on MinAtar")
    parser.add_argument("--env", default=None, help="default: MinAtar/<the zip's game>-v1 (the grid's names, Game__method__sS.zip)")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--epsilon", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    th.set_num_threads(1)
    model = DynaDQN.load(args.model, device="cpu")
    if not isinstance(model.env_model, SampledWorldModel) or model.validator is None:
        parser.error(f"--model {args.model}: needs a SampledWorldModel and a validator")
    dynamics, validator, spec = model.env_model.dynamics, model.validator, model.frame_spec
    env_id = args.env or f"MinAtar/{Path(args.model).stem.split('__')[0]}-v1"
    data = play(model, env_id, args.steps, args.epsilon, args.seed)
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
        real = frames == data["next_frames"].bool()[:, None]
        is_real = real.flatten(2).all(2).float()  # (B, K)
        batch, k = frames.shape[:2]
        newest = data["frames"][:, -1]  # storage form, as the planner's states
        context = spec.context(newest).repeat_interleave(k, 0)
        actions = data["actions"].repeat_interleave(k, 0)
        scores = th.cat(
            [
                validator.probability(context[i : i + 4096], frames.flatten(0, 1)[i : i + 4096].to(newest.dtype), actions[i : i + 4096])
                for i in range(0, batch * k, 4096)
            ]
        ).view(batch, k)
        odds = (scores.clamp(1e-6, 1 - 1e-6) / (1 - scores.clamp(1e-6, 1 - 1e-6))).log()
        reweighted = (log_prior + odds).softmax(1)
        best = scores.argmax(1)
    for name, rows in kinds.items():
        if not rows.any():
            continue
        numbers[name] = {
            "steps": int(rows.sum()),
            "some_outcome_real": round(is_real[rows].amax(1).mean().item(), 4),
            "prior": round((log_prior.exp() * is_real)[rows].sum(1).mean().item(), 4),
            "reweighted": round((reweighted * is_real)[rows].sum(1).mean().item(), 4),
            "best": round(is_real[rows].gather(1, best[rows, None]).mean().item(), 4),
            # D's mean score of the outcomes with the real frame (where some has it) and of the others
            "real_outcomes_score": round((scores * is_real)[rows].sum().item() / max(is_real[rows].sum().item(), 1), 4),
            "other_outcomes_score": round((scores * (1 - is_real))[rows].sum().item() / max((1 - is_real)[rows].sum().item(), 1), 4),
        }
    result = {"model": args.model, "env_id": env_id, "settings": vars(args), "numbers": numbers, **provenance()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{Path(args.model).stem}.json"
    path.write_text(json.dumps(result, indent=1))
    print(json.dumps(numbers, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
