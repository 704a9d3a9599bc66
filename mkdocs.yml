site_name: flatmpc
site_description: Flat B-spline trajectories and MPC path following for fixed-wing UAVs
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  gen_reference.py
  griffe_roles.py
  bench_codegen.json
  sweep/*.csv
  sweep/*.json

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_reference.py
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [".", "docs"]
      check_paths: true
  - pymdownx.arithmatex:
      generic: true

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - The paper's case: tutorials/paper-case.md
      - Your own QGroundControl mission: tutorials/own-mission.md
      - A wind and turbulence campaign: tutorials/campaign.md
      - Export the controller to C: tutorials/c-export.md
      - Fly a JSBSim aircraft: tutorials/jsbsim.md
  - How-to guides:
      - Scenario files: how-to/scenario-files.md
      - Mission files and frames: how-to/mission-files.md
      - 3-D missions: how-to/missions-3d.md
      - Replanning: how-to/replanning.md
      - Sensor noise and faults: how-to/sensor-faults.md
      - Add a control mode: how-to/add-mode.md
      - Add a vehicle or plant: how-to/add-plant.md
  - Reference:
      - Command line: reference/cli.md
      - Command-line outputs: reference/cli-outputs.md
      - Scenario keys: reference/scenario-keys.md
      - Metrics: reference/metrics.md
      - Units and frames: reference/units-frames.md
      - Errors: reference/errors.md
      - Plants: reference/plants.md
      - C API: reference/c-api.md
      - Python API: reference/api.md
  - Explanation:
      - The method: explanation/method.md
      - The chapter's equations in the code: explanation/equations.md
      - Default controller vs the literal tuning: explanation/default-vs-literal.md
      - "The QP solvers: DAQP or OSQP": explanation/qp-solvers.md
      - Robustness: explanation/robustness.md
      - Architecture: explanation/architecture.md
      - Known limits: explanation/known-limits.md
  - Results:
      - Overview: results/index.md
      - Reference and the paper's cases: results/paper.md
      - All modes under wind: results/modes-wind.md
      - Robust flight: results/robust-flight.md
      - The QP solvers: results/qp-solvers.md
      - Speed: results/speed.md
      - The exported C controller: results/c-export.md
      - Campaigns: sweep/report.md
      - JSBSim aircraft: results/jsbsim.md
      - Planner families: results/planner-families.md
  - Changelog: changelog.md
