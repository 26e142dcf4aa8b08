"""Offline, lock-step simulation: the controller and limiter against the exact plant.

No clock and no transport: at step k (t = k·dt) the plant's pose is measured, the
reference is sampled at the same t, the controller and the limiter run with ``dt``, and the
command is held for the next ``dt``. This is what ``rover-driver simulate`` runs; the
service adds the clock, a link and the failsafe around the same pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rover_driver.control.double_loop import ControllerParams, DoubleLoopController
from rover_driver.control.kinematics import CommandLimiter, VehicleParams
from rover_driver.control.trajectories import Trajectory
from rover_driver.tracking import TrackingTrace
from rover_driver.types import Pose2D
from sim_bridge import plant


@dataclass(frozen=True)
class SimulationSetup:
    trajectory: Trajectory
    duration_s: float
    rate_hz: float
    controller: ControllerParams = field(default_factory=ControllerParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams.unlimited)
    initial_pose: Pose2D = Pose2D(0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {self.rate_hz!r}")


def simulate(setup: SimulationSetup) -> TrackingTrace:
    """Run the closed loop for ``duration_s`` and return one sample per period (+ the end)."""
    dt = 1.0 / setup.rate_hz
    steps = round(setup.duration_s * setup.rate_hz)
    controller = DoubleLoopController(setup.controller)
    limiter = CommandLimiter(setup.vehicle)
    start = setup.initial_pose
    state = plant.PlantState(0.0, start.x, start.y, start.theta)
    columns: dict[str, list[float]] = {name: [] for name in TrackingTrace.__dataclass_fields__}
    for k in range(steps + 1):
        t = k * dt
        state = plant.PlantState(t, state.x, state.y, state.theta)  # no float drift in t
        pose = plant.measure(state)
        reference = setup.trajectory.sample(t)
        output = controller.step(pose, reference, dt)
        command = limiter.limit(output.twist, dt).twist
        for name, value in (
            ("t", t),
            ("x", pose.x),
            ("y", pose.y),
            ("theta", state.theta),
            ("x_ref", reference.x),
            ("y_ref", reference.y),
            ("theta_d", output.theta_d),
            ("theta_d_dot", output.theta_d_dot),
            ("theta_e", output.theta_e),
            ("v", command.v),
            ("omega", command.omega),
        ):
            columns[name].append(value)
        state = plant.step(state, command, dt)
    return TrackingTrace(**{name: np.asarray(values) for name, values in columns.items()})
