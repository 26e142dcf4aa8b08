"""Every way ``rover-driver run`` can exit sends the vehicle a stop first.

The service runs as its own process (``python -m rover_driver run``), driving the simulated
ArduPilot Rover, which listens in this process on UDP 127.0.0.1 and keeps every setpoint it
is sent. Each test ends the run another way — SIGHUP (a dropped SSH session), SIGTERM,
SIGINT, a closed stdout/stderr pipe, an unexpected exception inside the loop — and checks
that the last setpoint the vehicle saw is zero.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from rover_driver.recording.reader import read_log
from rover_driver.types import Pose2D
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.process import free_udp_port
from sim_bridge.runner import RealTimeRunner

TIMEOUT_S = 20.0


@dataclass
class Vehicle:
    sim: MavlinkSimVehicle
    port: int
    setpoints: list[tuple[float, float]]  # (vx, yaw rate) of every setpoint received

    def wait_until_driving(self) -> None:
        _wait_until(lambda: any(vx > 0.1 for vx, _ in self.setpoints), "started driving")


def _wait_until(condition: Callable[[], bool], what: str, poll_s: float = 0.02) -> None:
    """Poll ``condition`` until it holds, at most ``TIMEOUT_S``."""
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, f"never {what}"
        time.sleep(poll_s)


@pytest.fixture
def vehicle() -> Iterator[Vehicle]:
    port = free_udp_port()
    sim = MavlinkSimVehicle(
        SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
        f"udpout:127.0.0.1:{port}",
        MavlinkVehicleParams(boot_time_s=0.0),
    )
    setpoints: list[tuple[float, float]] = []
    handle = sim._on_setpoint

    def keep(msg: Any) -> None:
        setpoints.append((float(msg.vx), float(msg.yaw_rate)))
        handle(msg)

    sim._on_setpoint = keep  # type: ignore[method-assign]
    sim.open()
    with RealTimeRunner(sim, step_s=0.002):
        yield Vehicle(sim, port, setpoints)
    sim.close()


def _config(tmp_path: Path, port: int, duration_s: float) -> Path:
    path = tmp_path / "run.toml"
    path.write_text(
        textwrap.dedent(
            f"""
            [service]
            rate_hz = 50
            [trajectory]
            name = "line"
            duration_s = {duration_s}
            [recording]
            directory = "{tmp_path / "logs"}"
            [link]
            kind = "mavlink"
            [link.mavlink]
            connect = "udpin:127.0.0.1:{port}"
            set_guided = true
            arm = true
            """
        )
    )
    return path


def _driver(*args: str, **popen: Any) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, *args], text=True, env=env, **{"stderr": subprocess.PIPE, **popen}
    )


def _last_setpoint_is_zero(vehicle: Vehicle) -> None:
    time.sleep(0.2)  # anything still in flight arrives
    assert vehicle.setpoints[-1] == (0.0, 0.0), vehicle.setpoints[-5:]


@pytest.mark.parametrize("signum", [signal.SIGHUP, signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_brakes_sends_zero_and_exits_0(tmp_path, vehicle, signum) -> None:
    config = _config(tmp_path, vehicle.port, duration_s=30)
    driver = _driver("-m", "rover_driver", "run", "--config", str(config), "--quiet")
    try:
        vehicle.wait_until_driving()
        driver.send_signal(signum)
        _, err = driver.communicate(timeout=TIMEOUT_S)
    finally:
        driver.kill()
    assert driver.returncode == 0, err
    assert f"{signal.Signals(signum).name}: stopping" in err
    _last_setpoint_is_zero(vehicle)
    # the log's last health record is written as the run ends, not up to a second before
    log = read_log(next((tmp_path / "logs").glob("*.mcap")))
    assert log.control[-1].state == "FINISHED"
    assert log.last_health_ns is not None and log.last_health_ns >= log.control_ns[-1]
    assert log.last_health["frames_sent"] > 0


def test_a_closed_output_pipe_does_not_stop_the_run_and_it_ends_with_zero(
    tmp_path, vehicle
) -> None:
    """``rover-driver run ... 2>&1 | head -1``: stdout and stderr go to a pipe closed early."""
    config = _config(tmp_path, vehicle.port, duration_s=3)
    driver = _driver(
        "-m",
        "rover_driver",
        "run",
        "--config",
        str(config),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        assert driver.stdout is not None
        driver.stdout.readline()  # head -1
        driver.stdout.close()
        driver.wait(timeout=TIMEOUT_S)
    finally:
        driver.kill()
    assert driver.returncode == 0
    driving = [vx for vx, _ in vehicle.setpoints if vx > 0.1]
    assert len(driving) > 100  # the whole 3 s at 50 Hz went on after the pipe closed
    _last_setpoint_is_zero(vehicle)


def test_an_exception_inside_the_loop_sends_zero_and_exits_1(tmp_path, vehicle) -> None:
    config = _config(tmp_path, vehicle.port, duration_s=30)
    inject = textwrap.dedent(
        f"""
        import sys, time
        from rover_driver.cli import main
        from rover_driver.service import Service

        step, started = Service._step, []

        def failing_step(self, now, loop_dt_s):
            row = step(self, now, loop_dt_s)
            if row.tracked:
                started.append(now)
                if now - started[0] > 1.0:
                    raise ZeroDivisionError("injected")
            return row

        Service._step = failing_step
        sys.exit(main(["run", "--config", {str(config)!r}, "--quiet"]))
        """
    )
    driver = _driver("-c", inject)
    try:
        _, err = driver.communicate(timeout=TIMEOUT_S)
    finally:
        driver.kill()
    assert driver.returncode == 1, err
    assert "sending zero setpoints" in err and "ZeroDivisionError: injected" in err
    assert "Traceback" not in err
    _last_setpoint_is_zero(vehicle)
    log = read_log(next((tmp_path / "logs").glob("*.mcap")))
    events = [(level, text) for _, level, text in log.logs]
    assert log.closed_cleanly and ("error", "emergency stop: ZeroDivisionError: injected") in events


def test_ctrl_c_stops_the_demo_as_it_stops_run(tmp_path) -> None:
    """Before: ``demo`` had no handler: Ctrl-C was a KeyboardInterrupt wherever it landed
    (exit 130, "interrupted", no summary; once in 18 tries inside the recorder's queue,
    where it left the lock held and the emergency stop hung on it)."""
    driver = _driver(
        "-m",
        "rover_driver",
        "demo",
        "--realtime",
        "--output-dir",
        str(tmp_path),
        "--json",
        stdout=subprocess.PIPE,
    )
    try:
        # the run has started and records
        _wait_until(lambda: bool(list(tmp_path.glob("*.mcap"))), "started the demo", 0.05)
        time.sleep(1.0)  # driving
        driver.send_signal(signal.SIGINT)
        out, err = driver.communicate(timeout=TIMEOUT_S)
    finally:
        driver.kill()
    assert driver.returncode == 0, err
    assert "SIGINT: stopping" in err and "interrupted" not in err
    summary = json.loads(out)  # the summary of the part it drove, and its figure
    assert summary["exit_reason"] == "finished" and summary["figure_path"]
    log = read_log(next(tmp_path.glob("*.mcap")))
    assert log.control[-1].state == "FINISHED"
    assert (log.control[-1].v, log.control[-1].omega) == (0.0, 0.0)
    assert 0.5 < log.control[-1].t < 15.0  # stopped early, not at the end of its 20 s


def test_ctrl_c_ends_link_check_with_its_report_and_the_vehicle_left_as_on_finish_says(
    vehicle,
) -> None:
    """Before: a KeyboardInterrupt in its sleep: exit 130, no report."""
    driver = _driver(
        "-m",
        "rover_driver",
        "link-check",
        "--guided",
        "--arm",
        "--duration",
        "30",
        "--set",
        "link.kind=mavlink",
        "--set",
        f'link.mavlink.connect="udpin:127.0.0.1:{vehicle.port}"',
        stdout=subprocess.PIPE,
    )
    try:
        # it switched and armed: listening now
        _wait_until(lambda: vehicle.sim.armed, "armed the vehicle", 0.05)
        time.sleep(0.5)
        driver.send_signal(signal.SIGINT)
        out, err = driver.communicate(timeout=TIMEOUT_S)
    finally:
        driver.kill()
    assert driver.returncode == 0, err
    assert "SIGINT: stopping" in err and "interrupted" not in err
    assert "poses: " in out and "last pose: " in out
    assert "vehicle left as on_finish = disarm says" in out and not vehicle.sim.armed


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGHUP])
def test_a_stop_signal_ends_a_sim_bridge_simulator_on_the_same_path(tmp_path, signum) -> None:
    """The simulators take the driver's one signal path (``console.stop_requests``): the
    vehicle loop stops at its next step, exit 0, and it says so."""
    port = free_udp_port()  # nobody listens: the vehicle only sends, to loopback
    err_path, out_path = tmp_path / "stderr.txt", tmp_path / "stdout.txt"
    with err_path.open("w") as err_file, out_path.open("w") as out_file:
        simulator = _driver(
            "-m",
            "sim_bridge",
            "mavlink",
            "--connect",
            f"udpout:127.0.0.1:{port}",
            "--duration",
            "60",
            stdout=out_file,
            stderr=err_file,
        )
        try:  # the vehicle loop runs: its boot messages come from it
            _wait_until(lambda: "sim vehicle says" in err_path.read_text(), "booted", 0.05)
            simulator.send_signal(signum)
            simulator.wait(timeout=TIMEOUT_S)
        finally:
            simulator.kill()
    err = err_path.read_text()
    assert simulator.returncode == 0, err
    assert f"{signal.Signals(signum).name}: stopping" in err and "Traceback" not in err
    assert out_path.read_text().startswith("simulated ")  # its end-of-run summary
