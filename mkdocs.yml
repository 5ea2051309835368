# The documentation site: `.venv/bin/mkdocs build --strict` (CI, .ci/run) or `.venv/bin/mkdocs serve`,
# with the `docs` extra. Pages are docs/; docs/hooks.py adds results/'s figures and reports and generates
# the command-line reference (docs/contributing.md, "The documentation").
site_name: duel2d-league
site_description: A PettingZoo two-agent 2D duel environment and a league trainer that tests Value-Based Reward Shaping
docs_dir: docs
site_dir: site

exclude_docs: |
  *.py
  __pycache__/
  long_description.md
not_in_nav: |
  /results/**

hooks:
  - docs/hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
    - toc.follow
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            members_order: source
            heading_level: 3
            show_if_no_docstring: false
            filters: ["!^_"]

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

nav:
  - Home: index.md
  - Installing: installing.md
  - The environment: env.md
  - MARL libraries: libraries.md
  - Team duels: teams.md
  - Training: training.md
  - The opponent league: league.md
  - Studies:
      - The paper's study: studies/paper.md
      - The hard study: studies/hard.md
      - Misalignment: studies/misalignment.md
      - fp32 against bf16: studies/precision.md
      - The two bf16 paths: studies/bf16-paths.md
  - Benchmarks: benchmarks.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Specification:
      - The model: model.md
      - "bf16: its two paths": precision.md
  - Working on the project: contributing.md
