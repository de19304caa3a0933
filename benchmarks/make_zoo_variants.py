"""
Regenerate the baseline YAML files from the planning ones, so each baseline shares every setting with its method:
dqn.yml and rollout_dyna_dqn.yml from dyna_dqn.yml (the paper's protocol), dqn_strong.yml from dyna_dqn_strong.yml.
"""

from pathlib import Path

import yaml

CONFIGS = Path(__file__).resolve().parent.parent / "zoo_configs"
VARIANTS = {  # target -> (source, switch, title)
    "dqn.yml": ("dyna_dqn.yml", {"planning_horizon": 0}, "DQN baseline of the paper: dyna_dqn.yml with planning off (planning_horizon: 0)"),
    "rollout_dyna_dqn.yml": ("dyna_dqn.yml", {"use_validator": False}, "Rollout-Dyna-DQN (Holland et al. 2018): dyna_dqn.yml with the validator off"),
    "dqn_strong.yml": ("dyna_dqn_strong.yml", {"planning_horizon": 0}, "The strong DQN: dyna_dqn_strong.yml with planning off (planning_horizon: 0)"),
}

if __name__ == "__main__":
    for name, (source, update, title) in VARIANTS.items():
        entries = yaml.safe_load((CONFIGS / source).read_text())
        header = f"# {title}, same class, same settings.\n# Generated from {source} by benchmarks/make_zoo_variants.py; edit {source} and regenerate.\n"
        (CONFIGS / name).write_text(header + yaml.safe_dump({k: {**v, **update} for k, v in entries.items()}, sort_keys=False))
        print("wrote", CONFIGS / name)
