# pfpa_blocks documentation site. Build: `make docs` (= mkdocs build --strict).
#
# Offline-safe: theme.font is false (no web fonts), no privacy/social plugins, and the
# math renderer (KaTeX) is shipped in docs/assets/katex, so a built page requests nothing
# outside the site.
#
# The labs (labs/*.ipynb, reached through the docs/labs symlink) are rendered by
# mkdocs-jupyter. By default `mkdocs build` executes them (PFPA_DOCS_EXECUTE unset ->
# true), so a student's `make docs` shows every figure. The test suite executes each
# notebook once itself (tests/labs_support.py), writes the executed copies into a temporary
# copy of docs/ and builds that with PFPA_DOCS_DIR=<copy> PFPA_DOCS_EXECUTE=false, so
# the notebooks run once per `make test`, not twice.
site_name: pfpa_blocks
site_description: >-
  A McKibben muscle (prolate flexible pneumatic actuator) with sliding mode control, as
  python-control systems: model, controllers, labs and the rig.
site_url: ""
use_directory_urls: false
docs_dir: !ENV [PFPA_DOCS_DIR, docs]
strict: true
# the instructor's solutions live beside the labs (docs/labs -> labs/) but stay off the site
exclude_docs: |
  labs/solutions/
hooks:
  - mkdocs_hooks.py

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

extra:
  generator: false

extra_css:
  - assets/katex/katex.min.css
  - assets/extra.css
extra_javascript:
  - assets/katex/katex.min.js
  - assets/katex/contrib/auto-render.js
  - assets/katex-init.js

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences
  - pymdownx.tabbed:
      alternate_style: true

plugins:
  - search
  - mkdocs-jupyter:
      include: ["labs/*.ipynb"]
      execute: !ENV [PFPA_DOCS_EXECUTE, true]
      allow_errors: false
      cache: false
      include_source: true
      ignore_h1_titles: true
      kernel_name: python3
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            show_if_no_docstring: true

nav:
  - Home: index.md
  - Theory: theory.md
  - Linearization and PID: linearization.md
  - Paper vs package: paper-vs-package.md
  - Labs:
      - Course plan: course-plan.md
      - "01 Modeling": labs/01_modeling.ipynb
      - "02 Linearization and PID": labs/02_linearization_pid.ipynb
      - "03 Sliding mode control": labs/03_sliding_mode.ipynb
      - "04 PIDSMC and tuning": labs/04_pidsmc_tuning.ipynb
      - "05 Running the rig": labs/05_running_the_rig.ipynb
      - "06 Robustness": labs/06_robustness.ipynb
      - "07 State estimation": labs/07_state_estimation.ipynb
      - "08 Identifying your rig": labs/08_identifying_your_rig.ipynb
  - Architecture: architecture.md
  - Simulation:
      - Simulation paths: simulation.md
      - Sampled-data controller: sampled-data.md
      - State estimation: estimation.md
  - Identifying your rig: identify.md
  - Benchmark results: benchmarks.md
  - Hardware: hardware.md
  - Rig:
      - Host interface: rig.md
      - Protocol: protocol.md
      - Firmware: firmware.md
  - API reference:
      - Overview: api/index.md
      - params: api/params.md
      - numeric: api/numeric.md
      - physics: api/physics.md
      - blocks: api/blocks.md
      - controllers: api/controllers.md
      - registry: api/registry.md
      - loops: api/loops.md
      - results: api/results.md
      - simulate: api/simulate.md
      - fast: api/fast.md
      - continuous: api/continuous.md
      - linear: api/linear.md
      - pid: api/pid.md
      - analysis: api/analysis.md
      - sampled: api/sampled.md
      - discrete: api/discrete.md
      - kernels: api/kernels.md
      - sensors: api/sensors.md
      - estimators: api/estimators.md
      - identify: api/identify.md
      - uncertainty: api/uncertainty.md
      - excitation: api/excitation.md
      - openloop: api/openloop.md
      - simulated_logs: api/simulated_logs.md
      - identify_cli: api/identify_cli.md
      - identify_rig: api/identify_rig.md
      - sweep: api/sweep.md
      - batch: api/batch.md
      - tuning: api/tuning.md
      - metrics: api/metrics.md
      - experiments: api/experiments.md
      - cli: api/cli.md
      - rig:
          - Overview: api/rig/index.md
          - protocol: api/rig/protocol.md
          - valve_pwm: api/rig/valve_pwm.md
          - transport: api/rig/transport.md
          - serial_rig: api/rig/serial_rig.md
          - emulator: api/rig/emulator.md
          - fil: api/rig/fil.md
          - log: api/rig/log.md
          - results: api/rig/results.md
          - live: api/rig/live.md
          - model_file: api/rig/model_file.md
          - model_firmware: api/rig/model_firmware.md
          - tracking: api/rig/tracking.md
          - cli: api/rig/cli.md
  - Contributing: contributing.md
