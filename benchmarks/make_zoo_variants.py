"""
Regenerate the YAML files derived from the planning ones, so each variant shares every other setting with its
source: dqn.yml and rollout_dyna_dqn.yml from dyna_dqn.yml (the paper's protocol), dqn_strong.yml from
dyna_dqn_strong.yml, and dyna_dqn_tuned.yml (MinAtar only, where it was tuned) from dyna_dqn_strong.yml with the
grid method dyna_validator_tuned's switches, less the benchmark's emulator logging.
"""

from pathlib import Path

import yaml
from sample_efficiency import SWITCHES

CONFIGS = Path(__file__).resolve().parent.parent / "zoo_configs"
# what the grid adds for its tables only: ground-truth precision/recall needs an emulator copy of every start state
BENCHMARK_ONLY = ("ground_truth_metrics",)
TUNED = {k: v for k, v in SWITCHES["dyna_validator_tuned"].items() if k not in BENCHMARK_ONLY}
VARIANTS = {  # target -> (source, switch, title, the entries it keeps: a prefix of their names)
    "dqn.yml": (
        "dyna_dqn.yml",
        {"planning_horizon": 0},
        "DQN baseline of the paper: dyna_dqn.yml with planning off (planning_horizon: 0)",
        "",
    ),
    "rollout_dyna_dqn.yml": (
        "dyna_dqn.yml",
        {"use_validator": False},
        "Rollout-Dyna-DQN (Holland et al. 2018): dyna_dqn.yml with the validator off",
        "",
    ),
    "dqn_strong.yml": (
        "dyna_dqn_strong.yml",
        {"planning_horizon": 0},
        "The strong DQN: dyna_dqn_strong.yml with planning off (planning_horizon: 0)",
        "",
    ),
    "dyna_dqn_tuned.yml": (
        "dyna_dqn_strong.yml",
        TUNED,
        "Dyna-Validator tuned on MinAtar Breakout at the strong protocol (the grid's "
        "dyna_validator_tuned; benchmarks/results/tuning/Breakout__dvs_x4_sure_lr4_1step.md): dyna_dqn_strong.yml with its settings",
        "MinAtar/",
    ),
}

if __name__ == "__main__":
    for name, (source, update, title, keep) in VARIANTS.items():
        entries = yaml.safe_load((CONFIGS / source).read_text())
        header = f"# {title}, same class, same settings otherwise.\n# Generated from {source} by benchmarks/make_zoo_variants.py; edit {source} and regenerate.\n"
        variant = {k: {**v, **update} for k, v in entries.items() if k.startswith(keep)}
        (CONFIGS / name).write_text(header + yaml.safe_dump(variant, sort_keys=False))
        print("wrote", CONFIGS / name)
