"""``rover-driver run`` against the simulated ArduPilot-like rover in another process, in
real time over UDP on 127.0.0.1. Each run is a few seconds; every process is bounded."""

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.cli import main
from rover_driver.recording.reader import read_log
from rover_driver.service import ExitReason
from rover_driver.types import DriverState
from sim_bridge.process import mavlink_sim

ROOT = Path(__file__).resolve().parents[2]
SIM_MAVLINK = ROOT / "configs" / "sim-mavlink.toml"


def _overrides(connect: str, *extra: str) -> list[str]:
    return [
        f'link.mavlink.connect="{connect}"',
        "trajectory.duration_s=3",
        "service.pose_timeout_s=0.5",  # a shared 2-core VM stalls threads for 0.1-0.2 s
        *extra,
    ]


def test_run_tracks_the_simulated_rover_over_mavlink_in_real_time(tmp_path: Path, capsys) -> None:
    with mavlink_sim(tmp_path / "sim.log") as sim:
        argv = ["run", "--config", str(SIM_MAVLINK), "--json", "--quiet"]
        for override in _overrides(sim.connect):
            argv += ["--set", override]
        assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exit_reason"] == "finished"
    assert result["samples"] > 100  # about 150 tracked periods at 50 Hz
    # the figure-eight from where the rover stands: the calibrated vehicle's speed loop
    # (≤ 1 m/s², 40 ms + 0.14 s lag) leaves it ~0.4 m behind while it starts, more when the
    # shared VM stalls the loop (0.57 m seen in CI); a rover that stood still would end
    # 1.82 m from the reference (the figure-eight's distance from its start at t = 3 s)
    assert result["max_error_m"] < 0.9
    assert result["final_error_m"] < 0.9
    assert 30.0 < result["loop_rate_hz"] <= 51.0  # 50 Hz less the VM's stalls


def test_losing_the_vehicle_heartbeat_is_a_failsafe(tmp_path: Path) -> None:
    with mavlink_sim(tmp_path / "sim.log") as sim:
        # heartbeat checked at 1.5 s, poses allowed to be 5 s old: only the heartbeat can trip
        extra = (
            "link.mavlink.heartbeat_timeout_s=1.5",
            "service.pose_timeout_s=5.0",
            "service.pose_wait_timeout_s=1.0",
            "service.resume_timeout_s=2.0",  # (not the default 30 s of reconnecting)
            "link.mavlink.connect_timeout_s=1.0",  # a reconnect attempt ends with the run
            "trajectory.duration_s=4",
        )
        config = load_config(SIM_MAVLINK, _overrides(sim.connect, *extra))
        with build_stack(config) as stack:
            threading.Timer(1.0, sim.process.kill).start()
            result = stack.service.run()
    failsafes = [reason for _, state, reason in result.transitions if state is DriverState.FAILSAFE]
    assert failsafes and failsafes[0].startswith("link unhealthy: vehicle heartbeat lost")
    assert result.reason is ExitReason.FAILSAFE_STOP


def test_sigterm_stops_the_rover_and_exits_zero(tmp_path: Path) -> None:
    with mavlink_sim(tmp_path / "sim.log") as sim:
        command = [sys.executable, "-m", "rover_driver", "run", "--config", str(SIM_MAVLINK)]
        for override in _overrides(sim.connect, "trajectory.duration_s=60"):
            command += ["--set", override]
        run_log = tmp_path / "run.log"
        with run_log.open("w") as log:
            driver = subprocess.Popen(
                command,
                stdout=log,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
            try:
                deadline = time.monotonic() + 20
                while "TRACKING" not in run_log.read_text() and time.monotonic() < deadline:
                    time.sleep(0.1)
                time.sleep(1.0)  # drive for a second
                driver.send_signal(signal.SIGTERM)
                code = driver.wait(timeout=15)
            finally:
                if driver.poll() is None:
                    driver.kill()
                    driver.wait(timeout=10)
        sim.process.send_signal(signal.SIGINT)
        sim.process.wait(timeout=10)
    assert code == 0, run_log.read_text()
    assert "SIGTERM: stopping" in run_log.read_text()
    sim_summary = (tmp_path / "sim.log").read_text()
    assert "last setpoint v = 0.000 m/s, ω = 0.000 rad/s" in sim_summary, sim_summary


def test_the_run_plans_with_the_vehicles_own_limits_and_a_replay_with_the_same(
    tmp_path: Path, capsys
) -> None:
    """Issue 28: the shipped config asked 3 rad/s² of a vehicle whose ATC_STR_ACC_MAX is
    120 °/s². The link reads the vehicle's ATC_* parameters; the run plans with the tighter
    limits, says so, keeps every command within them, and its log replays bit for bit."""
    turn_accel_radps2 = math.radians(60.0)  # the vehicle's ATC_STR_ACC_MAX = 60 °/s²
    sim_args = ("--set", f"simulator.mavlink.turn_accel_max_radps2={turn_accel_radps2!r}")
    with mavlink_sim(tmp_path / "sim.log", *sim_args) as sim:
        argv = ["run", "--config", str(SIM_MAVLINK), "--quiet"]
        for override in _overrides(sim.connect, f'recording.directory="{tmp_path}"'):
            argv += ["--set", override]
        assert main(argv) == 0
    (log,) = tmp_path.glob("*.mcap")
    contents = read_log(log)
    said = [text for _, _, text in contents.logs if "limited to" in text]
    assert said == [
        "yaw acceleration limited to 1.05 rad/s² by ATC_STR_ACC_MAX = 60 deg/s² "
        "([vehicle] max_yaw_accel_radps2 = 2)"
    ]
    assert contents.config()["vehicle"]["max_yaw_accel_radps2"] == pytest.approx(turn_accel_radps2)
    rows = contents.control
    steps = [abs(b.omega - a.omega) / b.loop_dt_s for a, b in itertools.pairwise(rows)]
    assert max(steps) <= turn_accel_radps2 * (1 + 1e-9)
    assert max(steps) > 0.9 * turn_accel_radps2  # the figure-eight's start does use it
    capsys.readouterr()
    assert main(["replay", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["identical"] is True
