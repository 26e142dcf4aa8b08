"""sim-bridge: a kinematic differential-drive rover that stands in for the real vehicle.

:mod:`sim_bridge.plant` is the pure plant model; the CAN and MAVLink nodes that put it on a
bus arrive with the link issues.
"""
