"""The assembly layer: the only code that knows every config section, every link kind and
the simulator.

:mod:`.config` (the whole-config schema and cross-section checks), :mod:`.stack` (a run
assembled from a config), :mod:`.simulation` (offline and over-link lock-step runs),
:mod:`.replay` and :mod:`.player` (a log re-run or played back onto a bus),
:mod:`.trajectory_catalog` and :mod:`.waypoints` (trajectories by name, waypoint files),
:mod:`.plotting` (the four-panel figure). Everything below it receives only its own
section's typed parameters.
"""
