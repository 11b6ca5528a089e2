site_name: swing-up workbench
site_description: Swing-up references on a cable-suspended aerial manipulator under hierarchical whole-body control
docs_dir: docs
exclude_docs: |
  *.py
  *.json
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Using it:
      - Commands: commands.md
      - References: references.md
      - Training SAC: training.md
      - Robustness sweeps: sweep.md
      - Teaching labs: labs.md
  - The system:
      - The plant: plant.md
      - The controller: controller.md
      - Perturbations: perturbations.md
      - Speed: speed.md
      - Layout: layout.md
      - Numbers: numbers.md
  - Derivations:
      - The energy law: energy_law.md
      - Reference shaping: shaping.md
      - Trajopt tracked by LQR: trajopt_lqr.md
      - MPC: mpc.md
      - Observer and estimator: observer.md
      - The compiled controller: compiled_controller.md
  - API:
      - workbench.references: api/references.md
      - workbench.scenario: api/scenario.md
      - workbench.sim.runner: api/runner.md
      - workbench.analysis.metrics: api/metrics.md
      - workbench.control.factory: api/factory.md
      - workbench.plant.model: api/model.md
