"""The service in real time: latency from pose to setpoint, loop rate, overruns and CPU;
the offline replay rate; and the peak memory of a 10-minute lock-step run.

* latency: for each period that used a new pose, the time from the link receiving the pose
  to the setpoint computed from it being sent (the pose waits in the slot for the next
  tick: up to one period), and the service's own part of it (period start → sent);
* loop: 5 s runs with the simulated rover in-process on virtual CAN (its threads run in
  the same process and count in the CPU figure) at 50 Hz and 1 kHz, recording on and off;
  over MAVLink the rover is another process, so the CPU is the driver's alone;
* highest rate: of 50, 100, 200, 500 and 1000 Hz, the highest that a 4 s run holds with
  fewer than 0.1 % overruns, recording on and off;
* replay: ``replay_rows`` over a recorded 60 s, 100 Hz run, × real time;
* memory: peak RSS of a process running 10 simulated minutes in lock-step with recording.
"""

from __future__ import annotations

import itertools
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rover_driver.app.config import load_config
from rover_driver.app.replay import replay_rows
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.recording.reader import read_log
from rover_driver.service import NullRecorder
from sim_bridge.process import mavlink_sim

from benchmarks.common import Row, report

_channels = itertools.count()
ROOT = Path(__file__).resolve().parents[1]


class _Latency(NullRecorder):
    def __init__(self) -> None:
        self.rows: list[tuple[float, float]] = []  # (period start, pose received)
        self._last_pose_t = float("nan")

    def record(self, row: ControlRow) -> None:
        pose_t, age = row.pose_t, row.pose_age_s
        if pose_t is not None and age is not None and pose_t != self._last_pose_t:
            self._last_pose_t = pose_t
            self.rows.append((row.t, row.t - age))


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(int(q * len(ordered)), len(ordered) - 1)]


def _latency_rows(name: str, overrides: list[str], config_path: Path | None) -> list[Row]:
    config = load_config(config_path, overrides)
    probe = _Latency()
    sends: list[float] = []
    with build_stack(config, recorder=probe) as stack:
        link = stack.service.link
        send = link.send

        def timed_send(command: Any) -> None:
            send(command)
            sends.append(time.monotonic())

        link.send = timed_send  # type: ignore[method-assign]
        stack.service.run()
    # the sends line up with the recorded periods one to one
    starts = {round(start, 9): received for start, received in probe.rows}
    total, own = [], []
    for sent, period_start in zip(sends, _period_starts(probe, sends), strict=False):
        received = starts.get(round(period_start, 9))
        if received is not None:
            total.append((sent - received) * 1e3)
            own.append((sent - period_start) * 1e3)
    rows = []
    for label, values in (
        ("pose received → setpoint sent", total),
        ("period start → setpoint sent", own),
    ):
        for q, tag in ((0.5, "median"), (0.99, "p99"), (0.999, "p99.9")):
            rows.append(
                Row("service_loop", f"{name}: {label}, {tag}", _percentile(values, q), "ms")
            )
    return rows


def _period_starts(probe: _Latency, sends: list[float]) -> list[float]:
    # every period sends once; the latency probe saw only those with a new pose, so match
    # each send to the latest period start not after it
    starts = sorted(start for start, _ in probe.rows)
    matched, i = [], 0
    for sent in sends:
        while i + 1 < len(starts) and starts[i + 1] <= sent:
            i += 1
        matched.append(starts[i] if starts and starts[i] <= sent else float("nan"))
    return matched


def _loop_rows(rate_hz: float, recording: bool, directory: Path) -> list[Row]:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            f"service.rate_hz={rate_hz}",
            "trajectory.duration_s=5",
            f'link.can.channel="loop-{next(_channels)}"',
            "service.pose_timeout_s=0.5",
            f"recording.enabled={'true' if recording else 'false'}",
            f'recording.directory="{directory}"',
        ],
    )
    cpu_start = time.process_time()
    with build_stack(config) as stack:
        result = stack.service.run()
    cpu_s = time.process_time() - cpu_start
    stats = result.stats
    label = f"virtual CAN, {rate_hz:g} Hz, recording {'on' if recording else 'off'}"
    return [
        Row("service_loop", f"{label}: loop rate", stats.loop_rate_hz, "Hz"),
        Row(
            "service_loop",
            f"{label}: overruns",
            100.0 * stats.overruns / max(stats.periods, 1),
            "%",
        ),
        Row(
            "service_loop",
            f"{label}: CPU (driver + in-process rover)",
            100.0 * cpu_s / stats.wall_s,
            "% of a core",
        ),
        Row("service_loop", f"{label}: CPU per period", cpu_s / stats.periods * 1e6, "µs"),
    ]


def _highest_rate_rows(directory: Path) -> list[Row]:
    """The highest of 50, 100, 200, 500 and 1000 Hz held for 4 s with < 0.1 % overruns."""
    rows = []
    for recording in (False, True):
        best = 0.0
        for rate in (50.0, 100.0, 200.0, 500.0, 1000.0):
            config = load_config(
                None,
                [
                    "simulator.in_process=true",
                    f"service.rate_hz={rate}",
                    "trajectory.duration_s=4",
                    f'link.can.channel="rate-{next(_channels)}"',
                    "service.pose_timeout_s=0.5",
                    f'recording.directory="{directory}"',
                    f"recording.enabled={'true' if recording else 'false'}",
                ],
            )
            with build_stack(config) as stack:
                stats = stack.service.run().stats
            if stats.overruns < 0.001 * stats.periods:
                best = rate
        label = f"highest loop rate with < 0.1 % overruns, recording {'on' if recording else 'off'}"
        rows.append(Row("service_loop", f"{label} (0: none of 50–1000 Hz)", best, "Hz"))
    return rows


def _replay_rows(directory: Path) -> list[Row]:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=100",
            "trajectory.duration_s=60",
            f'link.can.channel="replay-{next(_channels)}"',
            f'recording.directory="{directory}"',
            "recording.raw_wire=false",
        ],
    )
    with build_stack(config) as stack:
        stack.service.run()
    contents = read_log(stack.log_path)
    start = time.perf_counter()
    replay_rows(contents.control, config.controller, config.vehicle, 100.0)
    replay_s = time.perf_counter() - start
    start = time.perf_counter()
    read_log(stack.log_path)
    read_s = time.perf_counter() - start
    return [
        Row(
            "service_loop",
            "replay of a 60 s 100 Hz log: re-running the controller",
            60.0 / replay_s,
            "× real time",
        ),
        Row(
            "service_loop",
            "replay of a 60 s 100 Hz log: reading the MCAP",
            60.0 / read_s,
            "× real time",
        ),
    ]


TEN_MINUTES = """
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
config = load_config(None, ["simulator.in_process=true", "service.clock=lockstep",
    "service.rate_hz=100", "trajectory.name=figure_eight", "trajectory.duration_s=600",
    'link.can.channel="rss"', 'recording.directory="{directory}"'])
with build_stack(config) as stack:
    stack.service.run()
"""


def _memory_rows(directory: Path) -> list[Row]:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", TEN_MINUTES.replace("{directory}", str(directory))],
        check=True,
        timeout=600,
    )
    wall_s = time.perf_counter() - start
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return [
        Row(
            "service_loop",
            "10-minute lock-step run with recording: peak RSS",
            peak_kib / 1024.0,
            "MiB",
        ),
        Row("service_loop", "10-minute lock-step run with recording: wall time", wall_s, "s"),
    ]


def run(quick: bool = False) -> list[Row]:
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        # (quick: a second of the timer-triggered loop only, as the test suite runs it)
        duration = "trajectory.duration_s=1" if quick else "trajectory.duration_s=3"
        for trigger in ("timer",) if quick else ("timer", "pose"):
            can = [
                "simulator.in_process=true",
                "service.rate_hz=100",
                duration,
                f'link.can.channel="latency-{next(_channels)}"',
                "service.pose_timeout_s=0.5",
                f"service.trigger={trigger}",
            ]
            rows += _latency_rows(f"virtual CAN, 100 Hz, {trigger}-triggered", can, None)
            with mavlink_sim(None) as sim:
                mav = [
                    f'link.mavlink.connect="{sim.connect}"',
                    duration,
                    "service.pose_timeout_s=0.5",
                    f"service.trigger={trigger}",
                ]
                sim_mavlink = ROOT / "configs" / "sim-mavlink.toml"
                rows += _latency_rows(f"MAVLink UDP, 50 Hz, {trigger}-triggered", mav, sim_mavlink)
        if quick:
            return rows
        for rate in (50.0, 1000.0):
            for recording in (False, True):
                rows += _loop_rows(rate, recording, directory)
        rows += _highest_rate_rows(directory)
        rows += _replay_rows(directory)
        rows += _memory_rows(directory)
    return rows


if __name__ == "__main__":
    report(run(), "service_loop")
