"""Tracking accuracy against loop rate, and the differentiator's discretisation.

The paper's aperiodic case (start [0 0 0], 20 s, the paper's gains), for each heading
mode, discretisation and rate:

* the final position error. It is mostly what is left of the 1 m start offset,
  e^{−0.3·20} m ≈ 2.5 mm; a lagging θ̇d adds to it (or, by chance, subtracts);
* the RMS error of the θ̇d estimate against the exact θ̇d over t ≥ 2 s, the exact value
  being d/dt atan2(u2, u1) evaluated on the run itself (the model with the commanded v),
  which is what the discretisation really changes.
"""

from __future__ import annotations

import numpy as np
from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.control.differentiator import DifferentiatorParams
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.trajectories import PaperAperiodic
from rover_driver.tracking import TrackingTrace, summarize

from benchmarks.common import Row, report

RATES_HZ = (10.0, 50.0, 100.0, 1000.0)


def exact_theta_d_dot(trace: TrackingTrace, params: ControllerParams) -> np.ndarray:
    """(u1·u̇2 − u2·u̇1)/(u1² + u2²) along the run, with u̇ from the model (eq. 4, 5)."""
    trajectory = PaperAperiodic()
    refs = [trajectory.sample(float(t)) for t in trace.t]
    vx, vy = np.array([r.vx for r in refs]), np.array([r.vy for r in refs])
    ax, ay = np.array([r.ax for r in refs]), np.array([r.ay for r in refs])
    u1 = vx - params.k1 * (trace.x - trace.x_ref)
    u2 = vy - params.k2 * (trace.y - trace.y_ref)
    u1_dot = ax - params.k1 * (trace.v * np.cos(trace.theta) - vx)
    u2_dot = ay - params.k2 * (trace.v * np.sin(trace.theta) - vy)
    result: np.ndarray = (u1 * u2_dot - u2 * u1_dot) / (u1**2 + u2**2)
    return result


def run() -> list[Row]:
    rows = []
    for mode in ("paper", "full"):
        for discretisation in ("zoh", "interval_average"):
            for rate in RATES_HZ:
                # the eq. 23 differentiator in both heading laws (full mode's default
                # θ̇d is analytic: no discretisation to compare)
                params = ControllerParams.paper(
                    mode=mode, differentiator=DifferentiatorParams(discretisation=discretisation)
                )
                trace = simulate(SimulationSetup(PaperAperiodic(), 20.0, rate, params))
                late = trace.t >= 2.0
                estimate_error = trace.theta_d_dot - exact_theta_d_dot(trace, params)
                rms = float(np.sqrt(np.mean(estimate_error[late] ** 2)))
                label = f"aperiodic, {mode}, {discretisation}, {rate:g} Hz"
                final_mm = summarize(trace).final_error_m * 1000.0
                rows.append(Row("tracking_vs_rate", f"{label}: final error", final_mm, "mm"))
                rows.append(Row("tracking_vs_rate", f"{label}: θ̇d RMS error", rms, "rad/s"))
    return rows


if __name__ == "__main__":
    report(run(), "tracking_vs_rate")
