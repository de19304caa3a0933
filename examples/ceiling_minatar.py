"""
What could planning buy here, and where is it lost? The three rungs on MinAtar Breakout at the strong DQN protocol:
the strong DQN, planning with the real emulator (the ceiling), the learned model with a perfect validator (ground
truth), and Dyna-Validator with its validator judged against the emulator.

    python examples/ceiling_minatar.py --timesteps 100000      # about 15-40 CPU minutes per method
"""

import argparse
from pathlib import Path

import yaml
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.settings import grouped
from sb3_dyna.zoo import ZOO_KEYS

ENV_ID = "MinAtar/Breakout-v1"
RUNGS = {
    "strong DQN": {"planning_horizon": 0},
    "ceiling (emulator)": {"planning_model": "emulator"},
    "learned model, perfect validator": {"ground_truth_acceptance": True, "use_validator": False},
    "Dyna-Validator": {"ground_truth_metrics": True},
}

if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = Path(__file__).resolve().parent.parent / "zoo_configs" / "dyna_dqn_strong.yml"
    settings = {k: v for k, v in yaml.safe_load(config.read_text())[ENV_ID].items() if k not in ZOO_KEYS}
    for name, switches in RUNGS.items():
        model = DynaDQN("MinAtarPolicy", make_minatar_env(ENV_ID, seed=args.seed), seed=args.seed, **grouped({**settings, **switches}))
        model.learn(args.timesteps)
        score, _ = evaluate_policy(model, make_minatar_env(ENV_ID, seed=10_000 + args.seed), n_eval_episodes=10)
        line = f"{name}: return {score:.2f}, Q-updates {model._n_updates}"
        if model.planning_enabled:
            line += f", imagined transitions {model.n_imagined}"
        if model.planning_enabled and model.ground_truth_metrics:
            truth = model.diagnostics.validator_truth_totals
            line += f", validator precision {truth['precision']:.2f} recall {truth['recall']:.2f} over {truth['judged']} frames"
        print(line, flush=True)
