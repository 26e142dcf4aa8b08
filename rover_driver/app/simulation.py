"""Offline, lock-step simulation: the controller and limiter against the exact plant.

No clock and no transport: at step k (t = k·dt) the plant's pose is measured, the
reference is sampled at the same t, the controller and the limiter run with ``dt``, and the
command is held for the next ``dt``. This is what ``rover-driver simulate`` runs; the
service adds the clock, a link and the failsafe around the same pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from rover_driver.control import unicycle
from rover_driver.control.cycle import ControlCycle, ControlRow
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.drivetrain import Drivetrain, DrivetrainParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import Trajectory
from rover_driver.errors import LinkError
from rover_driver.links.base import LinkBase
from rover_driver.tracking import TrackingTrace
from rover_driver.types import Pose2D, Twist, WheelSpeeds


@dataclass(frozen=True)
class SimulationSetup:
    trajectory: Trajectory
    duration_s: float
    rate_hz: float
    controller: ControllerParams = field(default_factory=ControllerParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams.unlimited)
    initial_pose: Pose2D = Pose2D(0.0, 0.0, 0.0, 0.0)
    #: the rover's drivetrain (what the controller is not told); the default is ideal
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {self.rate_hz!r}")

    def cycle(self) -> ControlCycle:
        return ControlCycle(self.trajectory, self.controller, self.vehicle, 1.0 / self.rate_hz)


def simulate_rows(setup: SimulationSetup) -> list[ControlRow]:
    """Run the closed loop for ``duration_s``: one row per period (+ the end)."""
    dt = 1.0 / setup.rate_hz
    steps = round(setup.duration_s * setup.rate_hz)
    cycle = setup.cycle()
    start = setup.initial_pose
    state = unicycle.PlantState(0.0, start.x, start.y, start.theta)
    drivetrain = None if setup.drivetrain.ideal else Drivetrain(setup.drivetrain)
    rows = []
    for k in range(steps + 1):
        t = k * dt
        state = unicycle.PlantState(t, state.x, state.y, state.theta)  # no float drift in t
        row = cycle.track(t, unicycle.measure(state), 0.0, t, dt)
        rows.append(row)
        motion = Twist(row.v, row.omega)
        if drivetrain is not None:
            motion = Twist(*drivetrain.step(t, row.v, row.omega, dt))
        state = unicycle.step(state, motion, dt)
    return rows


def simulate(setup: SimulationSetup) -> TrackingTrace:
    """:func:`simulate_rows` as a trace."""
    return TrackingTrace.from_rows(simulate_rows(setup))


class LockStepVehicle(Protocol):
    """A simulated vehicle on a bus that a lock-step loop can drive step by step."""

    def publish_pose(self) -> None: ...
    def wait_for_setpoints(self, count: int, timeout_s: float) -> bool: ...
    def advance(self, dt: float) -> None: ...


def simulate_over_link(
    setup: SimulationSetup,
    link: LinkBase,
    vehicle: LockStepVehicle | None,
    timeout_s: float = 2.0,
) -> TrackingTrace:
    """The closed loop of :func:`simulate`, but through a real link and a simulated vehicle
    on a bus, in lock-step: each period the vehicle publishes its pose, the driver waits for
    it on the link, computes, sends the setpoint, the vehicle waits for that and advances.
    With ``vehicle = None`` the vehicle is elsewhere (another process) and steps by itself
    on every setpoint (``sim-bridge mavlink --lockstep DT``): the loop only waits for each
    new pose.

    The trajectory is sampled at the pose's measurement time since the first pose and the
    limiter steps with the elapsed pose time: what the service does (its cycle). ``link``
    and ``vehicle`` must be open; a missing pose or setpoint raises :class:`LinkError`
    after ``timeout_s``.
    """
    link.wait_until_ready(timeout_s)  # a MAVLink vehicle being set to GUIDED and armed
    dt = 1.0 / setup.rate_hz
    steps = round(setup.duration_s * setup.rate_hz)
    cycle = setup.cycle()
    rows = []
    start_t: float | None = None
    previous_t = -math.inf
    for k in range(steps + 1):
        if vehicle is not None:
            vehicle.publish_pose()
        pose = link.wait_for_pose(previous_t, timeout_s).pose
        step_dt = dt if start_t is None else pose.t - previous_t
        start_t = pose.t if start_t is None else start_t
        previous_t = pose.t
        row = cycle.track(pose.t - start_t, pose, 0.0, pose.t - start_t, step_dt)
        wheels = link.command_type is WheelSpeeds
        link.send(
            WheelSpeeds(row.wheel_left, row.wheel_right) if wheels else Twist(row.v, row.omega)
        )
        if vehicle is not None and not vehicle.wait_for_setpoints(k + 1, timeout_s):
            raise LinkError(f"the simulated vehicle got no setpoint {k + 1} within {timeout_s} s")
        rows.append(row)
        if vehicle is not None:
            vehicle.advance(dt)
    return TrackingTrace.from_rows(rows)
