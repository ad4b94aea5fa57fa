# The documentation site: `make docs` builds it into site/ (git-ignored) with --strict and
# no network; `make docs-serve` serves it on 127.0.0.1. The pages are docs/*.md; the figures
# they show stay in results/ and reach the site through tools/mkdocs_hooks.py.
site_name: drrl
site_description: Residual RL for robot teleoperation under stochastic delays, reproduced in MuJoCo
docs_dir: docs
site_dir: site
use_directory_urls: false
theme:
  name: material
  # No Google fonts (the default would load them from the network): the system's fonts.
  font: false
  features:
    - navigation.sections
    - toc.follow
# Only the built-in search: no plugin that fetches (no social cards, no privacy downloads,
# no offline plugin, whose search shim loads from a CDN). Pages are .html files
# (use_directory_urls: false), so site/ also browses from disk.
plugins:
  - search
hooks:
  - tools/mkdocs_hooks.py
markdown_extensions:
  - tables
  - toc:
      permalink: true
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The playground: playground.md
  - The API: api.md
  - The benchmark protocol: benchmark.md
  - Results:
      - Every table: results.md
      - The estimator: estimator.md
      - The residual and the plants: residual.md
      - Faults and robustness: robustness.md
      - Speed: speed.md
  - Training and the shipped weights: training.md
  - Scaling out: scale.md
  - Design and how to add: design.md
  - Known gaps: gaps.md
  - Changelog: changelog.md
