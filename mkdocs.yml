# The user guide as a site: `make docs` builds it in strict mode into build/site (never committed).
# The reference pages under reference/ marked "generated" are written at build time by docs/gen_reference.py
# (mkdocs-gen-files) from the argparse parsers, the pydantic models and the exit codes in the code.
site_name: gcs-multiscale
site_description: Planner, simulator and ground station for multiscale observation of moving targets with a team of MAVs
docs_dir: docs
site_dir: build/site
strict: true

exclude_docs: |
  gen_reference.py
  _*.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  font: false            # no web fonts: the site reads offline, like the live map
  features:
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - navigation.tracking
    - search.suggest
    - search.highlight
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

extra_css:
  - stylesheets/extra.css

markdown_extensions:
  - toc:
      permalink: true
      # GitHub's anchors (lower case, punctuation dropped, every space a hyphen), so the pages' links work on
      # GitHub and here alike (`#other-ground-tools-alongside---forward`)
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - tables
  - admonition
  - attr_list
  - md_in_html
  - footnotes
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]   # the repository: example files are included from where they live, never copied
      check_paths: true

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_reference.py
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            show_signature_annotations: true
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The model: concepts/model.md
      - Modelling choices: concepts/modelling-choices.md
      - Planners: concepts/planners.md
      - Safety and deconfliction: concepts/safety.md
      - How gcs serve is built: concepts/architecture.md
  - Offline:
      - gcs simulate: guide/simulate.md
      - Experiments and figures: guide/experiments.md
      - Evaluate and replay: guide/evaluate.md
  - Flying:
      - gcs serve and gcs demo: guide/serve.md
      - Frames and time: guide/frames.md
      - Safety in flight: guide/safety.md
      - Failsafes and fences: guide/failsafes.md
      - Missions longer than a battery: guide/relief.md
      - Real autopilots: open-world.md
  - Operators:
      - MQTT bridge and topics: operators/mqtt.md
      - The live map: operators/livemap.md
      - gcs replay: operators/replay.md
  - Security: security.md
  - Faults and resume: faults.md
  - Defence in depth: defence.md
  - The emulator and the camera:
      - sim_vehicles spawn: emulator/spawn.md
      - What a vehicle does: emulator/vehicle.md
      - sim_vehicles proxy: emulator/proxy.md
      - sim_vehicles camera: emulator/camera.md
  - Testing and benchmarks:
      - Test layers: dev/testing.md
      - Benchmarks: dev/bench.md
      - Speed of the core: speed.md
  - Reference:
      - gcs command line: reference/cli/gcs.md
      - sim_vehicles command line: reference/cli/sim_vehicles.md
      - Config file: reference/config.md
      - Exit codes: reference/exit-codes.md
      - Records: reference/records.md
      - MQTT messages: reference/messages.md
      - Example broker: reference/mosquitto.md
      - Python API:
          - The pure core: reference/api/core.md
          - Adapters: reference/api/adapters.md
          - Config models: reference/api/config.md
  - Architecture:
      - Layers and the import rule: architecture.md
      - Source layout: dev/layout.md
