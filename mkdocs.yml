site_name: appell
site_description: Nonholonomic vehicles with the Gibbs–Appell method, in Python
docs_dir: docs
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The report (an example): report.md
  - "Design: layers and data flow": design.md
  - How-to:
      - Reproduce the paper: howto/reproduce-the-paper.md
      - Add a model: howto/add-a-model.md
      - Add a solver: howto/add-a-solver.md
      - Add a controller: howto/add-a-controller.md
      - Batches on JAX (GPUs, TPUs): howto/jax.md
      - Sweeps on Dask: sweeps.md
      - The 3D viewer: viewer.md
      - Maneuvering (steady turns, paths): maneuver.md
      - Tyre contact: tyre.md
      - "Nonlinear control: optimal maneuvers, NMPC": nonlinear-control.md
      - "Building a prototype: sampling, sensors and the estimator, motors": prototype.md
      - Code for the board (C export): export.md
      - Failure modes: failure-modes.md
  - API reference:
      - Report: api/report.md
      - Figures and animations: api/viz.md
      - Analysis: api/analysis.md
      - Export to C: api/export.md
      - Models: api/models.md
      - Seed paper (cao2024): api/cao2024.md
      - Optimal maneuvers: api/optimal.md
      - Command line: api/cli.md
markdown_extensions:
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
