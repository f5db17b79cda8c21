site_name: sitcost
site_description: Learn where and when a robot's routes go wrong from its own logs, and feed it back to its planner.
repo_name: sitcost
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
nav:
  - Home: index.md
  - Guides:
      - The pipeline and its tables: pipeline.md
      - Datasets: datasets.md
      - Bags: bags.md
      - Sites: sites.md
      - Recovery: recovery.md
      - Recovery evaluation: recovery-evaluation.md
      - Live costs for Nav2: nav2-live-costs.md
      - Learning: learning.md
      - The command line and SQL: cli.md
      - Reports: reports.md
      - Dask cluster: cluster.md
      - Object storage: object-storage.md
      - Queries on a bucket: object-storage-queries.md
      - Grid testbed: grid.md
      - Hostile input: hostile-input.md
  - Architecture: architecture.md
  - Results: results.md
  - Changelog: changelog.md
  - API reference:
      - pipeline.core: api/core.md
      - pipeline.model: api/model.md
      - pipeline.formats: api/formats.md
      - pipeline.stages: api/stages.md
      - pipeline.wiring: api/wiring.md
      - pipeline.studies: api/studies.md
      - pipeline.grid: api/grid.md
      - pipeline.interfaces: api/interfaces.md
