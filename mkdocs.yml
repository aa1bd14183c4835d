# The documentation site: python -m mkdocs build --strict (tests/test_docs.py builds it)
site_name: varigain
site_description: Cartesian inverse dynamics with saturating PD gains, and the tools to compare it
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/cli.py
theme:
  name: material
  # the system's fonts: no request to Google's font service (the site works offline)
  font: false
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - What the paper run shows: paper.md
  - User guide:
      - Scenarios: scenarios.md
      - Outputs: outputs.md
      - The 3-D replay and report.html: replay.md
      - The controller: controller.md
      - Designing a_max: design.md
      - Polishing and MuJoCo: polishing.md
      - Studies at scale: sweeps.md
      - Robots: robots.md
      - Beyond arms: systems.md
  - Reference:
      - The library in Python: library.md
      - API: api.md
      - Command line: cli.md
      - Modelling choices: modelling.md
  - Benchmarks: benchmarks.md
  - Layout and dependencies: layout.md
