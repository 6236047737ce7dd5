# The documentation site: `make docs` (mkdocs build --strict: any warning fails) writes site/;
# `.venv/bin/mkdocs serve` serves it while you edit. The reference pages are generated from the code
# by docs/hooks/generated.py (the CLI from argparse, the config schema from the pydantic models).
site_name: pixelpilot
site_description: Deep Q-learning agents that control real systems from camera pixels
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
hooks:
  - docs/hooks/generated.py
exclude_docs: |
  hooks/
  *.py
  *.yaml
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Tasks:
      - CartPole: tasks/cartpole.md
      - Illumination (paper 000): tasks/illumination.md
      - Navigation with dreams (paper 001): tasks/navigation.md
      - Active shooting (paper 002): tasks/active-shooting.md
      - Driving under attack (paper 004): tasks/driving.md
      - Detector-guided robot (paper 003): tasks/robot.md
      - Atari (ale-py, EnvPool): tasks/atari.md
  - Concepts:
      - Tasks, one protocol: concepts/tasks.md
      - Configs: concepts/configs.md
      - Runs and folders: concepts/runs.md
      - The learners: concepts/learners.md
      - The training loops: training-loops.md
      - Attacks and defenses: concepts/attacks.md
      - Sweeps and Ray: concepts/sweeps.md
      - Export and serve: concepts/export.md
      - "Driving a rig: DALI and MAVLink": rigs.md
      - Episode videos: videos.md
      - "Dreams: a world model the DQN trains in": dreams.md
      - Worlds, names and layout: concepts/layout.md
      - Determinism: determinism.md
      - Runs you can trust: trust.md
  - Headline figures: figures.md
  - Reference:
      - Command line: reference/cli.md
      - Config schema: reference/config.md
      - World settings: reference/worlds.md
  - Experiments:
      - Illumination: experiments/illumination.md
      - Navigation: experiments/navigation.md
      - Active shooting (drone): experiments/active-shooting.md
      - Driving: experiments/driving.md
      - Robot: experiments/robot.md
      - Atari: experiments/atari.md
      - Learners and general: experiments/learners.md
