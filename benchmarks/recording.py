"""The recorder's cost with each MCAP writer (``[recording] writer``: the ``mcap``
library, foxglove-sdk's Rust writer), against recording off:

* throughput: periods handed straight to the recorder as fast as possible; messages
  written per second by its thread (each period is 4–5 messages: control, pose, tf,
  reference), and items dropped when the queue was full;
* lock-step: the whole stack (service, CAN link, simulated rover on virtual CAN), 20 s at
  100 Hz: × real time;
* real time: 5 s at 1 kHz on the wall clock: loop rate and overruns;
* crash safety (not in quick mode): ``rover-driver run`` in real time killed with SIGKILL
  3 s in; how much of the run the file lost (kill time − last message's log time) and
  whether the project's reader and the mcap library read what is there.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.stream_reader import StreamReader
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import Line
from rover_driver.recording.params import RecordingParams
from rover_driver.recording.reader import read_log
from rover_driver.recording.recorder import McapRecorder
from rover_driver.types import Pose2D

from benchmarks.common import Row, report

_channels = itertools.count()
SIM_CAN = Path(__file__).resolve().parent.parent / "configs" / "sim-can.toml"


WRITERS = ("mcap", "foxglove-sdk")


def _throughput(directory: Path, writer: str, periods: int = 20_000) -> list[Row]:
    recorder = McapRecorder(
        directory / f"throughput-{writer}.mcap",
        RecordingParams(queue_size=1_000_000, writer=writer),
        clock=time.monotonic,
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
            f"{writer}: throughput, messages written per second",
            recorder.written / total_s,
            "msg/s",
        ),
        Row("recording", f"{writer}: one record() call in the loop", put_s / periods * 1e6, "µs"),
        Row("recording", f"{writer}: throughput run, items dropped", recorder.dropped, "items"),
    ]


def _run(
    directory: Path, *, clock: str, writer: str, duration_s: float, rate_hz: float
) -> dict[str, float]:
    recording = writer != "off"
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            f"service.clock={clock}",
            f"service.rate_hz={rate_hz:g}",
            f'recording.writer="{writer if recording else WRITERS[0]}"',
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


def _killed(directory: Path, writer: str) -> list[Row]:
    """SIGKILL 3 s into a real-time run: what the file lost and who can read the rest."""
    logs = directory / f"killed-{writer}"
    command = [sys.executable, "-m", "rover_driver", "run", "--quiet", "--config", str(SIM_CAN)]
    for key in (
        "simulator.in_process=true",
        "trajectory.duration_s=30",
        f'recording.directory="{logs}"',
        f'recording.writer="{writer}"',
    ):
        command += ["--set", key]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30.0
    while not list(logs.glob("*.mcap")) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(3.0)
    process.send_signal(signal.SIGKILL)
    killed_ns = time.time_ns()
    process.wait(timeout=10)
    path = next(logs.glob("*.mcap"))
    contents = read_log(path)
    last_ns = contents.control_ns[-1] if contents.control_ns else 0
    library = 0  # records the mcap library's stream reader gets before the torn end
    with path.open("rb") as f:
        try:
            for _ in StreamReader(f, skip_magic=False).records:
                library += 1
        except Exception:  # the torn end: what came before is what it reads
            pass
    return [
        Row("recording", f"{writer}: SIGKILL 3 s in, run lost", (killed_ns - last_ns) / 1e9, "s"),
        Row(
            "recording", f"{writer}: SIGKILL, control rows read back", len(contents.control), "rows"
        ),
        Row("recording", f"{writer}: SIGKILL, mcap stream reader records", library, "records"),
    ]


def run(quick: bool = False) -> list[Row]:
    rows: list[Row] = []
    lockstep_s, realtime_s = (1.0, 0.5) if quick else (20.0, 5.0)
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        for writer in WRITERS:
            rows += _throughput(directory, writer, 2_000 if quick else 20_000)
        for writer in ("off", *WRITERS):
            lock = _run(
                directory, clock="lockstep", writer=writer, duration_s=lockstep_s, rate_hz=100
            )
            rows.append(
                Row(
                    "recording",
                    f"lock-step stack, 100 Hz, recording {writer}",
                    lock["speed"],
                    "× real time",
                )
            )
            real = _run(
                directory, clock="realtime", writer=writer, duration_s=realtime_s, rate_hz=1000
            )
            rows.append(
                Row(
                    "recording",
                    f"real-time loop, 1 kHz, recording {writer}: rate",
                    real["rate"],
                    "Hz",
                )
            )
            rows.append(
                Row(
                    "recording",
                    f"real-time loop, 1 kHz, recording {writer}: overruns",
                    real["overruns"],
                    f"of {real['periods']:.0f}",
                )
            )
        if not quick:
            for writer in WRITERS:
                rows += _killed(directory, writer)
    return rows


if __name__ == "__main__":
    report(run(quick="--quick" in sys.argv[1:]), "recording")
