site_name: graphirl_envs
site_description: Gymnasium environments and learned graph rewards for Graph Inverse Reinforcement Learning (GraphIRL)
docs_dir: docs
site_dir: site
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  scripts/
  hooks/
hooks:
  - docs/hooks/bench_images.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

nav:
  - Home: index.md
  - Environments:
      - xArm7 tasks: envs/xarm.md
      - xArm notes: envs-xarm-notes.md
      - SweepToTop: envs/sweep.md
      - Goal-conditioned envs: goal-envs.md
  - Demonstrations: demonstrations.md
  - Learned rewards: rewards.md
  - Image reward baselines: image-rewards.md
  - RL training (SAC): rl-training.md
  - Other RL libraries: rl-libraries.md
  - Experiment grid: grid.md
  - Experiments: experiments.md
  - Benchmarks:
      - Speed tables: benchmarks.md
      - Wrapper benchmark: benchmarks-wrapper.md
  - API reference:
      - Environments: api/envs.md
      - Experts: api/experts.md
      - Wrappers: api/wrappers.md
      - RL training: api/rl.md
      - Reward models: api/reward_models.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - include-markdown
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: true
