site_name: gearjax
site_description: A differentiable two-stage helical gearbox vibration model in JAX
repo_name: gearjax
strict: true
hooks:
  - docs/hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: blue grey

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model:
      - Overview: model/index.md
      - Gear geometry: model/geometry.md
      - Contact lines and wear: model/contact.md
      - Mesh stiffness and damping: model/stiffness.md
      - EHL friction and lubrication: model/friction.md
      - Equations of motion: model/dynamics.md
      - Tooth faults: model/faults.md
      - Manufacturing errors: model/errors.md
      - Numerics: model/numerics.md
      - Signal processing: model/signals.md
      - Corrections to the thesis: model/corrections.md
      - Validation and findings: model/validation.md
  - User guide:
      - Parameters: guide/parameters.md
      - Gearbox files: guide/gearbox-files.md
      - Command line: guide/command-line.md
      - Measured recordings: guide/recordings.md
      - Calibration: guide/calibration.md
      - Calibration on a test rig: guide/rig-calibration.md
      - Sweeps: guide/sweeps.md
      - Speed: guide/speed.md
  - Notebooks:
      - Geometry and mesh stiffness: notebooks/01_geometry_and_mesh_stiffness.ipynb
      - EHL friction: notebooks/02_ehl_friction.ipynb
      - Simulation and spectra: notebooks/03_simulation_and_spectra.ipynb
      - Wear and breakage: notebooks/04_wear_and_breakage.ipynb
      - Calibration: notebooks/05_calibration.ipynb
      - Signal processing: notebooks/06_signal_processing.ipynb
  - API reference:
      - gearjax: api/index.md
      - Parameters and files: api/parameters.md
      - Model: api/model.md
      - Simulation: api/simulation.md
      - Signals and recordings: api/signals.md
      - Calibration: api/calibration.md
      - Sweeps and runtime: api/sweeps.md
      - Reports and plots: api/reports.md
  - Changelog: changelog.md
