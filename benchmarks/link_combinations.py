"""Tracking over every link combination: one link, or the pose and the wheels on two.

The paper's aperiodic case (20 s at 100 Hz) on the shipped simulated configs, whose
vehicle and plant are the same (r = 0.10 m, b = 0.50 m, 2 m/s, 3 rad/s, ideal wheels): the
project's CAN protocol alone, ODrive axes alone (their odometry as the pose), the project's
CAN pose frames beside ODrive wheels and the ODrive axes' odometry beside the project's CAN
wheels, each on one bus — in lock-step and in real time — and the
pose over MAVLink (an ArduPilot-like estimator's 40 Hz LOCAL_POSITION_NED + ATTITUDE, or
ODOMETRY, over UDP on 127.0.0.1) beside ODrive wheels or the project's CAN wheel frames, in
real time (the MAVLink link receives on its own thread). ``--quick``: the lock-step cases.
"""

from __future__ import annotations

import itertools
from pathlib import Path

from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.service import NullRecorder
from sim_bridge.process import free_udp_port

from benchmarks.common import Row, report

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
_channels = itertools.count()
#: (what, config file, clock)
CASES = (
    ("CAN alone", "sim-can.toml", "lockstep"),
    ("ODrive alone (odometry)", "sim-odrive.toml", "lockstep"),
    ("CAN pose + ODrive wheels", "sim-can-pose-odrive.toml", "lockstep"),
    ("ODrive pose (odometry) + CAN wheels", "sim-odrive-pose-can.toml", "lockstep"),
    ("CAN alone", "sim-can.toml", "realtime"),
    ("ODrive alone (odometry)", "sim-odrive.toml", "realtime"),
    ("CAN pose + ODrive wheels", "sim-can-pose-odrive.toml", "realtime"),
    ("ODrive pose (odometry) + CAN wheels", "sim-odrive-pose-can.toml", "realtime"),
    ("MAVLink pose + ODrive wheels", "sim-mavlink-pose-odrive.toml", "realtime"),
    ("MAVLink pose + CAN wheels", "sim-mavlink-pose-can.toml", "realtime"),
)


def _overrides(name: str, clock: str) -> list[str]:
    config = load_config(CONFIGS / name)
    channel = f'"combinations-{next(_channels)}"'
    sets = [f'service.clock="{clock}"', "service.pose_timeout_s=0.5"]
    sets += [f"link.{kind}.channel={channel}" for kind in ("can", "odrive")]
    if config.link.pose_link == "mavlink":
        sets.append(f'link.mavlink.connect="udpin:127.0.0.1:{free_udp_port()}"')
    return sets


def _case(what: str, name: str, clock: str) -> list[Row]:
    config = load_config(CONFIGS / name, _overrides(name, clock))
    with build_stack(config, recorder=NullRecorder()) as stack:
        result = stack.service.run()
    summary = result.tracking.summary()
    label = f"aperiodic, 100 Hz, {clock}, {what}"
    return [
        Row("link_combinations", f"{label}: RMS error", summary.rms_error_m, "m"),
        Row("link_combinations", f"{label}: final error", summary.final_error_m, "m"),
        Row("link_combinations", f"{label}: failsafes", result.stats.failsafes, "count"),
    ]


def run(quick: bool = False) -> list[Row]:
    rows = []
    for what, name, clock in CASES:
        if quick and clock != "lockstep":
            continue
        rows += _case(what, name, clock)
    return rows


if __name__ == "__main__":
    import sys

    report(run("--quick" in sys.argv), "link_combinations")
