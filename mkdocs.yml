site_name: absmask-rl
site_description: Learnable observation-independent input masks against task-irrelevant state variables in deep RL (TorchRL)
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false            # no Google Fonts: the site builds and renders offline
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Configuration: configuration.md
  - Seed batches: seed-batches.md
  - Preemption and resume: preemption-and-resume.md
  - Crashes, full disks, corrupt files: failures.md
  - Long runs: long-runs.md
  - Run-directory schema: run-directory.md
  - Tasks: tasks.md
  - Distractor families: distractor-families.md
  - Where the mask breaks: breakdown-map.md
  - Baselines: baselines.md
  - How it works: how-it-works.md
  - After training: after-training.md
  - Results and sweeps: results-and-sweeps.md
  - Clusters: clusters.md
  - Studies: studies.md
  - Benchmarks: benchmarks.md
  - Testing: testing.md
  - Troubleshooting: troubleshooting.md
  - Extending: extending.md
  - Using the parts elsewhere: using-elsewhere.md
  - Contributing: contributing.md
  - API: api.md

validation:
  omitted_files: warn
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
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:      # docs/contributing.md is CONTRIBUTING.md, included as it is
      base_path: [.]
      check_paths: true

plugins:
  - search           # built at build time, no network
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            merge_init_into_class: true
            show_submodules: false
