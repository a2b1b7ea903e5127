site_name: fieldwatch
site_description: >-
  Trajectory planning for persistent monitoring of spatiotemporal fields
  (Lan & Schwager, ACC 2014, and beyond)
docs_dir: docs
# CI builds into a temporary directory (mkdocs build --strict --site-dir ...);
# a plain `mkdocs build` writes site/, which git ignores
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

exclude_docs: |
  make_gallery.py

validation:
  # a page not yet in the nav below is built and reported, not an error
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guide:
      - Scenarios: guide/scenarios.md
      - Sites and obstacles: guide/sites.md
      - Solve: guide/solve.md
      - Periodic loops: guide/periodic.md
      - Teams: guide/teams.md
      - Sweeps: guide/sweeps.md
      - Simulate and estimate: guide/simulate.md
      - Fit a model to readings: guide/fit.md
      - Missions: guide/mission.md
      - Pictures: guide/pictures.md
      - Export to a robot: guide/export.md
      - Safeguards: guide/safeguards.md
  - The model: model.md
  - Methods and verification: methods.md
  - Results against the paper: results.md
  - Benchmarks: benchmarks.md
  - Contributing: contributing.md
