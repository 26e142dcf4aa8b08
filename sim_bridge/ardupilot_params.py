"""The simulated ArduPilot Rover's parameters, under ArduPilot's names and units.

The table a ground station lists (PARAM_REQUEST_LIST), reads and sets: what the simulated
vehicle models (speed and steering limits, its loop rate, the default telemetry rates, its
ids and frame), in ArduPilot's units (deg/s for steering, Hz for streams). The vehicle
reads its limits from here on every loop, so a PARAM_SET takes effect at once, as on the
real autopilot. ArduPilot 4.8 names the stream rates of its first MAVLink port ``MAV1_*``
(older firmware: ``SR0_*``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sim_bridge.ardupilot_response import Limits
from sim_bridge.config import MavlinkVehicleParams

__all__ = ["STREAM_GROUPS", "limits_of", "vehicle_parameters"]

#: MAV_DATA_STREAM id → (the parameter holding its rate, the messages it carries)
STREAM_GROUPS: dict[int, tuple[str, tuple[str, ...]]] = {
    2: ("MAV1_EXT_STAT", ("SYS_STATUS",)),  # MAV_DATA_STREAM_EXTENDED_STATUS
    6: ("MAV1_POSITION", ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")),  # POSITION
    10: ("MAV1_EXTRA1", ("ATTITUDE",)),  # MAV_DATA_STREAM_EXTRA1
}
#: REQUEST_DATA_STREAM's "all streams"
ALL_STREAMS = 0


def vehicle_parameters(p: MavlinkVehicleParams, modes: Mapping[str, int]) -> dict[str, float]:
    """The parameter table a vehicle with these settings starts with, sorted by name."""
    table = {
        "ATC_ACCEL_MAX": p.accel_max_mps2,
        "ATC_DECEL_MAX": p.decel_max_mps2,
        "ATC_STR_ACC_MAX": math.degrees(p.turn_accel_max_radps2),
        "ATC_STR_DEC_MAX": math.degrees(p.turn_decel_max_radps2),
        "ATC_STR_RAT_MAX": math.degrees(p.max_turn_rate_radps),
        "CRUISE_SPEED": p.max_speed_mps,
        "FRAME_CLASS": 1.0,  # rover
        "FRAME_TYPE": 0.0,
        "INITIAL_MODE": float(modes[p.initial_mode]),
        "SCHED_LOOP_RATE": p.loop_rate_hz,
        "SERVO1_FUNCTION": 73.0,  # throttle left
        "SERVO3_FUNCTION": 74.0,  # throttle right
        "SYSID_THISMAV": float(p.system_id),
        "WP_SPEED": p.max_speed_mps,
    }
    for rate_param, _ in STREAM_GROUPS.values():
        table[rate_param] = p.stream_rate_hz
    return dict(sorted(table.items()))


def limits_of(table: Mapping[str, float]) -> Limits:
    """The controllers' limits in SI units from the parameter table."""
    return Limits(
        max_speed_mps=table["WP_SPEED"],
        max_turn_rate_radps=math.radians(table["ATC_STR_RAT_MAX"]),
        accel_mps2=table["ATC_ACCEL_MAX"],
        decel_mps2=table["ATC_DECEL_MAX"],
        turn_accel_radps2=math.radians(table["ATC_STR_ACC_MAX"]),
        turn_decel_radps2=math.radians(table["ATC_STR_DEC_MAX"]),
    )
