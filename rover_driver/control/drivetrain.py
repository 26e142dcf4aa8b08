"""A drivetrain the driver was not told about: how a (v, ω) command becomes motion.

Every real motor controller ramps (ODrive's ``vel_ramp_rate``, ArduPilot's ATC_ACCEL_MAX,
a hobby ESC) and every drivetrain lags. :class:`Drivetrain` models both channels (forward
speed, turn rate) the same way, per step of ``dt`` with the command held::

    command → dead time → acceleration (slew) limit → × gain → first-order lag → motion

exact for a held command: the slew moves at most ``accel·dt`` a step, the lag is the
exponential response (its end value, and its mean over the step that the exact unicycle
integrates). Written once for one rover (floats) and for many (``xp=numpy``): the offline
simulation (:mod:`rover_driver.app.simulation`), the batch simulator
(:mod:`rover_driver.control.batch`, so ``sweep`` and ``campaign`` reach it) and the
robustness envelope (``python -m benchmarks.envelope``) step the same model. The simulated
CAN rover and ODrive axes have the same knobs per wheel in ``[simulator.plant]``. Pure: no
clock, times come in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from rover_driver.control.xp import SCALAR, Real
from rover_driver.params import param

__all__ = ["Drivetrain", "DrivetrainParams", "lag_step", "ramped_lag_step", "slew_step"]


@dataclass(frozen=True, slots=True)
class DrivetrainParams:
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
        return self == DrivetrainParams()


def slew_step(current: Real, target: Real, max_step: float, xp: Any = SCALAR) -> Real:
    """``current`` moved towards ``target`` by at most ``max_step`` (inf: all the way)."""
    step = target - current
    return current + xp.where(
        step > max_step, max_step, xp.where(step < -max_step, -max_step, step)
    )


def lag_step(value: Real, goal: Real, dt: float, time_constant_s: float) -> tuple[Real, Real]:
    """A first-order lag from ``value`` towards a held ``goal`` over ``dt``: (its value at
    the end, its mean over the step), both exact; ``time_constant_s = 0``: at once."""
    if time_constant_s <= 0.0:
        return goal, goal
    decay = math.exp(-dt / time_constant_s)
    offset = value - goal
    return goal + offset * decay, goal + offset * (time_constant_s / dt * (1.0 - decay))


def _lag_linear(
    value: float, start: float, slope: float, h: float, tau: float
) -> tuple[float, float]:
    """A first-order lag from ``value`` driven by ``start + slope·s`` for ``s`` in [0, h]:
    (its value at ``h``, its integral over [0, h]), exact; ``tau = 0``: it is the input."""
    if tau <= 0.0:
        return start + slope * h, start * h + 0.5 * slope * h * h
    follow = value - start + slope * tau  # the transient's amplitude
    decay = math.exp(-h / tau)
    end = start + slope * (h - tau) + follow * decay
    return end, start * h + slope * h * (0.5 * h - tau) + follow * tau * (1.0 - decay)


def ramped_lag_step(
    value: float,
    ramped: float,
    target: float,
    max_rate: float,
    dt: float,
    tau: float,
    gain: float = 1.0,
) -> tuple[float, float, float]:
    """A motor controller's ramp into a first-order lag over ``dt``, both continuous: the
    ramp moves from ``ramped`` towards a held ``target`` at ``max_rate`` per s (inf: at
    once) and holds it once there; the lag follows ``gain`` × the ramp. Returns (the ramp's value at
    the end, the lag's value at the end, the lag's mean over the step), exact.

    Ramping the whole step's amount at its start (:func:`slew_step`, then
    :func:`lag_step`) leads a limited response by half a step: a rover simulated at 10 ms
    reads 5 ms less dead time than it has."""
    gap = target - ramped
    if gap == 0.0 or math.isinf(max_rate):
        end, mean = lag_step(value, gain * target, dt, tau)
        return target, end, mean
    ramp_s = min(abs(gap) / max_rate, dt)
    slope = math.copysign(max_rate, gap)
    mid, area = _lag_linear(value, gain * ramped, gain * slope, ramp_s, tau)
    reached = ramped + slope * ramp_s
    end, rest = _lag_linear(mid, gain * reached, 0.0, dt - ramp_s, tau)
    return reached, end, (area + rest) / dt


class Drivetrain:
    """One drivetrain (floats) or many (arrays, ``xp=numpy``) with the same parameters."""

    def __init__(self, params: DrivetrainParams, xp: Any = SCALAR) -> None:
        self.params = params
        self._xp = xp
        self._queue: deque[tuple[float, Real, Real]] = deque()  # (due s, v, ω)
        self._target: tuple[Real, Real] = (0.0, 0.0)  # after the dead time
        self._limited: tuple[Real, Real] = (0.0, 0.0)  # after the slew limits
        self.value: tuple[Real, Real] = (0.0, 0.0)  # (v, ω) the rover moves with now

    def step(self, t_s: float, v: Real, omega: Real, dt: float) -> tuple[Real, Real]:
        """The command (v, ω) sent at ``t_s`` and held for ``dt``: the mean (v, ω) the rover
        moves with over [t_s, t_s + dt)."""
        p, xp = self.params, self._xp
        self._queue.append((t_s + p.dead_time_s, v, omega))
        while self._queue and self._queue[0][0] <= t_s + 1e-12:  # due by this step's start
            self._target = self._queue.popleft()[1:]
        limited_v = slew_step(self._limited[0], self._target[0], p.accel_mps2 * dt, xp)
        limited_w = slew_step(self._limited[1], self._target[1], p.yaw_accel_radps2 * dt, xp)
        self._limited = (limited_v, limited_w)
        end_v, mean_v = lag_step(self.value[0], p.speed_gain * limited_v, dt, p.time_constant_s)
        end_w, mean_w = lag_step(self.value[1], p.turn_gain * limited_w, dt, p.time_constant_s)
        self.value = (end_v, end_w)
        return mean_v, mean_w
