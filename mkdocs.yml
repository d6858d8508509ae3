site_name: obsgym
site_description: Gymnasium environments and analytic baselines for learned state estimators
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  # The system fonts: a page fetches no web font when it is viewed.
  font: false
  features:
    - navigation.sections
    - content.code.copy
exclude_docs: |
  *.py
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
# MathJax 3 is served by the site itself (docs/hooks.py copies it from the docs extra):
# equations render without a network.
extra_javascript:
  - assets/mathjax-config.js
  - assets/mathjax/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The estimation problem: problem.md
  - Environments:
      - envs/index.md
      - LTI: envs/lti.md
      - Multirate: envs/multirate.md
      - Outlier: envs/outlier.md
      - Robust: envs/robust.md
      - GPSWheel: envs/gpswheel.md
      - Mismatch: envs/mismatch.md
      - NoiseShift: envs/noiseshift.md
      - RandomPlant: envs/randomplant.md
      - Canonical: envs/canonical.md
  - Baselines: baselines.md
  - How sure is it?: consistency.md
  - Score your own estimator: score.md
  - Learned estimators: learned.md
  - Trained agents: agents.md
  - Examples: examples.md
  - SB3 and rl-zoo3: sb3-zoo.md
  - Sweeps: sweeps.md
  - Run folders: runs.md
  - Performance: performance.md
  - API reference:
      - obsgym: api/obsgym.md
      - baselines: api/baselines.md
      - train: api/train.md
