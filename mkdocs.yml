site_name: zone
site_description: Teacher-student curriculum generation for reinforcement learning, in JAX
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.highlight
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            docstring_options:
              warn_missing_types: false
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  hooks.py
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The teacher-student loop: concepts/loop.md
      - REJECT and GRAD: concepts/zone.md
      - Worlds and teachers: concepts/worlds.md
      - Presets: concepts/presets.md
      - PAIRED and ZONE on the maze: concepts/paired-and-zone.md
      - The replay teachers: concepts/replay-teachers.md
      - Goal GAN on the point mazes and the ants: concepts/goal-gan.md
      - The goal domains: concepts/goal-domains.md
  - Guides:
      - Train a variant: guides/train.md
      - Many seeds, sweeps, the report: guides/seeds-sweeps-report.md
      - Resume, and what zone guarantees: guides/guarantees.md
      - Write your own teacher: guides/own-teacher.md
      - Add your own world: guides/own-world.md
      - Evaluate a run: guides/evaluate.md
      - The Python API: guides/python-api.md
      - Reproduce the paper on a GPU: guides/gpu.md
  - Reference:
      - The command line: reference/cli.md
      - Config fields: reference/config.md
      - Metrics: reference/metrics.md
      - The run folder: reference/run-folder.md
      - What is implemented: reference/implemented.md
      - The layout: architecture.md
      - API: reference/api.md
  - Results:
      - The paper's claims, re-measured: results/study.md
      - Speed: results/speed.md
      - Against the references: results/differences.md
