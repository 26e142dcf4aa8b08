"""The command limiter: a desired (v, ω) → one the vehicle may execute, in three stages.

As ros2_control's ``speed_limiter`` composes ``limit_velocity``, ``limit_acceleration`` and
``limit_jerk``, :class:`CommandLimiter` runs three small pure functions of plain floats:

1. :func:`limit_speed` — a non-finite request becomes (0, 0) (brake); then
   |v| ≤ ``max_speed_mps`` and |ω| ≤ ``max_yaw_rate_radps``, each clamped on its own;
2. :func:`limit_wheels` — both wheels within ``max_wheel_speed_radps``: v and ω are scaled
   down *together*, so the commanded curvature ω/v is kept;
3. :func:`limit_acceleration` — v moves towards the request by at most
   ``max_accel_mps2``·dt (``max_decel_mps2``·dt when the request is slower than the last
   command), ω by at most ``max_yaw_accel_radps2``·dt; a rate-limited point that breaks a
   wheel limit (it can, at a corner of the box) is pulled back along the straight line from
   the last command, which satisfied every limit.

So every output satisfies every limit, whatever the input (NaN, ±inf, 1e308, any dt). A
``dt`` that is not positive and finite counts as no time passed: the last command holds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from rover_driver.control.kinematics import VehicleParams, wheel_speeds
from rover_driver.types import Twist, WheelSpeeds

_isfinite = math.isfinite  # bound once: the hot path calls it every period


class LimitedCommand(NamedTuple):
    """What the vehicle is sent: (v, ω), the same as wheel speeds, and what limited it.

    Plain numbers (built every period); :attr:`twist` and :attr:`wheels` make the value
    objects the links take, only for the one that is sent."""

    v: float
    omega: float
    left: float  # wheel angular speeds, rad/s
    right: float
    saturated: bool  # a speed or wheel limit (or the brake, for a non-finite one) cut the request
    rate_limited: bool  # an acceleration limit held the command back

    @property
    def twist(self) -> Twist:
        return Twist(self.v, self.omega)

    @property
    def wheels(self) -> WheelSpeeds:
        return WheelSpeeds(self.left, self.right)


def limit_speed(v: float, omega: float, p: VehicleParams) -> tuple[float, float]:
    """Stage 1: a NaN or ±inf anywhere brakes; |v| and |ω| are clamped, each on its own."""
    if not _isfinite(v + omega):
        return 0.0, 0.0
    v_max, omega_max = p.max_speed_mps, p.max_yaw_rate_radps
    return (
        -v_max if v < -v_max else (v_max if v > v_max else v),
        -omega_max if omega < -omega_max else (omega_max if omega > omega_max else omega),
    )


#: a wheel speed this share over its limit is on it (rounding): a command held on the wheel
#: limit is not pulled back by a ratio of rounding errors
WHEEL_LIMIT_ROUNDING = 1e-12


def limit_wheels(v: float, omega: float, p: VehicleParams) -> tuple[float, float]:
    """Stage 2: v and ω scaled together until the faster wheel is within its limit."""
    fastest = (abs(v) + abs(omega * 0.5 * p.track_width_m)) / p.wheel_radius_m
    if fastest > p.max_wheel_speed_radps:
        scale = p.max_wheel_speed_radps / fastest
        return v * scale, omega * scale
    return v, omega


def limit_acceleration(
    v: float, omega: float, last_v: float, last_omega: float, dt: float, p: VehicleParams
) -> tuple[float, float, float, float]:
    """Stage 3: (v, ω, ω_left, ω_right) at most ``max_accel_mps2``·dt (``max_decel_mps2``·dt
    when slowing down) and ``max_yaw_accel_radps2``·dt from the last command, pulled back
    towards it until both wheels are within their limit. With an infinite limit and dt = 0
    the step is NaN, every comparison is False and the target passes: "no limit" stays no
    limit."""
    v_step = (p.max_decel_mps2 if abs(v) < abs(last_v) else p.max_accel_mps2) * dt
    omega_step = p.max_yaw_accel_radps2 * dt
    if v > last_v + v_step:
        v = last_v + v_step
    elif v < last_v - v_step:
        v = last_v - v_step
    if omega > last_omega + omega_step:
        omega = last_omega + omega_step
    elif omega < last_omega - omega_step:
        omega = last_omega - omega_step
    r, b, w_max = p.wheel_radius_m, p.track_width_m, p.max_wheel_speed_radps
    left, right = wheel_speeds(v, omega, r, b)
    within = w_max * (1.0 + WHEEL_LIMIT_ROUNDING)
    if abs(left) <= within and abs(right) <= within:  # (on the limit to rounding: clamped)
        left = -w_max if left < -w_max else (w_max if left > w_max else left)
        right = -w_max if right < -w_max else (w_max if right > w_max else right)
        return v, omega, left, right
    # the rate-limited corner of the box broke a wheel limit: pull it back along the line
    # from the last command (which kept every limit) to the furthest point that keeps them all
    last_left, last_right = wheel_speeds(last_v, last_omega, r, b)
    fraction = min(
        _fraction_within(last_left, left, w_max), _fraction_within(last_right, right, w_max)
    )
    v = last_v + fraction * (v - last_v)
    omega = last_omega + fraction * (omega - last_omega)
    left, right = wheel_speeds(v, omega, r, b)
    left = -w_max if left < -w_max else (w_max if left > w_max else left)
    right = -w_max if right < -w_max else (w_max if right > w_max else right)
    return v, omega, left, right


def _fraction_within(start: float, end: float, limit: float) -> float:
    """The largest f in [0, 1] with |start + f·(end − start)| <= limit, given |start| <= limit
    (to rounding: an end within ``WHEEL_LIMIT_ROUNDING`` of the limit needs no pulling —
    with start and end both on the limit, f would be a ratio of rounding errors)."""
    if abs(end) <= limit * (1.0 + WHEEL_LIMIT_ROUNDING) or end == start:
        return 1.0
    return max(0.0, (math.copysign(limit, end) - start) / (end - start))


class CommandLimiter:
    """Applies :class:`VehicleParams` to desired twists; remembers the last command sent."""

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
        if twist is not None:
            v, omega = limit_speed(twist.v, twist.omega, self.params)
            self._last_v, self._last_omega = limit_wheels(v, omega, self.params)

    def limit(self, desired: Twist, dt: float) -> LimitedCommand:
        """The command to send ``dt`` seconds after the previous one."""
        return self.limit_values(desired.v, desired.omega, dt)

    def limit_values(self, v: float, omega: float, dt: float) -> LimitedCommand:
        """:meth:`limit` for a desired (v, ω) given as numbers (the hot path)."""
        p = self.params
        speed_v, speed_omega = limit_speed(v, omega, p)
        target_v, target_omega = limit_wheels(speed_v, speed_omega, p)
        saturated = target_v != v or target_omega != omega  # NaN ≠ anything: braked counts
        if not (dt > 0.0 and _isfinite(dt)):  # no (believable) time passed: hold
            dt = 0.0
        new_v, new_omega, left, right = limit_acceleration(
            target_v, target_omega, self._last_v, self._last_omega, dt, p
        )
        self._last_v, self._last_omega = new_v, new_omega
        rate_limited = new_v != target_v or new_omega != target_omega
        return LimitedCommand(new_v, new_omega, left, right, saturated, rate_limited)
