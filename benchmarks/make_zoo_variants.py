"""Regenerate zoo_configs/dqn.yml and rollout_dyna_dqn.yml from dyna_dqn.yml, so the three methods share every setting."""

from pathlib import Path

import yaml

CONFIGS = Path(__file__).resolve().parent.parent / "zoo_configs"
VARIANTS = {
    "dqn.yml": ({"planning_horizon": 0}, "DQN baseline of the paper: dyna_dqn.yml with planning off (planning_horizon: 0)"),
    "rollout_dyna_dqn.yml": ({"use_validator": False}, "Rollout-Dyna-DQN (Holland et al. 2018): dyna_dqn.yml with the validator off"),
}

if __name__ == "__main__":
    entries = yaml.safe_load((CONFIGS / "dyna_dqn.yml").read_text())
    for name, (update, title) in VARIANTS.items():
        header = f"# {title}, same class, same settings.\n# Generated from dyna_dqn.yml by benchmarks/make_zoo_variants.py; edit dyna_dqn.yml and regenerate.\n"
        (CONFIGS / name).write_text(header + yaml.safe_dump({k: {**v, **update} for k, v in entries.items()}, sort_keys=False))
        print("wrote", CONFIGS / name)
