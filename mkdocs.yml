site_name: slung-env
site_description: >-
  Reference simulator and RL environments for n quadrotors carrying one payload
  (PettingZoo, Gymnasium, batched vector envs for Stable-Baselines3).
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

# The task pages' tables are generated from the code at build time (tools/gen_tables.py).
hooks:
  - tools/gen_tables.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]            # static analysis (griffe): nothing is imported
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Tasks:
      - hover: tasks/hover.md
      - track: tasks/track.md
      - engine_out: tasks/engine_out.md
  - Environments:
      - PettingZoo and Gymnasium: envs.md
      - Vector envs: vector.md
      - Architecture and extending: architecture.md
  - Physics and its verification: physics.md
  - Cables that go slack: cables.md
  - Design:
      - Sizing a swarm: sizing.md
      - Tilted links: tilted_links.md
      - The engine-out LP: engine_out_lp.md
  - Realism: realism.md
  - Training and MARL:
      - Training PPO: training.md
      - Multi-agent (MAPPO, TorchRL, RLlib): marl.md
      - Geometric controller: geometric.md
  - Benchmarks: benchmarks.md
  - API reference:
      - slung_env: api/slung_env.md
      - Physics: api/physics.md
      - Configuration and fields: api/config.md
      - Tasks and action maps: api/tasks.md
      - Environments: api/envs.md
      - Design: api/design.md
      - Realism: api/realism.md
      - Agents and training: api/agents.md
