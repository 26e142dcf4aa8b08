"""The vectorised batch simulator: rover-steps per second for N = 1 … 100,000 rovers.

The paper's aperiodic case at 100 Hz in full mode with a small rover's limits, numpy
float64 on one core; a rover-step is one controller + limiter + plant step of one rover.
"""

from __future__ import annotations

import time

from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.control.batch import BatchGains, simulate_batch
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import PaperAperiodic

from benchmarks.common import Row, report


def run(quick: bool = False) -> list[Row]:
    rows = []
    params, vehicle = ControllerParams(), VehicleParams()
    for n, duration_s in ((1, 2.0), (100, 2.0), (10_000, 1.0), (100_000, 0.2)):
        if quick and n > 100:
            continue
        start = time.perf_counter()
        simulate_batch(PaperAperiodic(), duration_s, 100.0, BatchGains.uniform(params, n), vehicle)
        elapsed = time.perf_counter() - start
        steps = round(duration_s * 100.0) + 1
        rows.append(Row("batch", f"vectorised, N = {n}", n * steps / elapsed, "rover-steps/s"))
    start = time.perf_counter()
    simulate(SimulationSetup(PaperAperiodic(), 2.0, 100.0, params, vehicle))
    rows.append(
        Row(
            "batch",
            "scalar Python loop, one rover",
            201 / (time.perf_counter() - start),
            "rover-steps/s",
        )
    )
    return rows


if __name__ == "__main__":
    report(run(), "batch")
