"""The rover as a kinematic unicycle (the paper's eq. 4), integrated exactly.

Pure maths, for one rover (floats) or many (numpy arrays, ``xp=numpy``): the simulated
rover of :mod:`sim_bridge.plant`, the offline simulation and the batch simulator all step
with :func:`advance`. A command (v, ω) held constant over the step (zero-order hold, as a
motor controller holds its last setpoint) has the closed-form solution::

    θ(t+dt) = θ + ω·dt
    x(t+dt) = x + v·dt·cos(θ + ω·dt/2)·sinc(ω·dt/2)
    y(t+dt) = y + v·dt·sin(θ + ω·dt/2)·sinc(ω·dt/2)        sinc(z) = sin(z)/z

which is exact for any dt (no integration error, no drift on long runs) and well behaved
as ω → 0. ``theta`` of the state is continuous (not wrapped); :func:`measure` wraps it to
(−π, π] as a vehicle reports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.xp import SCALAR, Real
from rover_driver.types import Pose2D, Twist

#: below this |z| sinc(z) is its Taylor series 1 − z²/6 (error below 1e-17)
_SINC_SERIES_BELOW = 1e-4


@dataclass(frozen=True, slots=True)
class PlantState:
    """Time (s) and the pose of the midpoint of the drive axle; ``theta`` is unwrapped."""

    t: float
    x: float
    y: float
    theta: float


def sinc(z: Real, xp: Any = SCALAR) -> Real:
    """sin(z)/z, and 1 at z = 0."""
    small = xp.abs(z) < _SINC_SERIES_BELOW
    safe = xp.where(small, 1.0, z)
    result: Real = xp.where(small, 1.0 - z * z / 6.0, xp.sin(safe) / safe)
    return result


def advance(
    x: Real, y: Real, theta: Real, v: Real, omega: Real, dt: float, xp: Any = SCALAR
) -> tuple[Real, Real, Real]:
    """(x, y, θ) after ``dt`` seconds of (v, ω) held constant."""
    half_turn: Any = 0.5 * omega * dt
    distance: Any = v * dt * sinc(half_turn, xp)
    mid_heading: Any = theta + half_turn
    new_x: Real = x + distance * xp.cos(mid_heading)
    new_y: Real = y + distance * xp.sin(mid_heading)
    new_theta: Real = theta + omega * dt
    return new_x, new_y, new_theta


def step(state: PlantState, command: Twist, dt: float) -> PlantState:
    """Advance the plant by ``dt`` seconds with ``command`` held constant."""
    if not dt > 0.0:
        return state
    x, y, theta = advance(state.x, state.y, state.theta, command.v, command.omega, dt)
    return PlantState(state.t + dt, x, y, theta)


def measure(state: PlantState) -> Pose2D:
    """The pose a vehicle reports: measurement time and heading wrapped to (−π, π]."""
    return Pose2D(t=state.t, x=state.x, y=state.y, theta=wrap_to_pi(state.theta))
