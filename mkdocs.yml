# The user guide as a site: `scripts/docs` builds it into site/ (warnings are errors);
# test/test_docs_site.py builds it in the suite.
site_name: team_control
site_description: A team of UAVs flown inside a moving virtual ellipsoid (ROS 2 Jazzy)
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
markdown_extensions:
  - tables
  - fenced_code
  - toc:
      permalink: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - User guide:
      - What it guarantees: guarantees.md
      - The command line: command-line.md
      - Scenario files: scenarios.md
      - MuJoCo quadrotors: mujoco.md
      - The ROS 2 graph: ros-graph.md
      - Flying real UAVs: real-uavs.md
      - Sweeps: sweeps.md
      - Testing your own scenarios: testing.md
      - Performance: performance.md
  - Reference:
      - Interface: interface.md
      - The mathematics: math.md
      - The safety filter: safety.md
      - Departures from the paper: paper-notes.md
