"""How ArduPilot Rover's GUIDED speed and turn-rate controllers answer a setpoint.

Pure maths, no clock and no I/O: the simulated vehicle (:mod:`sim_bridge.mavlink_node`)
steps it once per vehicle loop, the calibration benchmark drives it with recorded
commands. Each channel (forward speed, turn rate) is the model fitted to the recording of
real ArduPilot Rover 4.8 (skid-steer SITL) in ``../shared/data/ardupilot-rover-skid/``
(``summary.md``, section 1, the *estimate* fits: what the autopilot reports)::

    command → dead time → slew-rate limit → linear lag → reported value

* the slew-rate limit is the controller's acceleration limit from the vehicle's parameters
  (ATC_ACCEL_MAX / ATC_DECEL_MAX in m/s², ATC_STR_ACC_MAX / ATC_STR_DEC_MAX in deg/s²; a
  deceleration limit of 0 means "same as the acceleration"); "accelerating" is the
  magnitude growing, as in ArduPilot's ``AR_AttitudeControl``;
* the lag is first order for speed and second order for turn rate, each with a
  steady-state gain. Speed: ``summary.md``'s estimate fit re-fitted through this vehicle's
  own 50 Hz loop (which adds the 0–20 ms wait for the next loop that the fits had in their
  dead time): 40 ms (whole loops), gain 1.02, τ 0.14 s. Turn rate: the *truth* fit of
  sequence c (dead time 1 ms, ωn 36.8 rad/s, ζ 0.14, gain 1.002), because it moves the
  heading, and ATTITUDE's heading follows the truth; the reported yaw rate lags it
  (:mod:`sim_bridge.ardupilot_estimate`, with the reported heading's offset).
  ``python -m benchmarks.ardupilot_calibration`` prints the open-loop table,
  ``python -m benchmarks.ardupilot_closed_loop`` the closed-loop one;
* the command itself is first clamped to WP_SPEED and ATC_STR_RAT_MAX (deg/s).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from rover_driver.params import param
from rover_driver.types import Twist

__all__ = ["ChannelResponse", "GuidedResponse", "Limits", "ResponseParams"]


@dataclass(frozen=True, slots=True)
class ResponseParams:
    """``[simulator.mavlink.response]``: the fitted dynamics and the estimate's lags
    (defaults: the recording's fits, the vehicle loop's own 0–20 ms sampling of the setpoint
    taken out of the dead time)."""

    speed_delay_s: float = param(
        0.040, unit="s", ge=0.0, le=2.0, description="speed: dead time after the vehicle loop"
    )
    speed_gain: float = param(1.02, gt=0.0, le=10.0, description="speed: steady-state gain")
    speed_time_constant_s: float = param(
        0.14, unit="s", ge=0.0, le=10.0, description="speed: first-order lag"
    )
    speed_natural_frequency_radps: float = param(
        0.0,
        unit="rad/s",
        ge=0.0,
        le=1000.0,
        description="speed: second-order ωn instead of the first-order lag; 0: first order",
    )
    speed_damping: float = param(
        1.0, ge=0.01, le=10.0, description="speed: second-order damping ratio ζ"
    )
    turn_delay_s: float = param(
        0.0, unit="s", ge=0.0, le=2.0, description="turn rate: dead time after the vehicle loop"
    )
    turn_gain: float = param(1.002, gt=0.0, le=10.0, description="turn rate: steady-state gain")
    turn_natural_frequency_radps: float = param(
        36.8, unit="rad/s", gt=0.0, le=1000.0, description="turn rate: second-order ωn"
    )
    turn_damping: float = param(
        0.14, ge=0.01, le=10.0, description="turn rate: second-order damping ratio ζ"
    )
    turn_rate_lag_s: float = param(
        0.04,
        unit="s",
        ge=0.0,
        le=1.0,
        description="ATTITUDE yawspeed reported this late against the heading's rate",
    )
    heading_offset_rad: float = param(
        0.018,
        unit="rad",
        ge=-0.5,
        le=0.5,
        description="ATTITUDE yaw reported this much above the heading the rover drives",
    )


@dataclass(frozen=True, slots=True)
class Limits:
    """The vehicle parameters the controllers obey, in SI units."""

    max_speed_mps: float  # WP_SPEED
    max_turn_rate_radps: float  # ATC_STR_RAT_MAX
    accel_mps2: float  # ATC_ACCEL_MAX
    decel_mps2: float  # ATC_DECEL_MAX (0: = accel)
    turn_accel_radps2: float  # ATC_STR_ACC_MAX
    turn_decel_radps2: float  # ATC_STR_DEC_MAX (0: = accel)


def slew(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move ``current`` towards ``target`` by at most ``accel·dt`` while its magnitude grows
    (or it changes sign) and ``decel·dt`` while it shrinks; a limit ≤ 0 is no limit."""
    growing = abs(target) > abs(current) or current * target < 0.0
    rate = accel if growing else decel
    if rate <= 0.0:
        return target
    step = rate * dt
    return current + min(max(target - current, -step), step)


class ChannelResponse:
    """One channel: dead time, slew limit, then a first-order (``natural_frequency`` None)
    or second-order lag with ``gain``. :meth:`step` takes the held command over ``dt``."""

    def __init__(
        self,
        *,
        delay_s: float,
        gain: float,
        time_constant_s: float = 0.0,
        natural_frequency_radps: float | None = None,
        damping: float = 1.0,
    ) -> None:
        self.delay_s = delay_s
        self.gain = gain
        self.time_constant_s = time_constant_s
        self.natural_frequency_radps = natural_frequency_radps
        self.damping = damping
        self._queue: deque[tuple[float, float]] = deque()
        self._t = 0.0
        self._delayed = 0.0
        self.limited = 0.0  # after the slew limit
        self.value = 0.0  # the output
        self._rate = 0.0  # its derivative (second order)

    def step(self, command: float, dt: float, accel: float, decel: float) -> float:
        self._queue.append((self._t + self.delay_s, command))
        while self._queue and self._queue[0][0] <= self._t + 1e-9:  # due by this step's start
            self._delayed = self._queue.popleft()[1]
        self._t += dt
        self.limited = slew(self.limited, self._delayed, accel, decel, dt)
        target = self.gain * self.limited
        wn = self.natural_frequency_radps
        if wn is None:
            if self.time_constant_s <= 0.0:
                self.value = target
            else:
                self.value = target + (self.value - target) * math.exp(-dt / self.time_constant_s)
            return self.value
        substeps = max(1, math.ceil(dt * wn / 0.05))  # semi-implicit Euler, stable at ωn·h ≪ 1
        h = dt / substeps
        for _ in range(substeps):
            accel_now = wn * wn * (target - self.value) - 2.0 * self.damping * wn * self._rate
            self._rate += accel_now * h
            self.value += self._rate * h
        return self.value

    def reset(self) -> None:
        self._queue.clear()
        self._delayed = self.limited = self.value = self._rate = 0.0


class GuidedResponse:
    """Rover's GUIDED "turn rate and speed" target followed by its two controllers."""

    def __init__(self, params: ResponseParams | None = None) -> None:
        p = self.params = params or ResponseParams()
        self.speed = ChannelResponse(
            delay_s=p.speed_delay_s,
            gain=p.speed_gain,
            time_constant_s=p.speed_time_constant_s,
            natural_frequency_radps=p.speed_natural_frequency_radps or None,
            damping=p.speed_damping,
        )
        self.turn = ChannelResponse(
            delay_s=p.turn_delay_s,
            gain=p.turn_gain,
            natural_frequency_radps=p.turn_natural_frequency_radps,
            damping=p.turn_damping,
        )

    def step(self, target: Twist, limits: Limits, dt: float) -> Twist:
        """The reported (speed, turn rate) after ``dt`` with ``target`` held."""
        speed = min(max(target.v, -limits.max_speed_mps), limits.max_speed_mps)
        turn = min(max(target.omega, -limits.max_turn_rate_radps), limits.max_turn_rate_radps)
        v = self.speed.step(speed, dt, limits.accel_mps2, limits.decel_mps2 or limits.accel_mps2)
        omega = self.turn.step(
            turn, dt, limits.turn_accel_radps2, limits.turn_decel_radps2 or limits.turn_accel_radps2
        )  # (ArduPilot: a deceleration limit of 0 is the acceleration limit)
        return Twist(v, omega)

    def reset(self) -> None:
        """Standing still (disarmed, or a mode without motion)."""
        self.speed.reset()
        self.turn.reset()
