"""Differential-drive kinematics and the vehicle's geometry and command limits.

Unicycle ↔ wheels, with wheel radius r and track width b (distance between the wheels'
contact points), written once in :func:`wheel_speeds` and :func:`body_twist` (floats or
numpy arrays)::

    ω_left  = (v − ω·b/2)/r        v = r·(ω_right + ω_left)/2
    ω_right = (v + ω·b/2)/r        ω = r·(ω_right − ω_left)/b

The limits are applied by :class:`rover_driver.control.limiter.CommandLimiter`;
:func:`within_limits` tightens them to what the vehicle itself says it does (ArduPilot's
ATC_* parameters, :mod:`rover_driver.links.ardupilot_limits`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass

from rover_driver.control.xp import Real
from rover_driver.params import param
from rover_driver.types import Twist, VehicleLimit, WheelSpeeds


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Geometry and command limits of a differential-drive rover (defaults: a small rover)."""

    wheel_radius_m: float = param(0.10, unit="m", gt=0.0, le=5.0, description="drive wheel radius")
    track_width_m: float = param(
        0.50, unit="m", gt=0.0, le=20.0, description="distance between the drive wheels"
    )
    max_speed_mps: float = param(1.5, unit="m/s", gt=0.0, le=50.0, description="limit on |v|")
    max_yaw_rate_radps: float = param(
        3.0, unit="rad/s", gt=0.0, le=50.0, description="limit on |ω|"
    )
    max_wheel_speed_radps: float = param(
        25.0, unit="rad/s", gt=0.0, le=1000.0, description="limit on each wheel's |angular speed|"
    )
    max_accel_mps2: float = param(
        1.0, unit="m/s²", gt=0.0, le=100.0, description="limit on the rise of |v|"
    )
    max_decel_mps2: float = param(
        2.0, unit="m/s²", gt=0.0, le=100.0, description="limit on the fall of |v| (braking)"
    )
    max_yaw_accel_radps2: float = param(
        6.0, unit="rad/s²", gt=0.0, le=1000.0, description="limit on the change of ω"
    )

    @classmethod
    def unlimited(cls, wheel_radius_m: float = 0.10, track_width_m: float = 0.50) -> VehicleParams:
        """The paper's ideal unicycle: geometry only, every limit infinite (offline use)."""
        inf = math.inf
        return cls(wheel_radius_m, track_width_m, inf, inf, inf, inf, inf, inf)


#: the words for each limit a vehicle can tighten, in the lines that say so
_LIMIT_NAMES = {
    "max_speed_mps": "speed",
    "max_yaw_rate_radps": "yaw rate",
    "max_accel_mps2": "acceleration",
    "max_decel_mps2": "deceleration",
    "max_yaw_accel_radps2": "yaw acceleration",
}


def within_limits(
    vehicle: VehicleParams, limits: Iterable[VehicleLimit]
) -> tuple[VehicleParams, list[str]]:
    """``vehicle`` with each limit the tighter of its own and the vehicle's, and one line for
    each the vehicle tightened ("yaw acceleration limited to 2.09 rad/s² by ATC_STR_ACC_MAX =
    120 deg/s² ([vehicle] max_yaw_accel_radps2 = 3)"); a looser bound changes nothing."""
    units = {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(VehicleParams)}
    tighter: dict[str, float] = {}
    lines: list[str] = []
    for limit in limits:
        if limit.key not in _LIMIT_NAMES:
            raise ValueError(f"{limit.key!r} is not a limit a vehicle can tighten")
        configured = float(getattr(vehicle, limit.key))
        if limit.value < tighter.get(limit.key, configured):
            tighter[limit.key] = limit.value
            lines.append(
                f"{_LIMIT_NAMES[limit.key]} limited to {limit.value:.3g} {units[limit.key]} by "
                f"{limit.source} ([vehicle] {limit.key} = {configured:g})"
            )
    return dataclasses.replace(vehicle, **tighter), lines


def wheel_speeds(
    v: Real, omega: Real, wheel_radius_m: float, track_width_m: float
) -> tuple[Real, Real]:
    """(ω_left, ω_right) in rad/s for the body twist (v, ω)."""
    spin: Real = omega * (0.5 * track_width_m)
    left: Real = (v - spin) / wheel_radius_m
    right: Real = (v + spin) / wheel_radius_m
    return left, right


def body_twist(
    left: Real, right: Real, wheel_radius_m: float, track_width_m: float
) -> tuple[Real, Real]:
    """(v, ω) of the body for wheel speeds (ω_left, ω_right) in rad/s."""
    v: Real = 0.5 * wheel_radius_m * (right + left)
    omega: Real = wheel_radius_m * (right - left) / track_width_m
    return v, omega


def twist_to_wheels(twist: Twist, wheel_radius_m: float, track_width_m: float) -> WheelSpeeds:
    return WheelSpeeds(*wheel_speeds(twist.v, twist.omega, wheel_radius_m, track_width_m))


def wheels_to_twist(wheels: WheelSpeeds, wheel_radius_m: float, track_width_m: float) -> Twist:
    return Twist(*body_twist(wheels.left, wheels.right, wheel_radius_m, track_width_m))
