"""Offline replay: the recorded poses and references through the controller again.

Each recorded period is re-run exactly as the service ran it: the controller is reset when
tracking starts or resumes, steps with the elapsed pose time, and the limiter with the
elapsed loop time; periods that were not tracking command zero. With the recorded config
the recomputed commands equal the recorded ones (to rounding, well under 1e-9), so a
changed config shows exactly what a controller change would have commanded on that run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rover_driver.control.double_loop import ControllerParams, DoubleLoopController
from rover_driver.control.kinematics import CommandLimiter, VehicleParams
from rover_driver.tracking import TrackingStats, TrackingSummary
from rover_driver.types import Pose2D, Reference, Twist

_ZERO = Twist(0.0, 0.0)


@dataclass(frozen=True)
class ReplayResult:
    periods: int
    tracked: int
    max_abs_dv_mps: float
    max_abs_domega_radps: float
    differing_periods: int  # commands that differ by more than ``tolerance``
    tolerance: float
    summary: TrackingSummary | None  # of the recomputed run (the recorded poses, new commands)

    @property
    def identical(self) -> bool:
        return self.differing_periods == 0


def replay_rows(
    rows: list[dict[str, Any]],
    controller_params: ControllerParams,
    vehicle: VehicleParams,
    rate_hz: float,
    tolerance: float = 1e-9,
) -> ReplayResult:
    period_s = 1.0 / rate_hz
    controller = DoubleLoopController(controller_params)
    limiter = CommandLimiter(vehicle)
    stats = TrackingStats()
    previous_now: float | None = None
    previous_state = ""
    last_pose_t: float | None = None
    max_dv = max_domega = 0.0
    differing = tracked = 0
    for row in rows:
        now = float(row["t"])
        state = str(row["state"])
        desired = _ZERO
        if state == "TRACKING" and row.get("x_ref") is not None:
            if previous_state != "TRACKING":
                controller.reset()
                last_pose_t = None
            pose = Pose2D(*(float(row[k]) for k in ("pose_t", "x", "y", "theta")))
            reference = Reference(
                *(
                    float(row[k])
                    for k in (
                        "trajectory_t",
                        "x_ref",
                        "y_ref",
                        "vx_ref",
                        "vy_ref",
                        "ax_ref",
                        "ay_ref",
                    )
                )
            )
            dt = period_s if last_pose_t is None else pose.t - last_pose_t
            last_pose_t = pose.t
            output = controller.step(pose, reference, dt)
            if output.valid:
                desired = output.twist
                tracked += 1
        command = limiter.limit(desired, period_s if previous_now is None else now - previous_now)
        if state == "TRACKING" and desired is not _ZERO:
            error = math.hypot(pose.x - reference.x, pose.y - reference.y)
            heading_error = math.remainder(pose.theta - output.theta_d, 2.0 * math.pi)
            stats.add(
                reference.t,
                error,
                heading_error,
                output.theta_d,
                command.twist.v,
                command.twist.omega,
            )
        dv = abs(command.twist.v - float(row["v"]))
        domega = abs(command.twist.omega - float(row["omega"]))
        max_dv, max_domega = max(max_dv, dv), max(max_domega, domega)
        if dv > tolerance or domega > tolerance:
            differing += 1
        previous_now, previous_state = now, state
    return ReplayResult(
        periods=len(rows),
        tracked=tracked,
        max_abs_dv_mps=max_dv,
        max_abs_domega_radps=max_domega,
        differing_periods=differing,
        tolerance=tolerance,
        summary=stats.summary() if stats.samples else None,
    )
