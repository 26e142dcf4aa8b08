"""The rover as a kinematic unicycle (the paper's eq. 4), integrated exactly.

Pure: ``step(state, command, dt) -> state``; no clock, no I/O. A command (v, ω) is held
constant over the step (zero-order hold, as a real motor controller holds its last
setpoint), and for constant (v, ω) eq. 4 has the closed-form solution::

    θ(t+dt) = θ + ω·dt
    x(t+dt) = x + v·dt·cos(θ + ω·dt/2)·sinc(ω·dt/2)
    y(t+dt) = y + v·dt·sin(θ + ω·dt/2)·sinc(ω·dt/2)        sinc(z) = sin(z)/z

which is exact for any dt (no integration error, no drift on long runs) and well behaved
as ω → 0. ``theta`` in the state is continuous (not wrapped); :func:`measure` wraps it
to (−π, π] as a vehicle would report it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_driver.control.angles import wrap_to_pi
from rover_driver.types import Pose2D, Twist


@dataclass(frozen=True, slots=True)
class PlantState:
    """Time (s) and the pose of the midpoint of the drive axle; ``theta`` is unwrapped."""

    t: float
    x: float
    y: float
    theta: float


def _sinc(z: float) -> float:
    if abs(z) < 1e-4:
        return 1.0 - z * z / 6.0  # Taylor series; error below 1e-17 here
    return math.sin(z) / z


def step(state: PlantState, command: Twist, dt: float) -> PlantState:
    """Advance the plant by ``dt`` seconds with ``command`` held constant."""
    if not dt > 0.0:
        return state
    half_turn = 0.5 * command.omega * dt
    distance = command.v * dt * _sinc(half_turn)
    mid_heading = state.theta + half_turn
    return PlantState(
        t=state.t + dt,
        x=state.x + distance * math.cos(mid_heading),
        y=state.y + distance * math.sin(mid_heading),
        theta=state.theta + command.omega * dt,
    )


def measure(state: PlantState) -> Pose2D:
    """The pose a vehicle reports: measurement time and heading wrapped to (−π, π]."""
    return Pose2D(t=state.t, x=state.x, y=state.y, theta=wrap_to_pi(state.theta))
