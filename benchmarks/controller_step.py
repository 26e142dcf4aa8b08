"""Cost of one control step: controller (with the differentiator) + command limiter.

Plain Python floats; each step timed on its own with ``perf_counter_ns`` (the timer's own
cost, about 0.05-0.1 µs, is included).
"""

from __future__ import annotations

import statistics
import time

from rover_driver.control.double_loop import ControllerParams, DoubleLoopController
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.limiter import CommandLimiter
from rover_driver.control.trajectories import FigureEight
from rover_driver.types import Pose2D

from benchmarks.common import Row, report

STEPS = 50_000
DT_S = 0.01


def _time_steps(params: ControllerParams, steps: int = STEPS) -> list[float]:
    controller = DoubleLoopController(params)
    limiter = CommandLimiter(VehicleParams())
    trajectory = FigureEight()
    references = [trajectory.sample(k * DT_S) for k in range(steps)]
    poses = [Pose2D(r.t, r.x + 0.01, r.y - 0.02, 0.3) for r in references]
    timings_us = []
    clock = time.perf_counter_ns
    for pose, reference in zip(poses, references, strict=True):
        start = clock()
        out = controller.step(pose, reference, DT_S)
        limiter.limit_values(out.v, out.omega, DT_S)  # as the service calls it
        timings_us.append((clock() - start) / 1000.0)
    return timings_us


def run(quick: bool = False) -> list[Row]:
    rows = []
    for label, params in (
        ("full mode, differentiator", ControllerParams()),
        ("paper mode, differentiator", ControllerParams.paper()),
        ("full mode, analytic θ̇d", ControllerParams(theta_d_dot_source="analytic")),
    ):
        timings = sorted(_time_steps(params, 2_000 if quick else STEPS))
        p99 = timings[int(0.99 * len(timings))]
        rows.append(
            Row("controller_step", f"{label} + limits, median", statistics.median(timings), "µs")
        )
        rows.append(Row("controller_step", f"{label} + limits, p99", p99, "µs"))
    return rows


if __name__ == "__main__":
    report(run(), "controller_step")
