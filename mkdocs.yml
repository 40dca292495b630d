site_name: neuromotor
site_description: Motor-cortex-inspired control of a differentiable musculoskeletal arm in PyTorch
repo_name: neuromotor
strict: true
validation:
  anchors: warn  # a link to a missing heading fails the strict build
theme:
  name: material
  font: false  # system fonts: the site loads nothing from outside itself
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.details
extra_javascript:  # MathJax ships with the site (scripts/mkdocs_hooks.py copies it at build time)
  - javascripts/mathjax.js
  - assets/mathjax/tex-chtml.js
hooks:
  - scripts/mkdocs_hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["*.ipynb"]
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            members_order: source
            heading_level: 2
            docstring_options:
              warn_missing_types: false
nav:
  - Home: index.md
  - Installation: installation.md
  - How do I ...: howto.md
  - Concepts: concepts.md
  - Architecture: architecture.md
  - The plant: plant.md
  - Notation: notation.md
  - Validation against OpenSim: validation.md
  - The execution network: execution_network.md
  - "Motion learning: the method": learning.md
  - Experiments:
      - "Motion learning: the experiments (Figs. 4-7)": experiments/motion_learning.md
      - Rapid generalization (Figs. 8-11): experiments/generalization.md
      - Fault tolerance (Fig. 12): experiments/fault_tolerance.md
      - Human-like reaches: human_like.md
      - Results of a full run: results.md
  - Environments for feedback control: envs.md
  - Performance: performance.md
  - Sweeps, Ray and GPUs: scaling.md
  - Deviations from the paper: deviations.md
  - Notebooks:
      - Plant tour: notebooks/01_plant_tour.ipynb
      - Gradients vs perturbation: notebooks/02_gradients_vs_perturbation.ipynb
      - Rapid generalization: notebooks/03_rapid_generalization.ipynb
  - For developers:
      - Planted bugs and the tests that catch them: dev/mutation.md
  - API reference: api.md
