"""Cost of one control step: what ships, and the bare law beside it.

* **shipped**: ``ControlCycle.track`` as the service calls it, with the demo's config
  (``configs/sim-can.toml``: full mode with its pose filter, heading and speed observers,
  the command-history propagation, the mismatch monitor and the row), in closed loop with
  a kinematic rover that does what it is told (the rover's step is not timed). The
  mismatch monitor judges once per ``SAMPLE_S`` (every fifth period at 100 Hz): the mean
  carries it, the median does not.
* **bare law**: ``DoubleLoopController.step`` + the limiter, the controller alone.

Plain Python floats; each step timed on its own with ``perf_counter_ns`` (the timer's own
cost, about 0.05-0.1 µs, is included).
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

from rover_driver.app.config import load_config
from rover_driver.cli.simulate import setup_from_config
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.double_loop import ControllerParams, DoubleLoopController
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.limiter import CommandLimiter
from rover_driver.control.trajectories import FigureEight
from rover_driver.control.unicycle import PlantState, step
from rover_driver.types import Pose2D, Twist

from benchmarks.common import Row, report

STEPS = 50_000
ROOT = Path(__file__).resolve().parents[1]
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


def _time_shipped_cycle(steps: int = STEPS) -> list[float]:
    """``ControlCycle.track`` of the demo's config, each period timed, in closed loop."""
    config = load_config(ROOT / "configs" / "sim-can.toml")
    setup = setup_from_config(config, vehicle_limits=False)
    period_s = 1.0 / config.service.rate_hz
    cycle = ControlCycle(setup.trajectory, config.controller, config.vehicle, period_s)
    start = setup.trajectory.sample(0.0)
    rover = PlantState(0.0, start.x + 0.05, start.y - 0.05, math.atan2(start.vy, start.vx) + 0.1)
    cycle.restart()
    timings_us = []
    clock = time.perf_counter_ns
    for k in range(steps):
        t = k * period_s
        pose = Pose2D(t, rover.x, rover.y, rover.theta)
        begin = clock()
        row = cycle.track(t, pose, 0.0, t, period_s)
        timings_us.append((clock() - begin) / 1000.0)
        rover = step(rover, Twist(row.v, row.omega), period_s)
    return timings_us


def _summary(label: str, timings: list[float]) -> list[Row]:
    ordered = sorted(timings)
    return [
        Row("controller_step", f"{label}, median", statistics.median(ordered), "µs"),
        Row("controller_step", f"{label}, p99", ordered[int(0.99 * len(ordered))], "µs"),
        Row("controller_step", f"{label}, mean", statistics.fmean(ordered), "µs"),
    ]


def run(quick: bool = False) -> list[Row]:
    rows = _summary(
        "shipped: ControlCycle.track, sim-can.toml", _time_shipped_cycle(2_000 if quick else 20_000)
    )
    for label, params in (
        ("full mode, differentiator", ControllerParams()),
        ("paper mode, differentiator", ControllerParams.paper()),
        ("full mode, analytic θ̇d", ControllerParams(theta_d_dot_source="analytic")),
    ):
        rows += _summary(
            f"bare law: {label} + limits", _time_steps(params, 2_000 if quick else STEPS)
        )
    return rows


if __name__ == "__main__":
    report(run(), "controller_step")
