site_name: brdf_usd
site_description: Differential editing of measured BRDFs in USD pipelines
docs_dir: docs
theme:
  name: readthedocs
# Every page in docs/ must be in the nav: a page left out fails `mkdocs build --strict`.
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Install: install.md
  - Quick start: quickstart.md
  - Command line: cli.md
  - Python API: python.md
  - Method: method.md
  - USD: usd.md
  - Publish: publish.md
  - Material library: library.md
  - Previews: previews.md
  - Renderers: renderers.md
  - DCCs and bare USD: dcc.md
  - Interactive editor: editor.md
  - Security: security.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 3
markdown_extensions:
  - attr_list
  - mkdocs-click
  - tables
  - toc:
      permalink: true
  - admonition
