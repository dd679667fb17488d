# The documentation site: the pages under docs/ and an API reference rendered from the docstrings
# (mkdocstrings-python). Build: `mkdocs build --strict` (tests/test_docs.py does, warnings are errors);
# preview: `mkdocs serve`. The tools are in the `test` and `dev` extras.
site_name: cdpr_jax
site_description: A differentiable, vectorised simulator for cable-driven parallel robots on JAX
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
  navigation_depth: 3
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  *.py
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # the docstrings are prose with `code` spans, not a structured (google / numpy) style
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
nav:
  - Home: index.md
  - Install: install.md
  - Command line: cli.md
  - Robot files: robot-file.md
  - Architecture: architecture.md
  - The statics model: statics-model.md
  - Workspace analysis: workspace.md
  - Readings of the papers: model-readings.md
  - Reproduction: reproduction.md
  - Performance: performance.md
  - Sweeps on a cluster: cluster.md
  - API reference:
      - Overview: api/index.md
      - The ground floor: api/core.md
      - The engine: api/engine.md
      - The robot: api/model.md
      - Cables: api/cable.md
      - Statics: api/statics.md
      - Dynamics, modes and compensated motions: api/dynamics.md
      - Uncertainty at one pose and robust compensation: api/uncertainty.md
      - The program catalogue: api/batch.md
      - Accuracy: api/accuracy.md
      - Calibration and design: api/beyond.md
      - Studies and figures: api/studies.md
