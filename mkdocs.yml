site_name: rover-driver
site_description: A double-loop trajectory-tracking driver for differential-drive rovers over MAVLink and CAN
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Configure your own rover: your-rover.md
  - Identify your rover: identify.md
  - Troubleshooting: troubleshooting.md
  - The controller: controller.md
  - Links:
      - CAN: can.md
      - ODrive wheels: odrive.md
      - Split links: split-links.md
      - MAVLink and ArduPilot Rover: mavlink.md
  - Running:
      - The service: service.md
      - Safety: safety.md
      - Logs (MCAP): logs.md
      - Tuning and campaigns: tuning.md
  - Reference:
      - Configuration: configuration.md
      - Command line: cli.md
      - Status: status.md
      - Performance: performance.md
      - Development: development.md
validation:
  links:
    anchors: warn  # --strict (CI) fails on a link to a heading that does not exist
