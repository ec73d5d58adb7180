site_name: qdtraj-maniskill
site_description: QDTraj for ManiSkill3 / SAPIEN - diverse, physically grounded articulated-object manipulation trajectories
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
  - pymdownx.details
hooks:
  - docs/hooks/reference_pages.py
exclude_docs: |
  hooks/
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The box (main job): guide/box.md
      - Your own object: guide/own-object.md
      - Robots: guide/robots.md
      - Diagnosing a task: guide/inspect.md
      - Placement and remedies: guide/placement-and-diagnosis.md
      - "Push buttons: the press interaction": guide/press.md
      - Replay, export, deploy, train: guide/uses.md
      - Datasets over many runs: guide/dataset.md
      - The viewer: guide/viewer.md
      - Python API: guide/python.md
      - Past one machine (Ray, GPU): guide/scaling.md
  - Concepts: concepts.md
  - Reference:
      - Task YAML: reference/task-yaml.md
      - Command line: reference/cli.md
      - Run folder: reference/run-folder.md
  - Results:
      - Overview: results/index.md
      - Search on the box: results/search.md
      - Comparison study (Table I): results/study.md
      - PartNet-Mobility suites: results/suites.md
      - Replay, export, deploy, BC: results/uses.md
      - A dataset over the dev suite, multi-task BC: results/dataset.md
      - Other arms (Koch, SO-100): results/robots.md
      - Evaluation throughput: results/throughput.md
      - The one-scene fast path, measured: results/one_scene_fast_path.md
      - Design measurements: results/design_measurements.md
      - Placement on a dev-suite subset: results/placement_subset.md
      - Tables:
          - Study, default budget: results/study_default/table.md
          - Study, success_unsolved rows: results/study_b64_success_unsolved/table.md
          - Study, earlier default (success reading): results/study_table.md
          - Study at batch 1,000: results/study_b1000/README.md
          - Study at batch 1,000, table: results/study_b1000/table.md
          - Sample suite, today's defaults: results/sample_suite.md
          - Sample suite, reference (uniform, hulls): results/suite_table.md
          - Development suite, 0.5.0 (three quarters of parents): results/dev_suite_parents.md
          - Development suite with Fetch: results/fetch_dev_suite.md
          - Development suite, 0.4.0 (open-cell retries): results/dev_suite_open_cells.md
          - Development suite, the defaults alone, 0.3.0: results/dev_suite_defaults.md
          - Development suite: results/dev_suite.md
          - Development suite, inspect: results/dev_inspect.md
