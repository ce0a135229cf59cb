site_name: leakgym
site_description: Simulator, Gymnasium environments and learning for in-pipe robotic leak detection
site_url: https://leakgym.readthedocs.io/
repo_url: https://github.com/leakgym/leakgym
edit_uri: ""
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

# Pages generated at build time from the code (environments, CLI reference): docs/gen_pages.py.
hooks:
  - docs/gen_pages.py
exclude_docs: |
  gen_pages.py
  __pycache__/

nav:
  - Getting started: index.md
  - Environments: environments.md
  - Physics: physics.md
  - Matched filter: matched_filter.md
  - Shipped models: models.md
  - Detection bound: detection_bound.md
  - Speed policies: speed_policies.md
  - Benchmark protocol and leaderboard: benchmarks.md
  - Leaderboard: leaderboard.md
  - CLI reference: cli.md
  - Reproducibility: reproducibility.md
  - Reliability: reliability.md
  - Known limitations: limitations.md
  - Calibrate to your robot: calibrate.md
  - Changelog: changelog.md
  - API reference:
      - Environments: api/envs.md
      - Benchmark and wrappers: api/benchmark.md
      - Simulator: api/simulator.md
      - Detectors: api/detectors.md
      - Datasets: api/datasets.md
      - Learned detector: api/learned.md
      - Configuration: api/config.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
