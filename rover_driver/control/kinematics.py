"""Differential-drive kinematics and the command limits of the vehicle.

Unicycle ↔ wheels, with wheel radius r and track width b (distance between the wheels'
contact points)::

    ω_left  = (v − ω·b/2)/r        v = r·(ω_right + ω_left)/2
    ω_right = (v + ω·b/2)/r        ω = r·(ω_right − ω_left)/b

:class:`CommandLimiter` turns a desired (v, ω) into one the vehicle may execute, in this
order:

1. a non-finite request becomes (0, 0): brake;
2. |v| ≤ ``max_speed_mps`` and |ω| ≤ ``max_yaw_rate_radps``, each clamped on its own;
3. both wheels within ``max_wheel_speed_radps``: v and ω are scaled down *together*, so
   the commanded curvature ω/v is kept;
4. acceleration: v moves towards the request by at most ``max_accel_mps2``·dt (or
   ``max_decel_mps2``·dt when the request is slower than the last command), ω by at most
   ``max_yaw_accel_radps2``·dt;
5. if that rate-limited point breaks a wheel limit (it can, at a corner of the box), it is
   pulled back along the straight line from the last command, which satisfied every limit.

So every output satisfies every limit, whatever the input (NaN, ±inf, 1e308, any dt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from rover_driver.params import param
from rover_driver.types import Twist, WheelSpeeds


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


def twist_to_wheels(twist: Twist, wheel_radius_m: float, track_width_m: float) -> WheelSpeeds:
    half_track = 0.5 * track_width_m
    return WheelSpeeds(
        left=(twist.v - twist.omega * half_track) / wheel_radius_m,
        right=(twist.v + twist.omega * half_track) / wheel_radius_m,
    )


def wheels_to_twist(wheels: WheelSpeeds, wheel_radius_m: float, track_width_m: float) -> Twist:
    return Twist(
        v=0.5 * wheel_radius_m * (wheels.right + wheels.left),
        omega=wheel_radius_m * (wheels.right - wheels.left) / track_width_m,
    )


def _clamp(value: float, limit: float) -> float:
    return -limit if value < -limit else (limit if value > limit else value)


def _step_towards(current: float, target: float, max_step: float) -> float:
    if target > current + max_step:
        return current + max_step
    if target < current - max_step:
        return current - max_step
    return target


@dataclass(frozen=True, slots=True)
class LimitedCommand:
    """What the vehicle is sent: the twist, the same as wheel speeds, and what limited it."""

    twist: Twist
    wheels: WheelSpeeds
    saturated: bool  # a speed or wheel limit cut the request
    rate_limited: bool  # an acceleration limit held the command back


class CommandLimiter:
    """Applies :class:`VehicleParams` to desired twists; remembers the last command sent."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self._last = Twist(0.0, 0.0)

    @property
    def last(self) -> Twist:
        return self._last

    def reset(self, twist: Twist | None = None) -> None:
        """Set the command the next acceleration limit starts from (default: at rest)."""
        self._last = Twist(0.0, 0.0)
        if twist is not None:
            self._last = self._within_speed_limits(twist)[0]

    def limit(self, desired: Twist, dt: float) -> LimitedCommand:
        """The command to send ``dt`` seconds after the previous one."""
        p = self.params
        if not (math.isfinite(desired.v) and math.isfinite(desired.omega)):
            desired = Twist(0.0, 0.0)
        target, saturated = self._within_speed_limits(desired)

        if not (dt > 0.0):  # also NaN: no time has passed, nothing may change
            dt = 0.0
        last = self._last
        v_step = (p.max_decel_mps2 if abs(target.v) < abs(last.v) else p.max_accel_mps2) * dt
        omega_step = p.max_yaw_accel_radps2 * dt
        command = Twist(
            _step_towards(last.v, target.v, v_step),
            _step_towards(last.omega, target.omega, omega_step),
        )
        rate_limited = command != target
        command = self._pull_back_into_wheel_limits(last, command)

        wheels = twist_to_wheels(command, p.wheel_radius_m, p.track_width_m)
        wheels = WheelSpeeds(  # guard against the last bit of rounding
            _clamp(wheels.left, p.max_wheel_speed_radps),
            _clamp(wheels.right, p.max_wheel_speed_radps),
        )
        self._last = command
        return LimitedCommand(command, wheels, saturated, rate_limited)

    def _within_speed_limits(self, desired: Twist) -> tuple[Twist, bool]:
        p = self.params
        v = _clamp(desired.v, p.max_speed_mps)
        omega = _clamp(desired.omega, p.max_yaw_rate_radps)
        wheels = twist_to_wheels(Twist(v, omega), p.wheel_radius_m, p.track_width_m)
        fastest = max(abs(wheels.left), abs(wheels.right))
        if fastest > p.max_wheel_speed_radps:
            scale = p.max_wheel_speed_radps / fastest
            v, omega = v * scale, omega * scale
        limited = Twist(v, omega)
        return limited, limited != desired

    def _pull_back_into_wheel_limits(self, start: Twist, end: Twist) -> Twist:
        """The point furthest along start → end whose wheels are within limits (start is)."""
        p = self.params
        w_max = p.max_wheel_speed_radps
        w_start = twist_to_wheels(start, p.wheel_radius_m, p.track_width_m)
        w_end = twist_to_wheels(end, p.wheel_radius_m, p.track_width_m)
        fraction = 1.0
        for a, b in ((w_start.left, w_end.left), (w_start.right, w_end.right)):
            if abs(b) > w_max:
                bound = math.copysign(w_max, b)
                fraction = min(fraction, max(0.0, (bound - a) / (b - a)))
        if fraction >= 1.0:
            return end
        return replace(
            end,
            v=start.v + fraction * (end.v - start.v),
            omega=start.omega + fraction * (end.omega - start.omega),
        )
