site_name: difffun
site_description: Differentiable simulation of cable-hauled transport in JAX
repo_name: difffun
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - The model: model.md
  - Jobs:
      - Reproduce the paper: jobs/reproduce.md
      - Simulate a scenario file: jobs/simulate.md
      - Tune a law: jobs/tune.md
      - Identify from logs: jobs/identify.md
      - Sweep at scale: jobs/sweep.md
      - Size a drive: jobs/drive.md
      - The gantry crane: jobs/crane.md
  - API reference: api.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  - toc:
      permalink: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_root_heading: true
            show_source: false
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            heading_level: 3
