# The documentation site: `mkdocs build --strict` (the test suite runs it; warnings fail it).
# Generated pages (CLI reference, design, examples, notebooks) come from docs/gen_pages.py.
site_name: dbnslam
site_description: EKF-SLAM (Wang 2004, sec. 2.2) beside a GTSAM smoother of the same DBN
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  *.py
theme:
  name: material
  font: false  # the system's fonts: the site requests nothing from the network
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - mkdocs-jupyter:
      # executed on every build of the site; the test suite (which executes each notebook in
      # tests/test_notebooks.py already) builds with DBNSLAM_DOCS_EXECUTE=false
      execute: !ENV [DBNSLAM_DOCS_EXECUTE, true]
      allow_errors: false
      include: ["notebooks/*.ipynb"]
      include_source: true
      cache: false  # every build executes the notebooks
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The teaching path: teaching.md
  - Validate your own filter: validate.md
  - Find the bug in your filter: find-the-bug.md
  - Unknown data association: association.md
  - The consistency lab: consistency.md
  - Run it on a cluster: cluster.md
  - Datasets: datasets.md
  - Results anywhere: results.md
  - Your files are safe: files.md
  - Notebooks:
      - notebooks.md
      - notebooks/01_spatial_relationships.ipynb
      - notebooks/02_dbn_walkthrough.ipynb
      - notebooks/03_ekf_vs_smoother.ipynb
      - notebooks/04_victoria_park.ipynb
      - notebooks/05_structure_and_cost.ipynb
      - notebooks/06_stage_explorer.ipynb
  - Examples: examples.md
  - Speed: speed.md
  - Reference:
      - Command line: cli.md
      - API: api.md
      - Conventions: conventions.md
      - Design: design.md
