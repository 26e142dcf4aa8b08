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

So every output satisfies every limit, whatever the input (NaN, ±inf, 1e308, any dt). A
``dt`` that is not positive and finite counts as no time passed: the last command holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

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


class LimitedCommand(NamedTuple):
    """What the vehicle is sent: (v, ω), the same as wheel speeds, and what limited it.

    Plain numbers (built every period); :attr:`twist` and :attr:`wheels` make the value
    objects the links take, only for the one that is sent."""

    v: float
    omega: float
    left: float  # wheel angular speeds, rad/s
    right: float
    saturated: bool  # a speed or wheel limit cut the request
    rate_limited: bool  # an acceleration limit held the command back

    @property
    def twist(self) -> Twist:
        return Twist(self.v, self.omega)

    @property
    def wheels(self) -> WheelSpeeds:
        return WheelSpeeds(self.left, self.right)


class CommandLimiter:
    """Applies :class:`VehicleParams` to desired twists; remembers the last command sent.

    Runs once per control period, so it works on plain floats and builds only its outputs.
    """

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self._last_v = 0.0
        self._last_omega = 0.0

    @property
    def last(self) -> Twist:
        return Twist(self._last_v, self._last_omega)

    def reset(self, twist: Twist | None = None) -> None:
        """Set the command the next acceleration limit starts from (default: at rest)."""
        self._last_v = self._last_omega = 0.0
        if twist is not None and math.isfinite(twist.v) and math.isfinite(twist.omega):
            self._last_v, self._last_omega = self._within_speed_limits(twist.v, twist.omega)

    def limit(self, desired: Twist, dt: float) -> LimitedCommand:
        """The command to send ``dt`` seconds after the previous one."""
        return self.limit_values(desired.v, desired.omega, dt)

    def limit_values(self, v: float, omega: float, dt: float) -> LimitedCommand:
        """:meth:`limit` for a desired (v, ω) given as numbers (the service's hot path)."""
        p = self.params
        if not math.isfinite(v + omega):
            v = omega = 0.0
        # steps 2 and 3 (as _within_speed_limits, inline: this runs every period)
        v_max, omega_max = p.max_speed_mps, p.max_yaw_rate_radps
        target_v = -v_max if v < -v_max else (v_max if v > v_max else v)
        target_omega = (
            -omega_max if omega < -omega_max else (omega_max if omega > omega_max else omega)
        )
        fastest = (abs(target_v) + abs(target_omega * 0.5 * p.track_width_m)) / p.wheel_radius_m
        if fastest > p.max_wheel_speed_radps:
            scale = p.max_wheel_speed_radps / fastest
            target_v, target_omega = target_v * scale, target_omega * scale
        saturated = target_v != v or target_omega != omega

        if not (dt > 0.0 and math.isfinite(dt)):  # no (believable) time passed: hold
            dt = 0.0
        last_v, last_omega = self._last_v, self._last_omega
        # with an infinite limit and dt = 0 the step is NaN, every comparison below is
        # False and the target passes: "no limit" stays no limit
        v_step = (p.max_decel_mps2 if abs(target_v) < abs(last_v) else p.max_accel_mps2) * dt
        omega_step = p.max_yaw_accel_radps2 * dt
        if target_v > last_v + v_step:
            new_v = last_v + v_step
        elif target_v < last_v - v_step:
            new_v = last_v - v_step
        else:
            new_v = target_v
        if target_omega > last_omega + omega_step:
            new_omega = last_omega + omega_step
        elif target_omega < last_omega - omega_step:
            new_omega = last_omega - omega_step
        else:
            new_omega = target_omega
        rate_limited = new_v != target_v or new_omega != target_omega

        r, half_track, w_max = p.wheel_radius_m, 0.5 * p.track_width_m, p.max_wheel_speed_radps
        left = (new_v - new_omega * half_track) / r
        right = (new_v + new_omega * half_track) / r
        if abs(left) > w_max or abs(right) > w_max:
            # the rate-limited corner of the box broke a wheel limit: pull it back along the
            # line from the last command (which kept every limit) to the furthest point that
            # keeps them all
            last_left = (last_v - last_omega * half_track) / r
            last_right = (last_v + last_omega * half_track) / r
            fraction = min(
                _fraction_within(last_left, left, w_max), _fraction_within(last_right, right, w_max)
            )
            new_v = last_v + fraction * (new_v - last_v)
            new_omega = last_omega + fraction * (new_omega - last_omega)
            left = (new_v - new_omega * half_track) / r
            right = (new_v + new_omega * half_track) / r
            left = -w_max if left < -w_max else (w_max if left > w_max else left)
            right = -w_max if right < -w_max else (w_max if right > w_max else right)
        self._last_v, self._last_omega = new_v, new_omega
        return LimitedCommand(new_v, new_omega, left, right, saturated, rate_limited)

    def _within_speed_limits(self, v: float, omega: float) -> tuple[float, float]:
        """Steps 2 and 3: clamp |v| and |ω|, then scale both so the wheels are within limits."""
        p = self.params
        v = _clamp(v, p.max_speed_mps)
        omega = _clamp(omega, p.max_yaw_rate_radps)
        spin = omega * 0.5 * p.track_width_m
        fastest = (abs(v) + abs(spin)) / p.wheel_radius_m  # the faster wheel's |speed|
        if fastest > p.max_wheel_speed_radps:
            scale = p.max_wheel_speed_radps / fastest
            v, omega = v * scale, omega * scale
        return v, omega


def _clamp(value: float, limit: float) -> float:
    return -limit if value < -limit else (limit if value > limit else value)


def _step_towards(current: float, target: float, max_step: float) -> float:
    if target > current + max_step:
        return current + max_step
    if target < current - max_step:
        return current - max_step
    return target


def _fraction_within(start: float, end: float, limit: float) -> float:
    """The largest f in [0, 1] with |start + f·(end − start)| <= limit, given |start| <= limit
    (to rounding: a start a few ulps over the limit with end == start needs no pulling)."""
    if abs(end) <= limit or end == start:
        return 1.0
    return max(0.0, (math.copysign(limit, end) - start) / (end - start))
