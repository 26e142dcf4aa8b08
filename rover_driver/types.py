"""Values that cross module boundaries: frozen, slotted dataclasses in SI units.

Frame convention (see docs/controller.md, "Frames and units"): one planar world frame, x and y in
metres, heading θ in radians measured from +x towards +y, so ẋ = v cos θ, ẏ = v sin θ,
θ̇ = ω. MAVLink LOCAL_NED maps onto it as x = north, y = east, θ = yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A measured planar pose.

    ``t`` is the time of measurement in seconds on the source's clock (the vehicle's
    boot time, the simulator's clock), not the time the driver received it.
    """

    t: float
    x: float
    y: float
    theta: float

    def is_finite(self) -> bool:
        return (
            math.isfinite(self.t)
            and math.isfinite(self.x)
            and math.isfinite(self.y)
            and math.isfinite(self.theta)
        )


@dataclass(frozen=True, slots=True)
class Twist:
    """A unicycle velocity command: forward speed ``v`` (m/s), yaw rate ``omega`` (rad/s)."""

    v: float
    omega: float


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Angular speeds of the left and right drive wheels in rad/s (positive drives forward)."""

    left: float
    right: float


@dataclass(frozen=True, slots=True)
class Reference:
    """The desired position of the rover at trajectory time ``t`` and its derivatives.

    Position in m, velocity in m/s, acceleration in m/s².
    """

    t: float
    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float

    def is_finite(self) -> bool:
        return all(
            math.isfinite(value)
            for value in (self.t, self.x, self.y, self.vx, self.vy, self.ax, self.ay)
        )


class DriverState(IntEnum):
    """The driver's state, as the service runs it and the links report it to the vehicle.

    The values are the wire values of the CAN ``DriverHeartbeat.State`` signal.
    """

    IDLE = 0
    WAITING_FOR_LINK = 1
    WAITING_FOR_POSE = 2
    TRACKING = 3
    FINISHED = 4
    FAILSAFE = 5


@dataclass(frozen=True, slots=True)
class VehicleLimit:
    """A bound the vehicle itself puts on what it does with a setpoint, as read from it
    (ArduPilot's ATC_STR_ACC_MAX, ...): the ``[vehicle]`` key it bounds, the bound in that
    key's unit, and where it comes from as the vehicle said it."""

    key: str  # e.g. "max_yaw_accel_radps2"
    value: float  # in the key's unit (rad/s², m/s², ...)
    source: str  # e.g. "ATC_STR_ACC_MAX = 120 deg/s²"
