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
      - Designing SMC for the loop: smc-design.md
  - Identifying your rig: identify.md
  - Benchmark results: benchmarks.md
  - Hardware: hardware.md
  - Rig:
      - Host interface: rig.md
      - Protocol: protocol.md
      - Firmware: firmware.md
  - API reference:
      - Overview: api/index.md
      - model:
          - Overview: api/model/index.md
          - numeric: api/model/numeric.md
          - physics: api/model/physics.md
          - params: api/model/params.md
          - blocks: api/model/blocks.md
          - valve: api/model/valve.md
          - sensors: api/model/sensors.md
      - control:
          - Overview: api/control/index.md
          - controllers: api/control/controllers.md
          - linear: api/control/linear.md
          - pid: api/control/pid.md
          - design: api/control/design.md
          - estimators: api/control/estimators.md
          - sensing: api/control/sensing.md
          - registry: api/control/registry.md
      - sim:
          - Overview: api/sim/index.md
          - loops: api/sim/loops.md
          - simulate: api/sim/simulate.md
          - results: api/sim/results.md
          - fast: api/sim/fast.md
          - continuous: api/sim/continuous.md
          - kernels: api/sim/kernels.md
          - sampled: api/sim/sampled.md
          - discrete: api/sim/discrete.md
          - batch: api/sim/batch.md
          - law_scores: api/sim/law_scores.md
          - tune: api/sim/tune.md
          - sweep: api/sim/sweep.md
          - metrics: api/sim/metrics.md
          - experiments: api/sim/experiments.md
          - analysis: api/sim/analysis.md
          - openloop: api/sim/openloop.md
          - excitation: api/sim/excitation.md
      - course:
          - Overview: api/course/index.md
          - tuning: api/course/tuning.md
      - rig:
          - Overview: api/rig/index.md
          - serial_rig: api/rig/serial_rig.md
          - transport: api/rig/transport.md
          - protocol:
              - Overview: api/rig/protocol/index.md
              - messages: api/rig/protocol/messages.md
              - rules: api/rig/protocol/rules.md
              - framing: api/rig/protocol/framing.md
              - fields: api/rig/protocol/fields.md
              - generate: api/rig/protocol/generate.md
          - valve_pwm: api/rig/valve_pwm.md
          - log: api/rig/log.md
          - results: api/rig/results.md
          - emulator: api/rig/emulator.md
          - fil: api/rig/fil.md
          - live: api/rig/live.md
          - model_file: api/rig/model_file.md
          - model_firmware: api/rig/model_firmware.md
          - tracking: api/rig/tracking.md
          - cli: api/rig/cli.md
      - ident:
          - Overview: api/ident/index.md
          - identify: api/ident/identify.md
          - identify_rig: api/ident/identify_rig.md
          - simulated_logs: api/ident/simulated_logs.md
          - uncertainty: api/ident/uncertainty.md
          - residuals: api/ident/residuals.md
          - notes: api/ident/notes.md
          - cli: api/ident/cli.md
      - cli: api/cli.md
  - Contributing: contributing.md
