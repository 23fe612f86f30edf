# The documentation site: `make docs` builds it into site/ with `mkdocs build --strict`.
site_name: sphcli
site_description: Command-line batch simulator for liquids by Smoothed Particle Hydrodynamics
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3

# Run directories of a local `make validate` (docs/validation/_work/) are not part of the site.
exclude_docs: |
  validation/_work/
  hooks/

# Heading anchors as GitHub makes them (the validation report links to its sections so).
hooks:
  - docs/hooks/slugs.py

# --strict fails on warnings: make every broken link and anchor a warning.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition

nav:
  - Home: index.md
  - Installation: installation.md
  - Quick start: quickstart.md
  - Case files: case-files.md
  - Fluid regions of any shape: geometry.md
  - Walls of any shape: walls.md
  - Expressions in case files: expressions.md
  - Command line: cli.md
  - Troubleshooting: troubleshooting.md
  - Outputs: outputs.md
  - Reliability: reliability.md
  - Reliability of the run directory: reliability-rundir.md
  - Opening results in ParaView: paraview.md
  - Free surfaces: surfaces.md
  - Physics and models: physics.md
  - "Incompressible: DFSPH": dfsph.md
  - Bodies and probes: bodies.md
  - Validation:
      - Results: validation.md
      - Full report: validation/report.md
      - "Convergence: standing wave": convergence.md
  - Performance: performance.md
  - "One run on several processes: MPI": mpi.md
  - Parameter sweeps: sweeps.md
  - Post-processing and gallery: postprocessing.md
  - Developer guide: developer.md
  - Citation and references: citation.md
