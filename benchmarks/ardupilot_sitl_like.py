"""``rover-driver run`` with ``configs/ardupilot-sitl.toml`` against the calibrated
simulated ArduPilot Rover (``sim-bridge mavlink`` in its own process, real time, UDP on
127.0.0.1), for the figures
the real SITL was measured with:

* tracking RMS for t > 10 s of the circle and the figure-eight, in real time (the
  comparison with the real runs is :mod:`benchmarks.ardupilot_closed_loop`, in virtual
  time with their timing);
* the time from start to TRACKING with the boot simulation on (the recorded 42 s boot);
* the loop rate while the vehicle is gone (it dies 3 s into a run; reconnect attempts
  follow, off the loop).

Slow (about three minutes of real time): not in ``python -m benchmarks``; run
``python -m benchmarks.ardupilot_sitl_like [--quick]`` (``--quick``: 20 s trajectories
and a 10 s boot).
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.tracking import TrackingTrace
from rover_driver.types import DriverState
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.process import mavlink_sim

from benchmarks.common import Row, report

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "ardupilot-sitl.toml"
NAME = "ardupilot_sitl_like"


class _Rows:
    def __init__(self) -> None:
        self.rows: list[ControlRow] = []

    def record(self, row: ControlRow) -> None:
        self.rows.append(row)

    def event(self, now_s: float, text: str, level: str = "info") -> None: ...
    def plan(self, *args: object) -> None: ...
    def vehicle(self, *args: object) -> None: ...
    def health(self, *args: object) -> None: ...
    def close(self) -> None: ...


def _run(
    trajectory: str, duration_s: float, *, boot_time_s: float = 0.0, kill_at_s: float = -1.0
) -> tuple[object, list[ControlRow], float]:
    """One ``run`` against ``sim-bridge mavlink`` in its own process, as the real SITL ran."""
    config_args = [
        f"trajectory.name={trajectory}",
        f"trajectory.duration_s={duration_s:g}",
        "service.resume_timeout_s=8",
        "recording.enabled=false",
    ]
    recorder = _Rows()
    with mavlink_sim(None, boot_time_s=boot_time_s, lifetime_s=duration_s + 120.0) as sim:
        config = load_config(CONFIG, [f'link.mavlink.connect="{sim.connect}"', *config_args])
        started = time.monotonic()
        with build_stack(config, recorder=recorder) as stack:
            if kill_at_s >= 0.0:

                def kill() -> None:
                    while stack.service.state is not DriverState.TRACKING:
                        time.sleep(0.01)
                    time.sleep(kill_at_s)
                    sim.process.kill()

                threading.Thread(target=kill, daemon=True).start()
            result = stack.service.run()
    return result, recorder.rows, started


def run(quick: bool = False) -> list[Row]:
    duration_s = 20.0 if quick else 60.0
    rows: list[Row] = []
    for trajectory, real_m in (("circle", 0.027), ("figure_eight", 0.056)):
        result, control, _ = _run(trajectory, duration_s)
        trace = TrackingTrace.from_rows(control)
        failsafes = result.stats.failsafes  # type: ignore[attr-defined]
        rows.append(Row(NAME, f"{trajectory}: failsafes (VM stalls)", failsafes, "-"))
        late = trace.position_error_m[trace.t > 10.0]
        rms = float(np.sqrt(np.mean(late**2)))
        rows.append(Row(NAME, f"{trajectory}: RMS error t > 10 s, calibrated sim", rms, "m"))
        rows.append(Row(NAME, f"{trajectory}: RMS error t > 10 s, real SITL (issue)", real_m, "m"))
    boot_s = 10.0 if quick else MavlinkVehicleParams().boot_time_s
    result, _, started = _run("circle", 5.0, boot_time_s=boot_s)
    tracking_at = next(t for t, s, _ in result.transitions if s is DriverState.TRACKING)  # type: ignore[attr-defined]
    rows.append(Row(NAME, f"start to TRACKING, boot {boot_s:g} s", tracking_at - started, "s"))
    result, control, _ = _run("circle", 30.0, kill_at_s=3.0)
    gone = [row for row in control if row.state == "FAILSAFE"]
    span_s = gone[-1].t - gone[0].t if len(gone) > 1 else float("nan")
    rows.append(Row(NAME, "vehicle gone: loop rate in FAILSAFE", len(gone) / span_s, "Hz"))
    rows.append(Row(NAME, "vehicle gone: longest period", max(r.loop_dt_s for r in gone[1:]), "s"))
    rows.append(Row(NAME, "vehicle gone: failsafe lasted", span_s, "s"))
    return rows


if __name__ == "__main__":
    report(run(quick="--quick" in sys.argv[1:]), NAME)
