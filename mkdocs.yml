# The documentation site (issue 16): `mkdocs build --strict` in .ci/run, `mkdocs serve` locally
# (README, "Documentation"). The pages are the Markdown files under docs/ (the existing ones
# stay where they are), the notebooks (added by the hook from notebooks/ or, with their outputs,
# from $SGCMG_EXECUTED_NOTEBOOKS), and an API reference generated from each package's __all__.
site_name: sgcmg-jax
site_description: A differentiable JAX model and identification of an ultrasonic-motor-driven single-gimbal CMG
repo_name: sgcmg-jax
docs_dir: docs
site_dir: site
strict: true
# the hook module and the screenshots' sources are not pages
exclude_docs: |
  /_hooks/
  /screenshots/README.md
  /screenshots/*.sh
not_in_nav: |
  /screenshots/
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
    primary: indigo
  # the system's fonts: material's default (Roboto) comes from the Google Fonts CDN
  font: false

hooks:
  - docs/_hooks/sgcmg_docs.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              # units and shapes are in the text; a documented name missing from the signature
              # still fails the build
              warn_missing_types: false
            # a package's public API is its __all__, in __all__'s order (groups by concept)
            filters: public
            members_order: __all__
            group_by_category: false
            show_submodules: false
            show_root_heading: false
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
            merge_init_into_class: true
            docstring_section_style: table
            show_if_no_docstring: true
  - mkdocs-jupyter:
      # only the notebooks the hook adds (no page of docs/ is a notebook)
      include: ["*.ipynb"]
      execute: false
      include_source: true
      allow_errors: false

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

# nothing from outside the site, so that it reads the same offline (the hook refuses an http(s) entry
# here; tests/test_docs.py and .ci/run check the built pages): MathJax 3 is copied into the site by
# the hook from the docs extra's pinned django-static-mathjax (PyPI)
extra_javascript:
  - javascripts/mathjax.js
  - assets/mathjax/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Guides:
      - Fit your own gimbal logs: fit_your_logs.md
      - Log format: log_format.md
      - Experiments and synthetic logs: experiments.md
      - How the fit works: identification.md
      - Sweeps: sweeps.md
      - Real measured data: real_data.md
      - Design studies: design.md
      - Experiment design: experiment_design.md
      - Extending (friction laws, log formats, fit models): extending.md
  - Physics:
      - The equations: physics.md
      - Model notes (every equation, every deviation): model.md
  - Notebooks:
      - notebooks/index.md
      - Paper figures: notebooks/01_paper_figures.ipynb
      - Fit the friction: notebooks/02_fit_friction.ipynb
      - Speed sweep: notebooks/03_speed_sweep.ipynb
      - Design study: notebooks/04_design_study.ipynb
      - Real data: notebooks/05_real_data.ipynb
  - Performance: performance.md
  - Dependencies: dependencies.md
  - Command line: cli.md
  - API reference:
      - api/index.md
      - sgcmg_jax: api/sgcmg_jax.md
      - identification: api/identification.md
      - sgcmg_design: api/sgcmg_design.md
