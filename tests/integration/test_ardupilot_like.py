"""The driver against the simulated ArduPilot Rover behaving like the real one: a boot to
wait for, refusals with reasons, a vehicle that dies, the end-of-run policy, and a ground
station (pymavlink's own helpers) that lists parameters and sees position unasked.
All traffic on 127.0.0.1; every simulator process is bounded."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.cli import main
from rover_driver.links.mavlink_adapter import ROVER_MODES
from rover_driver.recording.reader import read_log
from rover_driver.service import ExitReason, Status
from rover_driver.types import DriverState, Pose2D
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.process import free_udp_port, mavlink_sim
from sim_bridge.runner import RealTimeRunner

ROOT = Path(__file__).resolve().parents[2]
SIM_MAVLINK = ROOT / "configs" / "sim-mavlink.toml"
GCS_PROBE = Path(__file__).with_name("gcs_probe.py")


@pytest.fixture
def vehicle_on_udp() -> Iterator[callable]:
    """An in-process simulated ArduPilot on udpout:127.0.0.1:PORT, in real time."""
    started: list[tuple[MavlinkSimVehicle, RealTimeRunner]] = []

    def start(**params) -> tuple[MavlinkSimVehicle, int]:
        port = free_udp_port()
        vehicle = MavlinkSimVehicle(
            SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
            f"udpout:127.0.0.1:{port}",
            MavlinkVehicleParams(**params),
        )
        vehicle.open()
        runner = RealTimeRunner(vehicle, step_s=0.002)
        runner.start()
        started.append((vehicle, runner))
        return vehicle, port

    yield start
    for vehicle, runner in started:
        runner.stop()
        vehicle.close()


def _config(port: int, *extra: str):
    return load_config(
        SIM_MAVLINK,
        [
            f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
            "link.mavlink.arm_retry_s=0.5",
            "trajectory.duration_s=2",
            "service.pose_timeout_s=0.5",
            "recording.enabled=false",
            *extra,
        ],
    )


def test_run_started_while_the_vehicle_boots_waits_with_its_reason_then_tracks(
    vehicle_on_udp,
) -> None:
    # a 4 s boot: arming refused ("Arm: ...") until the position estimate at 4 s
    vehicle, port = vehicle_on_udp(boot_time_s=4.0)
    lines: list[Status] = []
    started = time.monotonic()
    with build_stack(_config(port), on_status=lines.append) as stack:
        stack.service.status_interval_s = 0.2
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED
    tracking_at = next(t for t, s, _ in result.transitions if s is DriverState.TRACKING)
    waited = [s.waiting_for for s in lines if s.state is DriverState.WAITING_FOR_POSE]
    assert any("refused arming" in w and "Arm: " in w for w in waited), waited
    assert tracking_at - started >= 3.9  # not before the boot allowed it (4 s)
    assert time.monotonic() - started < 15.0
    assert (vehicle.mode, vehicle.armed) == (ROVER_MODES["HOLD"], False)  # on_finish


def test_a_vehicle_never_ready_ends_the_run_with_its_own_joined_reason(
    vehicle_on_udp, capsys
) -> None:
    _, port = vehicle_on_udp(boot_time_s=42.0)
    argv = ["run", "--config", str(SIM_MAVLINK), "--quiet"]
    for key in (
        f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
        "link.mavlink.arm_retry_s=0.5",
        "service.ready_timeout_s=3",
        "recording.enabled=false",
    ):
        argv += ["--set", key]
    assert main(argv) == 3
    out = capsys.readouterr()
    text = out.out + out.err
    assert "vehicle not ready within 3 s" in text
    assert "the vehicle refused arming: MAV_RESULT_FAILED (Arm: " in text
    assert "Traceback" not in text


@pytest.mark.parametrize(
    ("policy", "mode", "armed"),
    [("disarm", "HOLD", False), ("hold", "HOLD", True), ("keep", "GUIDED", True)],
)
def test_on_finish_leaves_the_vehicle_as_configured(vehicle_on_udp, policy, mode, armed) -> None:
    vehicle, port = vehicle_on_udp(boot_time_s=0.0)
    config = _config(port, f'link.mavlink.on_finish="{policy}"')
    with build_stack(config) as stack:
        assert stack.service.run().reason is ExitReason.FINISHED
    assert (vehicle.mode, vehicle.armed) == (ROVER_MODES[mode], armed)


def test_on_finish_never_overrides_an_operator_who_took_the_vehicle(vehicle_on_udp) -> None:
    # the operator switches to MANUAL at 1.5 s: the run ends (not obeying), MANUAL stays armed
    vehicle, port = vehicle_on_udp(boot_time_s=0.0, operator_mode_at_s=1.5, operator_mode="MANUAL")
    with build_stack(_config(port, "trajectory.duration_s=10")) as stack:
        assert stack.service.run().reason is ExitReason.FAILSAFE_STOP
    assert (vehicle.mode, vehicle.armed) == (ROVER_MODES["MANUAL"], True)


def test_a_vehicle_killed_mid_run_is_a_quiet_failsafe_and_the_loop_keeps_its_rate(
    tmp_path: Path,
) -> None:
    # SITL-like: the vehicle serves TCP; it dies 2 s into tracking. The driver: failsafe
    # within the pose timeout, reconnect attempts off the loop, stdout only its JSON
    with mavlink_sim(tmp_path / "sim.log", tcp=True, lifetime_s=60.0) as sim:
        argv = [sys.executable, "-m", "rover_driver", "run", "--config", str(SIM_MAVLINK)]
        for key in (
            f'link.mavlink.connect="{sim.connect}"',
            "link.mavlink.arm_retry_s=0.5",
            "trajectory.duration_s=30",
            "service.pose_timeout_s=0.3",
            "service.resume_timeout_s=4.5",
            f'recording.directory="{tmp_path / "logs"}"',
        ):
            argv += ["--set", key]
        driver = subprocess.Popen(
            [*argv, "--json", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        # the vehicle dies 3 s into tracking, timed from the driver's own "→ TRACKING" line:
        # a kill timed from the launch left too little tracking on a loaded machine (a
        # slow start ate it: 96 tracked periods where the test wants > 100)
        killer = threading.Timer(3.0, sim.process.kill)
        lines: list[str] = []

        def read_stderr() -> None:
            assert driver.stderr is not None
            for line in driver.stderr:
                lines.append(line)
                if "→ TRACKING" in line and not killer.is_alive() and not killer.finished.is_set():
                    killer.start()

        stdout: list[str] = []

        def read_stdout() -> None:
            assert driver.stdout is not None
            stdout.append(driver.stdout.read())

        readers = [threading.Thread(target=f, daemon=True) for f in (read_stderr, read_stdout)]
        for reader in readers:
            reader.start()
        try:
            driver.wait(timeout=60)  # bounded: a hung driver fails the test, never hangs it
            for reader in readers:
                reader.join(5.0)
        finally:
            killer.cancel()
            driver.kill()
        out, err = "".join(stdout), "".join(lines)
    assert driver.returncode == 4, err[-2000:]
    result = json.loads(out)  # stdout is the JSON and nothing else: no pymavlink prints
    assert result["exit_reason"] == "failsafe_stop"
    assert "EOF on TCP socket" not in out + err
    assert len(err.splitlines()) < 40, err  # throttled: not one warning per period
    log = read_log(next((tmp_path / "logs").glob("*.mcap")))
    rows = log.control
    first_failsafe = next(k for k, row in enumerate(rows) if row.state == "FAILSAFE")
    tracked_before = [row for row in rows[:first_failsafe] if row.state == "TRACKING"]
    assert len(tracked_before) > 100
    age = rows[first_failsafe].pose_age_s
    # within the pose timeout (+ up to 5 periods of a stalled VM; a blocked loop is seconds)
    assert age is not None and age <= 0.3 + 0.1
    gone = [row for row in rows[first_failsafe:] if row.state == "FAILSAFE"]
    span_s = gone[-1].t - gone[0].t
    assert span_s > 4.0  # reconnect attempts happened meanwhile (every 1–4 s)
    assert len(gone) / span_s > 30.0  # 50 Hz less the VM's stalls (measured 49.4 Hz)
    assert max(row.loop_dt_s for row in gone[1:]) < 0.5
    assert any("reconnecting the link" in text for _, _, text in log.logs)


def test_a_ground_station_lists_parameters_and_sees_position_without_asking(
    tmp_path: Path,
) -> None:
    with mavlink_sim(tmp_path / "sim.log", tcp=True, lifetime_s=60.0) as sim:
        time.sleep(1.0)  # the simulated SERIAL0 is listening
        probe = subprocess.run(
            [sys.executable, str(GCS_PROBE), sim.connect],
            check=False,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert probe.returncode == 0, probe.stderr
    seen = json.loads(probe.stdout.splitlines()[-1])
    assert seen["heartbeat"] == {"type": 10, "autopilot": 3}  # GROUND_ROVER, ARDUPILOTMEGA
    assert seen["global_position_int"] == [-353632621, 1491652374]  # home, at rest
    assert seen["sys_status"]
    assert seen["param_count"] >= 14
    assert seen["params"] == {"SCHED_LOOP_RATE": 50.0, "WP_SPEED": 3.0}
    assert seen["param_set_echo"] == ["ATC_ACCEL_MAX", 0.5]
    assert seen["autopilot_version"] and seen["home_position"]
    assert seen["flight_sw_version"] == (4 << 24) | (8 << 16)  # 4.8.0-dev
    assert seen["set_mode_ack"] == [11, 0] and seen["mode_after_set_mode"] == "HOLD"
    # 4 Hz from the 50 Hz loop: 240 / 260 ms apart (the default was 1 Hz)
    assert 240 <= seen["attitude_interval_ms_after_request_data_stream"] <= 260


@pytest.mark.parametrize(
    ("policy", "mode", "armed"),
    [("disarm", "HOLD", False), ("hold", "HOLD", True), ("keep", "GUIDED", True)],
)
def test_link_check_with_guided_and_arm_leaves_the_vehicle_as_on_finish_says(
    vehicle_on_udp, capsys, policy, mode, armed
) -> None:
    """Before: ``link-check --guided --arm`` left the vehicle GUIDED and armed whatever
    ``on_finish`` said."""
    vehicle, port = vehicle_on_udp(boot_time_s=0.0)
    argv = ["link-check", "--guided", "--arm", "--duration", "0.3"]
    for key in (
        "link.kind=mavlink",
        f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
        f'link.mavlink.on_finish="{policy}"',
    ):
        argv += ["--set", key]
    assert main(argv) == 0
    assert (vehicle.mode, vehicle.armed) == (ROVER_MODES[mode], armed)
    assert f"vehicle left as on_finish = {policy} says" in capsys.readouterr().out


def test_a_run_through_a_ground_station_that_keeps_re_requesting_streams_holds_tracking(
    vehicle_on_udp, caplog
) -> None:
    """Issue 28: routed through MAVProxy (which re-requests every stream at 4 Hz every 15
    s), the driver's 40 Hz poses fell to 4 Hz: 17 stale-pose failsafes, the trajectory never
    started, exit 4. Here a ground station sends MAVProxy's REQUEST_DATA_STREAM on the
    vehicle's link every 7 s of a 20 s run (twice MAVProxy's pace); the link hears each
    stream go silent and asks again before a pose is 0.2 s old: no failsafe, and the circle
    tracked as without it (measured: RMS 9 mm over a 35 s run through three re-requests;
    3 failsafes before the link watched the silence)."""
    _, port = vehicle_on_udp(boot_time_s=0.0)
    config = _config(
        port, "trajectory.duration_s=20", "service.pose_timeout_s=0.2", 'trajectory.name="circle"'
    )
    stop = threading.Event()
    requests = []

    with build_stack(config, keep_trace=True) as stack:
        link = stack.service.link

        def ground_station() -> None:
            start = time.monotonic()
            while not stop.wait(0.05):
                if time.monotonic() - start >= 3.0 + 7.0 * len(requests):
                    link._send(lambda mav: mav.request_data_stream_send(1, 1, 0, 4, 1))
                    requests.append(time.monotonic() - start)

        gcs = threading.Thread(target=ground_station, name="fake gcs", daemon=True)
        with caplog.at_level("WARNING", logger="rover_driver.links.mavlink_link"):
            gcs.start()
            try:
                result = stack.service.run()
            finally:
                stop.set()
                gcs.join(2.0)
    assert len(requests) >= 3
    assert result.reason is ExitReason.FINISHED and result.stats.failsafes == 0
    assert caplog.text.count("LOCAL_POSITION_NED stream silent") >= 3
    trace = result.trace
    assert trace is not None
    error = trace.position_error_m[trace.t > 10.0]
    assert float(error.max()) < 0.05
