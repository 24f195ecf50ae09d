# The documentation site: the pages in docs/ plus an API reference generated from the
# docstrings. Build it with `pip install ".[docs]" && mkdocs build --strict -d DIR` (or
# `mkdocs serve` to read it at http://127.0.0.1:8000); strict mode fails on a broken
# link between pages, a missing image or an API reference that does not resolve.
site_name: stickslip
site_description: Stick-slip in sheared 2D granular layers
docs_dir: docs

theme:
  name: material
  font: false  # the system fonts: no request to a font server
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/weather-sunny
        name: Light mode

# Links between pages, to their anchors and to images must resolve, and every page must
# be in the nav. A link to a file outside docs/ (../src/...) would count as not found:
# name such files as code (`src/stickslip/model/frame.py`) instead of linking them.
validation:
  omitted_files: warn
  absolute_links: info
  unrecognized_links: info
  anchors: warn
  not_found: warn

markdown_extensions:
  - admonition
  - attr_list
  - toc:
      permalink: true
  - tables
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # The docstrings are plain prose, not Google/NumPy sections: render as is.
            docstring_style: null
            show_source: false
            filters: ["!^_"]
            members_order: source
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2

nav:
  - Home: index.md
  - Guide:
      - reproduction.md
      - events.md
      - measures.md
      - topology.md
      - report.md
      - forecast.md
      - calibration.md
  - Engine:
      - physics.md
      - validation.md
      - lammps.md
      - interop.md
      - file-format.md
  - Design:
      - architecture.md
  - API reference:
      - api/index.md
      - api/config-run.md
      - api/engine.md
      - api/store.md
      - api/measures.md
      - api/events.md
      - api/verdict.md
      - api/forecast.md
      - api/report.md
      - api/spring-block.md
