site_name: sideslip
site_description: "Vehicle side-slip angle estimation: kinematic, EKF and hybrid learned observers"
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
nav:
  - Home: index.md
  - Install: install.md
  - The main job: benchmark.md
  - Your own car: own-car.md
  - Logs and mappings: logs.md
  - Observers: observers.md
  - σ: sigma.md
  - Fleet: fleet.md
  - Deployment: deployment.md
  - Other commands: commands.md
  - Architecture: architecture.md
  - Results:
      - Results of real runs: results.md
      - Ablation of the hybrid TCN: ablation.md
      - Which results are equal, and where: determinism.md
  - API reference: api.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 3
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
