"""The bounds ArduPilot Rover puts on a GUIDED setpoint, from its parameters (pure).

Rover's attitude controller (``AR_AttitudeControl``) limits what it does with a velocity and
turn-rate setpoint by these, whatever the setpoint asks (their documented meanings,
``libraries/APM_Control/AR_AttitudeControl.cpp``), each bounding a ``[vehicle]`` key:

* ATC_STR_RAT_MAX (deg/s; 0: no limit) → ``max_yaw_rate_radps``;
* ATC_STR_ACC_MAX (deg/s²; 0: no limit) and ATC_STR_DEC_MAX (deg/s²; 0: the same as
  ATC_STR_ACC_MAX) → ``max_yaw_accel_radps2``, the tighter of the two (the limiter has one
  limit for a turn rate that rises and one that falls);
* ATC_ACCEL_MAX (m/s²; 0: no limit) → ``max_accel_mps2``;
* ATC_DECEL_MAX (m/s²; 0: the same as ATC_ACCEL_MAX) → ``max_decel_mps2``.

A command beyond them is not executed as sent, so a controller that plans with the config's
looser limits plans for a vehicle that is not there (the shipped ArduPilot config once asked
3 rad/s² of a vehicle with ATC_STR_ACC_MAX = 120 °/s², 2.09 rad/s², and the aperiodic run's
RMS doubled on real SITL). The MAVLink link reads them on connect; the service plans with the
tighter of these and the config's (:func:`rover_driver.control.kinematics.within_limits`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from rover_driver.types import VehicleLimit

#: the parameters read, in the order they are asked for
LIMIT_PARAMETERS = (
    "ATC_STR_RAT_MAX",
    "ATC_STR_ACC_MAX",
    "ATC_STR_DEC_MAX",
    "ATC_ACCEL_MAX",
    "ATC_DECEL_MAX",
)


#: parameter → (the [vehicle] key it bounds, its unit, the factor to that key's unit)
_BOUNDS = {
    "ATC_STR_RAT_MAX": ("max_yaw_rate_radps", "deg/s", math.pi / 180.0),
    "ATC_STR_ACC_MAX": ("max_yaw_accel_radps2", "deg/s²", math.pi / 180.0),
    "ATC_STR_DEC_MAX": ("max_yaw_accel_radps2", "deg/s²", math.pi / 180.0),
    "ATC_ACCEL_MAX": ("max_accel_mps2", "m/s²", 1.0),
    "ATC_DECEL_MAX": ("max_decel_mps2", "m/s²", 1.0),
}


def _bound(values: Mapping[str, float | None], name: str) -> float | None:
    value = values.get(name)
    return value if value is not None and math.isfinite(value) and value > 0.0 else None


def limits_from_parameters(values: Mapping[str, float | None]) -> tuple[VehicleLimit, ...]:
    """The bounds in ``values`` (parameter → value, None: the vehicle did not answer); a
    parameter that is 0 (no limit, or for ATC_STR_DEC_MAX: ATC_STR_ACC_MAX's), missing or not
    finite bounds nothing, except ATC_DECEL_MAX = 0, which is ATC_ACCEL_MAX's."""
    limits: list[VehicleLimit] = []
    for name, (key, unit, factor) in _BOUNDS.items():
        value = _bound(values, name)
        if value is not None:
            limits.append(VehicleLimit(key, float(value) * factor, f"{name} = {value:g} {unit}"))
    accel = _bound(values, "ATC_ACCEL_MAX")
    if values.get("ATC_DECEL_MAX") == 0.0 and accel is not None:
        source = f"ATC_DECEL_MAX = 0 (ATC_ACCEL_MAX = {accel:g} m/s²)"
        limits.append(VehicleLimit("max_decel_mps2", float(accel), source))
    return tuple(limits)
