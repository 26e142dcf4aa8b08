"""sim-bridge: a kinematic differential-drive rover that stands in for the real vehicle.

:mod:`sim_bridge.plant` is the rover behind its motor controllers (on the pure plant maths
of :mod:`rover_driver.control.unicycle`); :mod:`sim_bridge.can_node` puts it on a CAN bus
with the driver's own codec, :mod:`sim_bridge.mavlink_node` makes it an
ArduPilot-Rover-like MAVLink vehicle; :mod:`sim_bridge.runner` drives either in real time;
:mod:`sim_bridge.config` loads its sections of a config file. It depends on the driver's
lower layers only (codec, bus edges, plant maths, types), never on the assembly layer.
"""
