"""The simulated rover: the exact unicycle plant behind motor controllers.

The plant maths (the closed-form step of eq. 4, the measurement) is
:mod:`rover_driver.control.unicycle`, shared with the offline and batch simulators.
:class:`SimulatedRover` wraps it with what a real rover adds (motor limits and lag,
disturbances, pose noise, command delay), seeded so every run is the same.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.drivetrain import ramped_lag_step
from rover_driver.control.kinematics import body_twist
from rover_driver.control.unicycle import PlantState, measure, step
from rover_driver.params import param
from rover_driver.types import Pose2D, Twist, WheelSpeeds

__all__ = [
    "DisturbanceParams",
    "PlantParams",
    "PlantState",
    "SimulatedRover",
    "measure",
    "step",
]


# --- the rover behind its motor controllers: wheels, disturbances, noise, delay ----------


@dataclass(frozen=True, slots=True)
class DisturbanceParams:
    """Additive disturbances on v and ω: constant + A·sin(2π·f·t) + N(0, σ²) per step."""

    v_constant_mps: float = param(0.0, unit="m/s", ge=-10.0, le=10.0, description="bias on v")
    v_amplitude_mps: float = param(0.0, unit="m/s", ge=0.0, le=10.0, description="sine on v")
    v_frequency_hz: float = param(0.1, unit="Hz", ge=0.0, le=100.0, description="its frequency")
    v_noise_std_mps: float = param(
        0.0, unit="m/s", ge=0.0, le=10.0, description="white noise on v, drawn every plant step"
    )
    omega_constant_radps: float = param(
        0.0, unit="rad/s", ge=-10.0, le=10.0, description="bias on ω"
    )
    omega_amplitude_radps: float = param(
        0.0, unit="rad/s", ge=0.0, le=10.0, description="sine on ω"
    )
    omega_frequency_hz: float = param(0.1, unit="Hz", ge=0.0, le=100.0, description="its frequency")
    omega_noise_std_radps: float = param(
        0.0, unit="rad/s", ge=0.0, le=10.0, description="white noise on ω, drawn every plant step"
    )


@dataclass(frozen=True, slots=True)
class PlantParams:
    """``[simulator.plant]``: the simulated rover's geometry, motors and imperfections."""

    wheel_radius_m: float = param(0.10, unit="m", gt=0.0, le=5.0, description="wheel radius")
    track_width_m: float = param(0.50, unit="m", gt=0.0, le=20.0, description="track width")
    max_wheel_speed_radps: float = param(
        30.0, unit="rad/s", gt=0.0, le=1000.0, description="the motors' own speed limit"
    )
    wheel_time_constant_s: float = param(
        0.0, unit="s", ge=0.0, le=10.0, description="first-order wheel response; 0: instant"
    )
    command_delay_s: float = param(
        0.0, unit="s", ge=0.0, le=5.0, description="time from setpoint received to applied"
    )
    max_wheel_accel_radps2: float = param(
        math.inf,
        unit="rad/s²",
        gt=0.0,
        description="the motor controllers' own ramp (ODrive vel_ramp_rate); inf: none",
    )
    wheel_gain: float = param(
        1.0,
        gt=0.0,
        le=10.0,
        description="each wheel turns gain × its setpoint (a wheel radius or encoder scale the "
        "driver does not know)",
    )
    pose_noise_xy_m: float = param(
        0.0, unit="m", ge=0.0, le=10.0, description="std of Gaussian noise on measured x and y"
    )
    pose_noise_theta_rad: float = param(
        0.0, unit="rad", ge=0.0, le=1.0, description="std of Gaussian noise on measured θ"
    )
    seed: int = param(0, ge=0, le=2**32 - 1, description="seed of the noise and disturbances")
    disturbance: DisturbanceParams = param(
        default_factory=DisturbanceParams, description="additive disturbances on v and ω"
    )


class SimulatedRover:
    """The plant with wheels, disturbances, pose noise and command delay.

    Not thread-safe on its own; the bus nodes lock around it. Wheel commands are clamped
    to the motors' limit, wait ``command_delay_s`` and are then applied at the start of the
    first plant step that begins at or after their due time, ramped at most
    ``max_wheel_accel_radps2`` (continuously within a step) and scaled by ``wheel_gain``.
    Over a step the wheels follow their first-order response to the ramp, exactly
    (:func:`rover_driver.control.drivetrain.ramped_lag_step`); the unicycle is advanced
    with their mean speeds plus the disturbance (exact for instant wheels, a very close
    approximation otherwise).
    """

    def __init__(self, params: PlantParams | None = None, start: Pose2D | None = None) -> None:
        self.params = params or PlantParams()
        start = start or Pose2D(0.0, 0.0, 0.0, 0.0)
        self.state = PlantState(start.t, start.x, start.y, start.theta)
        self.wheels = WheelSpeeds(0.0, 0.0)  # the actual wheel speeds
        #: how far each wheel has turned (rad): what its encoder counts (slip and the
        #: body disturbances move the rover, not the wheels)
        self.wheel_angles_rad = (0.0, 0.0)
        self._target = WheelSpeeds(0.0, 0.0)
        self._ramped = WheelSpeeds(0.0, 0.0)  # the target after the motor controllers' ramp
        self._pending: deque[tuple[float, WheelSpeeds]] = deque()
        self._rng = np.random.default_rng(self.params.seed)
        self.last_disturbance = Twist(0.0, 0.0)

    def command(self, wheels: WheelSpeeds) -> None:
        """A wheel setpoint received now (at ``state.t``)."""
        limit = self.params.max_wheel_speed_radps
        clamped = WheelSpeeds(
            min(max(wheels.left, -limit), limit), min(max(wheels.right, -limit), limit)
        )
        self._pending.append((self.state.t + self.params.command_delay_s, clamped))

    def stop(self) -> None:
        """Zero the wheel targets now (a motor controller's watchdog; no delay)."""
        self._pending.clear()
        self._target = self._ramped = WheelSpeeds(0.0, 0.0)

    @property
    def wheels_saturated(self) -> bool:
        limit = self.params.max_wheel_speed_radps
        return abs(self._target.left) >= limit or abs(self._target.right) >= limit

    def advance(self, dt: float) -> PlantState:
        if not dt > 0.0:
            return self.state
        p = self.params
        while self._pending and self._pending[0][0] <= self.state.t + 1e-12:
            self._target = self._pending.popleft()[1]
        rate, tau = p.max_wheel_accel_radps2, p.wheel_time_constant_s
        left_ramped, left_end, left_mean = ramped_lag_step(
            self.wheels.left, self._ramped.left, self._target.left, rate, dt, tau, p.wheel_gain
        )
        right_ramped, right_end, right_mean = ramped_lag_step(
            self.wheels.right, self._ramped.right, self._target.right, rate, dt, tau, p.wheel_gain
        )
        self._ramped = WheelSpeeds(left_ramped, right_ramped)
        v, omega = body_twist(left_mean, right_mean, p.wheel_radius_m, p.track_width_m)
        self.last_disturbance = self._disturbance(self.state.t)
        command = Twist(v + self.last_disturbance.v, omega + self.last_disturbance.omega)
        self.wheels = WheelSpeeds(left_end, right_end)
        left_rad, right_rad = self.wheel_angles_rad
        self.wheel_angles_rad = (left_rad + left_mean * dt, right_rad + right_mean * dt)
        self.state = step(self.state, command, dt)
        return self.state

    def _disturbance(self, t: float) -> Twist:
        d = self.params.disturbance
        v = d.v_constant_mps + d.v_amplitude_mps * math.sin(2.0 * math.pi * d.v_frequency_hz * t)
        omega = d.omega_constant_radps + d.omega_amplitude_radps * math.sin(
            2.0 * math.pi * d.omega_frequency_hz * t
        )
        if d.v_noise_std_mps > 0.0:
            v += float(self._rng.normal(0.0, d.v_noise_std_mps))
        if d.omega_noise_std_radps > 0.0:
            omega += float(self._rng.normal(0.0, d.omega_noise_std_radps))
        return Twist(v, omega)

    def measure(self) -> Pose2D:
        """The pose as the vehicle reports it now: noisy if configured, θ wrapped."""
        p = self.params
        pose = measure(self.state)
        if p.pose_noise_xy_m == 0.0 and p.pose_noise_theta_rad == 0.0:
            return pose
        nx, ny, nt = self._rng.normal(0.0, 1.0, 3)
        return Pose2D(
            t=pose.t,
            x=pose.x + p.pose_noise_xy_m * float(nx),
            y=pose.y + p.pose_noise_xy_m * float(ny),
            theta=wrap_to_pi(pose.theta + p.pose_noise_theta_rad * float(nt)),
        )
