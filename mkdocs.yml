# The documentation site: mkdocs build --strict (CI, .ci/run), mkdocs serve to read it locally.
# Tools: pip install -e ".[docs]" (MkDocs, the Material theme, mkdocstrings' Python handler).
site_name: navsim
site_description: What a detector's open-set mistakes do to a drone's missions
docs_dir: docs
site_dir: site
strict: true

# hooks.py is the hook below, not a page
exclude_docs: |
  hooks.py

# The reference figures live in results/reference/, outside docs/: the hook puts them into the
# site and maps the pages' links to them (written relative to the page's file, so they work on
# GitHub too)
hooks:
  - docs/hooks.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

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
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
            show_if_no_docstring: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - How-to:
      - Add a perception model: how-to/add-a-model.md
      - A model from detections: how-to/from-detections.md
      - A model from COCO files: from-coco.md
      - Compare detectors: how-to/compare-detectors.md
      - Sweeps, parameters and robustness: how-to/sweeps.md
      - Sensing options: how-to/sensing.md
      - Your own planner, controller or policy: how-to/own-planner.md
      - Train a policy with RL: rl.md
      - Run a sweep on Dask: how-to/dask.md
      - Kilometre worlds: how-to/kilometre-worlds.md
      - "Editor support: the file schemas": how-to/schemas.md
      - "Rare unsafe events: importance sampling and splitting": how-to/rare-events.md
  - Explanations:
      - The simulation contract: design.md
      - How an episode works: explanations/episode.md
      - The statistics: explanations/statistics.md
      - The planner against OMPL: explanations/planner-check.md
      - Architecture: architecture.md
      - Code layout: explanations/layout.md
  - Studies:
      - The paper's scenario: studies/paper.md
      - Same-detector baselines: studies/same-detector.md
      - Sensing beyond the paper: studies/sensing.md
      - Robustness to navsim's choices: studies/robustness.md
  - Benchmarks: benchmarks.md
  - API reference:
      - Episodes: reference/episode.md
      - Stages: reference/stages.md
      - Configuration: reference/config.md
      - Studies: reference/study.md
      - Perception models: reference/perception.md
      - Gymnasium environment: reference/gym.md
