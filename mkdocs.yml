# The documentation as a static site: `pip install -e '.[docs]' && mkdocs serve`
# (or `mkdocs build --strict`, which the test suite runs: every page in the nav,
# every link between pages resolving). The pages are plain Markdown in docs/ and read
# the same on GitHub.
site_name: udeslung
site_description: Universal differential equations for the cable tensions of a multi-quadrotor slung load (JAX)
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3
markdown_extensions:
  - tables
  - toc:
      permalink: true
not_in_nav: |
  data/*.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home:
      - Overview: index.md
      - Architecture: architecture.md
  - Tutorial: tutorial.md
  - In a notebook (Python): notebook.md
  - Theory:
      - Equations, frames and signs: theory.md
      - Training data by flatness: flatness.md
      - Cables with mass: cables.md
      - A second engine (MuJoCo): engines.md
      - Feedback control: control.md
      - The UDE: ude.md
  - Data:
      - Dataset format: dataset.md
      - Importing records: import.md
      - What udeslung promises about your files: promises.md
  - The study:
      - Reproducing it: reproduce.md
      - The latest full study (generated): study.md
      - Learning on another engine's records (generated): external.md
      - Flying with what was learned (generated): flight.md
      - Flying with what was learned, spring-bead truth (generated): flight-lumped.md
      - The paper and this project: paper.md
  - Gradient accuracy: gradcheck.md
  - Past one machine:
      - Devices, processes, hosts, ensembles: scale.md
      - Measured scaling (generated): scale-measured.md
  - Benchmarks: benchmarks.md
  - CLI reference: cli.md
  - The live bar on a terminal (generated): terminal.md
  - Changelog: changelog.md
