site_name: vs_mujoco
site_description: Visual servoing path-planning with elliptical projections, simulated in MuJoCo
docs_dir: docs
site_dir: site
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
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/katex/katex.min.js
  - javascripts/katex/auto-render.min.js
  - javascripts/katex-init.js

extra_css:
  - javascripts/katex/katex.min.css

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your first scene file: tutorials/first-scene.md
      - Hard scenes and sweeps: tutorials/hard-scenes-and-sweeps.md
      - Sensor models: tutorials/sensor-models.md
      - Your own strategy: tutorials/own-strategy.md
  - User guide:
      - Command line: guide/cli.md
      - Scene format: guide/scene-format.md
      - Robots: guide/robots.md
      - Output files: guide/outputs.md
      - Watching a run: guide/watching-a-run.md
      - Reliability: guide/reliability.md
      - The Gymnasium environment: guide/environment.md
  - Method:
      - Features and interaction matrices: method/features.md
      - Extraction from images: method/extraction.md
      - Estimation (VVS): method/estimation.md
      - The planner: method/planner.md
      - Time law and tracking: method/time-law.md
      - Robot and frames: method/robot-and-frames.md
  - Results:
      - Summary: results/index.md
      - The paper's scenes: results/paper-scenes.md
      - Hard scene families: results/hard-families.md
      - Sensors and feature sets: results/sensor-study.md
      - Performance: results/performance.md
  - Known limitations: limitations.md
  - Architecture: architecture.md
  - Contributing: contributing.md
  - API reference:
      - geometry: api/geometry.md
      - scene: api/scene.md
      - perception: api/perception.md
      - sim: api/sim.md
      - servo: api/servo.md
      - planning: api/planning.md
      - pipeline: api/pipeline.md
      - outputs: api/outputs.md
      - studies: api/studies.md
      - envs: api/envs.md
      - cli and exceptions: api/cli.md
  - Changelog: changelog.md
