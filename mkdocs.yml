site_name: ism_robot
site_description: Integral sliding mode switched-structure control of robot manipulators, on Pinocchio
docs_dir: docs
site_dir: site
theme:
  name: readthedocs  # MkDocs' own: no theme package to keep up with
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Reproducing the paper: tutorials/01_reproduce_paper.ipynb
      - How the switching block decides: tutorials/02_switching_and_estimation.ipynb
  - Commands: commands.md
  - The paper's comparison: results.md
  - Beyond the paper: beyond.md
  - Plug-ins: plugins.md
  - Speed and scale: speed.md
  - Layout and dependencies: layout.md
  - API reference:
      - reference/index.md
      - reference/top.md
      - reference/config.md
      - reference/figures.md
      - reference/control.md
      - reference/design.md
      - reference/campaign.md
markdown_extensions:
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocs-jupyter:
      execute: true
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            show_root_heading: true
exclude_docs: |
  first_segment.py
  make_images.sh
