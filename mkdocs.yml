site_name: isp_jax
site_description: Differentiable calibration of two-axis gimbals in JAX
docs_dir: docs
site_dir: site
use_directory_urls: false  # the site works opened from the file system (file://)
strict: true
exclude_docs: |
  hooks.py
  performance_table.py
hooks:
  - docs/hooks.py

theme:
  name: material
  font: false  # the site loads no web fonts: it reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Concepts and conventions:
      - Frames, signs, units and the paper: concepts.md
      - "The seed paper: conventions and errata": paper_errata.md
  - User guides:
      - Calibrate an ISP from a measured grid: guides/calibrate-grid.md
      - Design a calibration: guides/design.md
      - Apply a calibration: guides/apply.md
      - Telescope pointing with a TPOINT run: guides/pointing-tpoint.md
      - Bayesian uncertainty: guides/bayesian.md
  - Tutorials (notebooks):
      - "1. The algebra and the paper": tutorials/01_algebra_and_the_paper.md
      - "2. Calibrate a platform from your own CSV": tutorials/02_calibrate_a_platform.md
      - "3. Design a calibration": tutorials/03_design_a_calibration.md
      - "4. Telescope pointing on the MMT run": tutorials/04_telescope_pointing.md
  - What was verified, and how: verification.md
  - Performance: performance.md
  - Scaling out: scaling.md
  - Command line: cli.md
  - File formats:
      - Overview: formats/index.md
      - Measured-grid CSV: formats/grid-csv.md
      - Setup TOML (your own gimbal): formats/setup-toml.md
      - TPOINT runs: formats/tpoint.md
      - TPOINT model files (.mod): formats/mod.md
      - fit.json and its verdict: formats/fit-json.md
      - model.json: formats/model-json.md
      - residuals.csv: formats/residuals-csv.md
      - design.csv and design.json: formats/design.md
      - Result folders (isp-jax.json): formats/result-folders.md
      - posterior.json and posterior.nc: formats/posterior.md
  - API reference: api.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - markdown-exec
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # the docstrings name several parameters on one line ("rtol, atol") and
            # leave types to the signature
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            heading_level: 3
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
