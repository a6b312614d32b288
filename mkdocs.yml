site_name: LaserSAM testbed
site_description: A simulation-backed closed-loop testbed for LaserSAM LiDAR change detection in teach and repeat
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
hooks:
  - docs/hooks.py
exclude_docs: |
  records/
  hooks.py
  tutorials/*.py
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              returns_multiple_items: false
              returns_named_value: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
nav:
  - Home: index.md
  - Tutorials:
      - First run: tutorials/first-run.md
      - Write a scenario: tutorials/write-a-scenario.md
      - Plug in your own detector: tutorials/your-own-detector.md
      - An agent in the gym env: tutorials/gym-agent.md
  - How-to guides:
      - Run MobileSAM or SAM: howto/sam.md
      - Sweep many seeds: howto/sweeps.md
      - Sensitivity sweeps: howto/sensitivity.md
      - Export to ROS 2, PCD and Rerun: howto/export.md
      - LaserSAM on your own files: howto/detect-own-files.md
      - Benchmark the testbed: howto/benchmarks.md
      - Scenario suites in CI: howto/scenario-suites-in-ci.md
  - Reference:
      - Command line: reference/cli.md
      - Scenario schema: reference/scenario-schema.md
      - File formats: reference/file-formats.md
      - "API: lasersam": reference/api/lasersam.md
      - "API: lasersam.detectors": reference/api/detectors.md
      - "API: the gym env": reference/api/env.md
  - Explanation:
      - The method: explanation/method.md
      - The closed loop: explanation/closed-loop.md
      - Localization: explanation/localization.md
      - Weather: explanation/weather.md
      - Design: explanation/design.md
      - The paper's open questions: explanation/open-questions.md
  - Results:
      - How these are made: results/index.md
      - Benchmarks: results/benchmarks.md
      - Table I: results/table1.md
      - Closed loop: results/sweeps.md
