"""A drivetrain the driver was not told about: how a (v, ω) command becomes motion.

Every real motor controller ramps (ODrive's ``vel_ramp_rate``, ArduPilot's
ATC_ACCEL_MAX, a hobby ESC) and every drivetrain lags. :class:`ActuatorResponse` models
both channels (forward speed, turn rate) the same way, with the channel model of the
simulated ArduPilot (:class:`~sim_bridge.ardupilot_response.ChannelResponse`)::

    command → dead time → acceleration (slew) limit → first-order lag → × gain → motion

Pure maths, no clock: the tracking envelope (``python -m benchmarks.envelope``) steps it in
its vehicle loop, the simulated CAN rover and ODrive axes have the same knobs per wheel in
``[simulator.plant]`` (:class:`~sim_bridge.plant.PlantParams`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_driver.params import param
from rover_driver.types import Twist

from sim_bridge.ardupilot_response import ChannelResponse

__all__ = ["ActuatorParams", "ActuatorResponse"]


@dataclass(frozen=True, slots=True)
class ActuatorParams:
    """The response of both channels; the defaults are an ideal drivetrain."""

    time_constant_s: float = param(
        0.0, unit="s", ge=0.0, le=10.0, description="first-order lag of v and ω; 0: none"
    )
    dead_time_s: float = param(
        0.0, unit="s", ge=0.0, le=2.0, description="time from a command to its first effect"
    )
    accel_mps2: float = param(
        math.inf, unit="m/s²", gt=0.0, description="linear acceleration limit; inf: none"
    )
    yaw_accel_radps2: float = param(
        math.inf, unit="rad/s²", gt=0.0, description="yaw acceleration limit; inf: none"
    )
    speed_gain: float = param(1.0, gt=0.0, le=10.0, description="the rover moves gain·v")
    turn_gain: float = param(1.0, gt=0.0, le=10.0, description="the rover turns gain·ω")

    @property
    def ideal(self) -> bool:
        return self == ActuatorParams()


def _limit(value: float) -> float:
    """ChannelResponse's convention: a limit ≤ 0 is no limit."""
    return 0.0 if math.isinf(value) else value


class ActuatorResponse:
    """Both channels of :class:`ActuatorParams`; :meth:`step` holds a command over ``dt``."""

    def __init__(self, params: ActuatorParams) -> None:
        self.params = params
        self._speed = ChannelResponse(
            delay_s=params.dead_time_s,
            gain=params.speed_gain,
            time_constant_s=params.time_constant_s,
        )
        self._turn = ChannelResponse(
            delay_s=params.dead_time_s,
            gain=params.turn_gain,
            time_constant_s=params.time_constant_s,
        )
        self._accel = _limit(params.accel_mps2)
        self._yaw_accel = _limit(params.yaw_accel_radps2)

    def step(self, command: Twist, dt: float) -> Twist:
        """The rover's (v, ω) after ``dt`` with ``command`` held."""
        v = self._speed.step(command.v, dt, self._accel, self._accel)
        omega = self._turn.step(command.omega, dt, self._yaw_accel, self._yaw_accel)
        return Twist(v, omega)
