# The documentation site: `pip install -e '.[docs]' && mkdocs serve` (or `mkdocs build --strict`).
# It builds offline from the repository's own files: no web fonts, no social cards, no external
# inventories; the CLI reference is rendered from the argparse parsers by docs/hooks/.
site_name: pcc-estimation
site_description: Shape estimation for soft continuum robots from embedded IMUs, with PCC kinematics and drift filtering
docs_dir: docs
strict: true

theme:
  name: material
  # Material would load Roboto from a web font service otherwise: the build stays offline.
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

exclude_docs: |
  hooks/

hooks:
  - docs/hooks/cli_reference.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      # Pages include repository files (experiments/README.md, firmware/FRAME.md) so they stay
      # the one copy; a missing one fails the build.
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            extensions:
              - docs/hooks/griffe_roles.py
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            heading_level: 2
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Choosing an estimator: estimators.md
  - Hardware guide:
      - The IMU board and live runs: hardware.md
      - Firmware: firmware.md
      - Calibration: calibration.md
      - Tendons, wire encoders and segment lengths: tendons.md
      - Shape control: control.md
  - Viewing runs: viewer.md
  - Data:
      - The recording format: data-format.md
      - Importing other data: importers.md
  - Reliability: reliability.md
  - Experiments:
      - experiments.md
      - The scripts in detail: experiment-scripts.md
  - Benchmarks: benchmarks.md
  - CLI reference: cli.md
  - API reference:
      - api/index.md
      - model: api/model.md
      - estimators: api/estimators.md
      - calibration: api/calibration.md
      - recording: api/recording.md
      - evaluation: api/evaluation.md
      - simulate: api/simulate.md
      - drivers: api/drivers.md
      - live: api/live.md
      - viewer: api/viewer.md
      - importers (mocap, rosbag, tables): api/importers.md
      - control, plant and the rest: api/misc.md

extra:
  # No "Made with Material" footer link: the site points nowhere outside itself.
  generator: false
