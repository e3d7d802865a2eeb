site_name: coop-envs
site_description: Gymnasium + MuJoCo environments for cooperative manipulation, the thesis's cascade impedance controller, and residual RL
docs_dir: docs
site_dir: site
exclude_docs: |
  _hooks/
  allocator_study/study.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.suggest
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
hooks:
  - docs/_hooks/generated_tables.py
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2
            extensions:
              - docs/_hooks/griffe_mount.py:MountSubpackages
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Installation: install.md
  - Environments:
      - CoopImpedance-v1: envs/CoopImpedance-v0.md
      - CoopImpedanceResidual-v2: envs/CoopImpedanceResidual-v0.md
      - Versioning: versioning.md
  - Scenarios and the thesis:
      - Scenarios: scenarios.md
      - Thesis reproductions: thesis_outcomes.md
  - Controllers:
      - The cascade and the baselines: controllers.md
      - The robust base: robust_base.md
      - Null-space posture control: nullspace.md
  - Residual RL:
      - Residual RL: residual_rl.md
      - Evaluation statistics: statistics.md
      - The oracle (upper bound): oracle.md
      - Datasets (Minari): datasets.md
      - rl-zoo3: zoo.md
  - N arms and the allocator:
      - N arms: n_arms.md
      - Allocator study: allocator_study.md
      - The report's open question: open_question.md
  - Panda and UR5: robots.md
  - Sweeps on Ray: sweeps.md
  - Benchmarks: benchmarks.md
  - Experiments: experiments.md
  - API reference:
      - Environments (coop_envs): api/coop_envs.md
      - Baselines (coop_envs.baselines): api/baselines.md
      - Agents (coop_envs.agents): api/agents.md
  - Changelog: changelog.md
