"""
The zoo configs derived from the two written by hand, so each variant shares every other setting with its source:
``dqn.yml`` and ``rollout_dyna_dqn.yml`` from ``dyna_dqn.yml`` (the paper's protocol), ``dqn_strong.yml`` from
``dyna_dqn_strong.yml``, ``dyna_dqn_tuned.yml`` (MinAtar only, where it was tuned) from ``dyna_dqn_strong.yml``
with the tuned settings, and ``dyna_dqn_sampled.yml`` (MinAtar) from ``dyna_dqn_strong.yml`` with the sampling
world model. The configs are the single source of the settings the benchmarks run; this is the one
command that writes the derived ones (``--check`` fails when one is stale, as the test suite does):

    python -m sb3_dyna.zoo_variants [--check]
"""

import argparse
import sys
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from sb3_dyna.settings import merged

CONFIGS = Path(__file__).resolve().parent / "zoo_configs"


class Variant(NamedTuple):
    """A derived config: ``source``'s entries whose id starts with ``keep``, each with ``update`` over it."""

    source: str
    update: dict[str, Any]
    title: str
    keep: str = ""


# Dyna-Validator as tuned on MinAtar Breakout with the strong DQN's budget (benchmarks/results/tuning/
# Breakout__dvs_x4_sure_lr4_1step.md: the grid method dvs_x4_sure_lr4_1step with the study's adopted best trial,
# planning_horizon, validator_real_quantile and planning_freq, over it; tests/test_benchmarks.py checks both)
TUNED = {
    "planning_freq": 250,
    "imagined_train_freq": 4,
    "validator_acceptance": "calibrated",
    "planning_horizon": 5,
    "model_kwargs": {"predict_termination": True, "round_reward": True, "termination_weight": 10.0, "outcome_margin": 0.2},
    "model_training_kwargs": {"learning_rate": 0.0001, "curriculum": [1], "curriculum_switch": [], "batch_size": 32},
    "validator_training_kwargs": {"real_quantile": 0.1858095438689481},
}
# the sampling world model (SampledWorldModel) at the ceiling's working point (dyna_emulator_x4's budget: planning
# every 250 real steps, one extra Q-update per 4 imagined transitions), 5-step rollouts, trained on 1-step
# predictions at 1e-3 (the offline screen's rate: benchmarks/results/studies/sampled_model.md), 25 updates every 500
# real steps, the calibrated acceptance rule
SAMPLED = {
    "planning_freq": 250,
    "imagined_train_freq": 4,
    "planning_horizon": 5,
    "model_class": "sampled",
    "validator_acceptance": "calibrated",
    "model_training_kwargs": {
        "train_freq": 500,
        "gradient_steps": 25,
        "learning_rate": 0.001,
        "curriculum": [1],
        "curriculum_switch": [],
        "batch_size": 32,
    },
}
VARIANTS = {
    "dqn.yml": Variant(
        "dyna_dqn.yml", {"planning_horizon": 0}, "DQN baseline of the paper: dyna_dqn.yml with planning off (planning_horizon: 0)"
    ),
    "rollout_dyna_dqn.yml": Variant(
        "dyna_dqn.yml", {"use_validator": False}, "Rollout-Dyna-DQN (Holland et al. 2018): dyna_dqn.yml with the validator off"
    ),
    "dqn_strong.yml": Variant(
        "dyna_dqn_strong.yml",
        {"planning_horizon": 0},
        "The strong DQN: dyna_dqn_strong.yml with planning off (planning_horizon: 0)",
    ),
    "dyna_dqn_tuned.yml": Variant(
        "dyna_dqn_strong.yml",
        TUNED,
        "Dyna-Validator tuned on MinAtar Breakout at the strong protocol (the grid's "
        "dyna_validator_tuned; benchmarks/results/tuning/Breakout__dvs_x4_sure_lr4_1step.md): dyna_dqn_strong.yml with its settings",
        "MinAtar/",
    ),
    "dyna_dqn_sampled.yml": Variant(
        "dyna_dqn_strong.yml",
        SAMPLED,
        "Dyna-Validator with the sampling world model (model_class: sampled) at the x4 ceiling's planning budget, "
        "MinAtar only: dyna_dqn_strong.yml with its settings",
        "MinAtar/",
    ),
}


class _NoAliases(yaml.SafeDumper):
    """Writes every entry out in full: a derived file is read entry by entry, not through anchors."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def variant_text(name: str) -> str:
    """The text of the derived config ``name``, made from its committed source."""
    source, update, title, keep = VARIANTS[name]
    entries = yaml.safe_load((CONFIGS / source).read_text())
    header = (
        f"# {title}, same class, same settings otherwise.\n"
        f"# Generated from {source} by python -m sb3_dyna.zoo_variants; edit {source} and regenerate.\n"
    )
    return header + yaml.dump({k: merged(v, update) for k, v in entries.items() if k.startswith(keep)}, Dumper=_NoAliases, sort_keys=False)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 when one is stale")
    args = parser.parse_args(argv)
    stale = []
    for name in VARIANTS:
        path, text = CONFIGS / name, variant_text(name)
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
            print("wrote", path)
    if stale:
        sys.exit(f"stale derived zoo configs: {stale}; run python -m sb3_dyna.zoo_variants")


if __name__ == "__main__":
    main()
