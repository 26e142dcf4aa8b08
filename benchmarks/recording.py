"""The recorder's cost: write throughput, and the loop with recording on and off.

* throughput: periods handed straight to the recorder as fast as possible; messages
  written per second by its thread (each period is 4–5 messages: control, pose, tf,
  reference), and items dropped when the queue was full;
* lock-step: the whole stack (service, CAN link, simulated rover on virtual CAN), 20 s at
  100 Hz, recording on and off: × real time;
* real time: the same for 5 s at 100 Hz on the wall clock: loop rate and overruns.
"""

from __future__ import annotations

import itertools
import tempfile
import time
from pathlib import Path

from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import Line
from rover_driver.recording.params import RecordingParams
from rover_driver.recording.recorder import McapRecorder
from rover_driver.types import Pose2D

from benchmarks.common import Row, report

_channels = itertools.count()


def _throughput(directory: Path, periods: int = 20_000) -> list[Row]:
    recorder = McapRecorder(
        directory / "throughput.mcap", RecordingParams(queue_size=1_000_000), clock=time.monotonic
    )
    cycle = ControlCycle(Line(), ControllerParams(), VehicleParams(), 0.01)
    rows = [
        cycle.track(k * 0.01, Pose2D(k * 0.01, k * 0.01, 0.0, 0.0), 0.001, k * 0.01, 0.01)
        for k in range(periods)
    ]
    start = time.perf_counter()
    for row in rows:
        recorder.record(row)
    put_s = time.perf_counter() - start
    recorder.close()
    total_s = time.perf_counter() - start
    return [
        Row(
            "recording",
            "throughput: messages written per second",
            recorder.written / total_s,
            "msg/s",
        ),
        Row("recording", "cost of one record() call in the loop", put_s / periods * 1e6, "µs"),
        Row("recording", "throughput run: items dropped", recorder.dropped, "items"),
    ]


def _run(directory: Path, *, clock: str, recording: bool, duration_s: float) -> dict[str, float]:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            f"service.clock={clock}",
            "service.rate_hz=100",
            f"trajectory.duration_s={duration_s}",
            f'link.can.channel="bench-{next(_channels)}"',
            f"recording.enabled={'true' if recording else 'false'}",
            f'recording.directory="{directory}"',
            "service.pose_timeout_s=0.5",
        ],
    )
    with build_stack(config) as stack:
        result = stack.service.run()
    stats = result.stats
    return {
        "speed": stats.speed_vs_wall_clock,
        "rate": stats.loop_rate_hz,
        "overruns": stats.overruns,
        "periods": stats.periods,
    }


def run(quick: bool = False) -> list[Row]:
    rows: list[Row] = []
    lockstep_s, realtime_s = (1.0, 0.5) if quick else (20.0, 5.0)
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        rows += _throughput(directory, 2_000 if quick else 20_000)
        for recording in (False, True):
            label = "on" if recording else "off"
            lock = _run(directory, clock="lockstep", recording=recording, duration_s=lockstep_s)
            rows.append(
                Row(
                    "recording",
                    f"lock-step stack, 100 Hz, recording {label}",
                    lock["speed"],
                    "× real time",
                )
            )
            real = _run(directory, clock="realtime", recording=recording, duration_s=realtime_s)
            rows.append(
                Row(
                    "recording",
                    f"real-time loop, 100 Hz, recording {label}: rate",
                    real["rate"],
                    "Hz",
                )
            )
            rows.append(
                Row(
                    "recording",
                    f"real-time loop, 100 Hz, recording {label}: overruns",
                    real["overruns"],
                    f"of {real['periods']:.0f}",
                )
            )
    return rows


if __name__ == "__main__":
    report(run(), "recording")
