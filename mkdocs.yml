site_name: sb3-dyna
site_description: Dyna-Validator, model-based planning with a validated learned model, for Stable-Baselines3 DQN
docs_dir: docs
site_dir: site
theme:
  name: material
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - One training step: step-loop.md
  - Settings: settings.md
  - Logged metrics: metrics.md
  - Emulator ceiling and ground truth: ceiling.md
  - RL Zoo and Optuna: zoo-optuna.md
  - Extending: extending.md
  - A world model that samples: sampled-model.md
  - Results: results.md
  - Benchmark methods: methods.md
  - Grids on more than one core: grids.md
  - Guarantees: guarantees.md
  - Migrating from flat keywords: migration.md
exclude_docs: |
  generate.py
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    # links into the repository outside docs/ (benchmarks/results, examples) are not pages of the site
    not_found: info
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
