"""The MAVLink link against the simulated ArduPilot-like rover in another process, over
UDP on 127.0.0.1 only. Every simulator process is bounded (``--duration``) and stopped by
the test."""

import math
import socket
import threading
import time
from pathlib import Path

import pytest
from rover_driver.errors import LinkError
from rover_driver.links.base import LinkSetup
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_adapter import (
    ROVER_MODES,
    MavlinkConnection,
    mavlink,
    refuse_a_held_udp_port,
)
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.links.pose_gate import PoseGate
from rover_driver.types import Pose2D, Twist, WheelSpeeds
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import SimulatedRover
from sim_bridge.process import free_udp_port, mavlink_sim
from sim_bridge.runner import RealTimeRunner

TIMEOUT_S = 5.0
START = [
    "--set",
    "simulator.initial_x_m=1.5",
    "--set",
    "simulator.initial_y_m=-2.0",
    "--set",
    "simulator.initial_theta_rad=0.5",
]


def _params(port: int, **overrides) -> MavlinkLinkParams:
    defaults = {"connect": f"udpin:127.0.0.1:{port}", "connect_timeout_s": TIMEOUT_S}
    return MavlinkLinkParams(**{**defaults, **overrides})


def test_handshake_sets_guided_and_arms_with_acks(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log") as sim,
        MavlinkLink(_params(sim.port, set_guided=True, arm=True)) as link,
    ):
        link.wait_until_ready(TIMEOUT_S)
        assert link.readiness() == ""
        assert link.vehicle_mode() == ("GUIDED", True)
        health = link.health()
        assert health.healthy and health.vehicle_state == "GUIDED armed"
        assert health.vehicle_status_age_s is not None and health.vehicle_status_age_s < 2.0
        link.set_armed(False)
        assert link.vehicle_mode() == ("GUIDED", False)
        link.set_mode("HOLD")
        assert link.vehicle_mode() == ("HOLD", False)


def test_stream_rates_are_capped_by_the_vehicles_loop_rate(tmp_path: Path) -> None:
    # SCHED_LOOP_RATE 30 Hz: ArduPilot refuses intervals under 1.25 loop periods, so the
    # link asks for 30 / 1.25 = 24 Hz instead of 100, and gets it at once
    sim = ["--set", "simulator.mavlink.loop_rate_hz=30"]
    with (
        mavlink_sim(tmp_path / "sim.log", *sim) as sim,
        MavlinkLink(_params(sim.port, pose_rate_hz=100)) as link,
    ):
        assert link.stream_rates() == {
            "HEARTBEAT": 10.0,
            "LOCAL_POSITION_NED": 24.0,
            "ATTITUDE": 24.0,
        }
        assert not any("too fast" in text for text in link.statustexts())


def test_a_rate_the_vehicle_allows_is_granted_as_asked(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log") as sim,
        MavlinkLink(_params(sim.port, pose_rate_hz=20)) as link,
    ):
        assert link.stream_rates() == {
            "HEARTBEAT": 10.0,
            "LOCAL_POSITION_NED": 20.0,
            "ATTITUDE": 20.0,
        }


def test_a_refused_arming_keeps_the_link_waiting_with_the_vehicles_reason(tmp_path: Path) -> None:
    sim = ["--set", 'simulator.mavlink.arming_refused_reason="Hardware safety switch"']
    with (
        mavlink_sim(tmp_path / "sim.log", *sim) as sim,
        MavlinkLink(_params(sim.port, set_guided=True, arm=True, arm_retry_s=0.2)) as link,
    ):
        reason = r"refused arming: MAV_RESULT_FAILED \(PreArm: Hardware safety switch\)"
        with pytest.raises(LinkError, match=r"vehicle not ready within 2 s: the vehicle " + reason):
            link.wait_until_ready(2.0)
        assert link.vehicle_mode() == ("GUIDED", False)


def test_poses_carry_the_vehicles_values_and_its_time(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *START) as sim,
        MavlinkLink(_params(sim.port, pose_rate_hz=50)) as link,
    ):
        first = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        second = link.wait_for_pose(first.t, TIMEOUT_S).pose
        third = link.wait_for_pose(second.t, TIMEOUT_S).pose
        # the heading as ArduPilot's EKF reports it: 0.018 rad above the one it drives
        assert (first.x, first.y, first.theta) == pytest.approx((1.5, -2.0, 0.518), abs=1e-6)
        # 50 Hz of vehicle time: the poses sit on its 20 ms grid. The slot keeps only the
        # newest pose, so a stalled test thread may see a later one: a whole number of steps
        steps = (third.t - second.t) / 0.02
        assert round(steps) >= 1 and steps == pytest.approx(round(steps), abs=1e-4)
        assert link.health().frames_rejected == 0


def test_odometry_is_a_pose_source_too(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *START) as sim,
        MavlinkLink(_params(sim.port, pose_source="odometry")) as link,
    ):
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        # (the EKF's heading, 0.018 rad above the driven one, in the quaternion too)
        assert (pose.x, pose.y, pose.theta) == pytest.approx((1.5, -2.0, 0.518), abs=1e-6)
        assert link.stream_rates() == {"HEARTBEAT": 10.0, "ODOMETRY": 40.0}


def test_setpoints_move_the_plant_as_turn_rate_and_speed(tmp_path: Path) -> None:
    # lock-step, the ideal vehicle: each setpoint is 0.01 s of driving. 100 × (1 m/s,
    # 0.5 rad/s) from the origin heading north is an arc of radius 2 m: x = 2 sin 0.5,
    # y = 2 (1 − cos 0.5), θ = 0.5 (the setpoint's frame, mask and signs end to end)
    ideal = ["--set", "simulator.mavlink.ideal=true"]
    with (
        mavlink_sim(tmp_path / "sim.log", "--lockstep", "0.01", *ideal) as sim,
        MavlinkLink(_params(sim.port, set_guided=True, arm=True)) as link,
    ):
        link.wait_until_ready(TIMEOUT_S)
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        for _ in range(100):
            link.send(Twist(1.0, 0.5))
            pose = link.wait_for_pose(pose.t, TIMEOUT_S).pose
        assert pose.t == pytest.approx(1.0, abs=1e-3)
        assert (pose.x, pose.y, pose.theta) == pytest.approx(
            (2 * math.sin(0.5), 2 * (1 - math.cos(0.5)), 0.5), abs=1e-4
        )


def test_the_guided_timeout_stops_the_rover(tmp_path: Path, wait_until) -> None:
    # the ideal vehicle (instant speed); the calibrated one's braking: test_ardupilot_vehicle
    sim = [
        "--set",
        "simulator.mavlink.guided_timeout_s=0.3",
        "--set",
        "simulator.mavlink.ideal=true",
    ]
    with (
        mavlink_sim(tmp_path / "sim.log", *sim) as sim,
        MavlinkLink(_params(sim.port, set_guided=True, arm=True)) as link,
    ):
        link.wait_until_ready(TIMEOUT_S)
        start = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        link.send(Twist(1.0, 0.0))
        said = "target not received last 0.3secs, stopping"
        assert wait_until(lambda: said in link.statustexts())
        time.sleep(0.1)  # let the poses published before the stop arrive
        stopped = link.latest_pose().pose
        time.sleep(0.3)
        later = link.wait_for_pose(stopped.t, TIMEOUT_S).pose
        assert 0.25 < stopped.x - start.x < 0.45  # ≈ 1 m/s × 0.3 s, then nothing more
        assert later.x == pytest.approx(stopped.x, abs=1e-6)


def test_setpoints_outside_guided_are_ignored_as_ardupilot_does(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *START) as sim,
        MavlinkLink(_params(sim.port)) as link,
    ):  # MANUAL, disarmed: ArduPilot drops the setpoints without a word
        start = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        for _ in range(25):
            link.send(Twist(1.0, 0.0))
            time.sleep(0.02)
        later = link.wait_for_pose(start.t, TIMEOUT_S).pose
        assert (later.x, later.y) == pytest.approx((start.x, start.y), abs=1e-9)
        assert link.vehicle_mode() == ("MANUAL", False)


def test_messages_from_a_foreign_system_are_ignored_and_counted(tmp_path: Path, wait_until) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log", *START) as sim,
        MavlinkLink(_params(sim.port, pose_rate_hz=10)) as link,
    ):
        intruder = MavlinkConnection(f"udpout:127.0.0.1:{sim.port}", 115200, 77, 1)
        try:
            for _ in range(3):
                intruder.mav.heartbeat_send(10, 3, 129, 15, 4)
                intruder.mav.local_position_ned_send(1, 999.0, 999.0, 0.0, 0.0, 0.0, 0.0)
                intruder.mav.attitude_send(1, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0)
            assert wait_until(lambda: link.health().rejected.get("foreign_sender", 0) >= 9)
        finally:
            intruder.close()
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        assert pose.x == pytest.approx(1.5, abs=1e-6)
        assert link.vehicle_mode() == ("MANUAL", False)  # the intruder's "armed GUIDED" ignored


def test_no_vehicle_is_a_clear_error_after_the_timeout() -> None:
    port = free_udp_port()
    with pytest.raises(LinkError, match="no HEARTBEAT from system 1 component 1"):
        MavlinkLink(_params(port, connect_timeout_s=0.3)).open()


def test_waiting_for_the_first_heartbeat_gives_up_at_once_when_interrupted() -> None:
    """A stop request while the link waits for the vehicle (issue 27: 8.8 s more)."""
    link = MavlinkLink(_params(free_udp_port(), connect_timeout_s=10.0))
    timer = threading.Timer(0.3, link.interrupt_open)
    started = time.monotonic()
    timer.start()
    with pytest.raises(LinkError, match="stopped while waiting for the vehicle's heartbeat"):
        link.open()
    assert 0.3 <= time.monotonic() - started < 1.0
    assert not link.health().is_open


def test_the_link_sends_twists_only(tmp_path: Path) -> None:
    with (
        mavlink_sim(tmp_path / "sim.log") as sim,
        MavlinkLink(_params(sim.port)) as link,
        pytest.raises(LinkError, match="sends Twist, not WheelSpeeds"),
    ):
        link.send(WheelSpeeds(1.0, 1.0))


class _Heartbeat:
    """What the link reads of a HEARTBEAT."""

    def __init__(self, mode: str, armed: bool) -> None:
        self.custom_mode = ROVER_MODES[mode]
        self.base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )


@pytest.mark.parametrize(
    ("mode", "armed", "disobedience"),
    [
        ("GUIDED", True, ""),
        ("HOLD", True, "vehicle in HOLD, not GUIDED"),
        ("MANUAL", True, "vehicle in MANUAL, not GUIDED"),
        ("RTL", False, "vehicle in RTL, not GUIDED"),
        ("GUIDED", False, "vehicle disarmed"),
    ],
)
def test_the_obedience_monitor_reads_mode_and_arming_from_the_heartbeat(
    mode: str, armed: bool, disobedience: str
) -> None:
    link = MavlinkLink(_params(14550))
    assert link.disobedience() == ""  # no heartbeat yet: that is the link's own problem
    link._on_heartbeat(_Heartbeat(mode, armed))
    assert link.disobedience() == disobedience
    health = link.health()
    assert health.obeying is (not disobedience)
    assert not health.healthy and health.detail == disobedience  # (never opened, too)


def test_without_the_loop_rate_a_refused_rate_steps_down_to_the_next_common_one() -> None:
    # a vehicle that does not answer PARAM_REQUEST_READ: 100, 80 and 50 Hz are refused by
    # its 50 Hz loop, 40 Hz is granted (halving would have given 25 Hz); the refusal's two
    # STATUSTEXT chunks arrive as one sentence
    port = free_udp_port()
    vehicle = MavlinkSimVehicle(
        SimulatedRover(), f"udpout:127.0.0.1:{port}", MavlinkVehicleParams(boot_time_s=0.0)
    )
    vehicle._on_param_request_read = lambda msg: None  # type: ignore[method-assign]
    params = _params(port, pose_rate_hz=100, command_timeout_s=0.3)
    with vehicle, RealTimeRunner(vehicle, step_s=0.002), MavlinkLink(params) as link:
        assert link.stream_rates()["LOCAL_POSITION_NED"] == 40.0
        assert link.stream_rates()["ATTITUDE"] == 40.0
        refusal = "Requested rate for message ID 32 too fast. Increase SCHED_LOOP_RATE"
        assert refusal in link.statustexts()
        # its limits are not known (the run plans with the config's), asked once, not 5 times
        assert link.vehicle_limits() == ()


def test_the_link_reads_the_bounds_the_vehicle_puts_on_a_setpoint() -> None:
    port = free_udp_port()
    vehicle_params = MavlinkVehicleParams(boot_time_s=0.0, turn_accel_max_radps2=1.5)
    vehicle = MavlinkSimVehicle(SimulatedRover(), f"udpout:127.0.0.1:{port}", vehicle_params)
    with vehicle, RealTimeRunner(vehicle, step_s=0.002), MavlinkLink(_params(port)) as link:
        limits = {limit.key: limit for limit in link.vehicle_limits()}
    assert limits["max_yaw_accel_radps2"].value == pytest.approx(1.5, rel=1e-6)
    assert limits["max_yaw_accel_radps2"].source == "ATC_STR_ACC_MAX = 85.9437 deg/s²"
    assert sorted(limits) == [
        "max_accel_mps2",
        "max_decel_mps2",
        "max_yaw_accel_radps2",
        "max_yaw_rate_radps",
    ]


def test_a_tcp_connection_the_vehicle_closes_ends_once_and_prints_nothing(capsys) -> None:
    # pymavlink alone prints "EOF on TCP socket" on every read after the peer closed, in a
    # busy loop; the adapter ends the connection once and then reports nothing
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        conn = MavlinkConnection(f"tcp:127.0.0.1:{port}", 115200, 1, 191)
        peer, _ = server.accept()
        peer.close()
        try:
            with pytest.raises(LinkError, match="the vehicle closed the connection"):
                for _ in range(50):
                    conn.receive(0.05)
            assert conn.peer_closed
            started = time.monotonic()
            assert [conn.receive(0.05) for _ in range(3)] == [None, None, None]
            assert time.monotonic() - started >= 0.15  # waits, does not spin
        finally:
            conn.close()
    assert capsys.readouterr().out == ""


def test_a_refused_tcp_connect_fails_at_once_without_printing(capsys) -> None:
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    started = time.monotonic()
    with pytest.raises(LinkError, match="cannot open MAVLink connection"):
        MavlinkConnection(f"tcp:127.0.0.1:{port}", 115200, 1, 191)
    assert time.monotonic() - started < 0.9  # pymavlink's retries would sleep 1 s each
    assert capsys.readouterr().out == ""


def test_a_pose_that_sat_in_a_queue_carries_its_delay_from_time_boot_ms() -> None:
    # pymavlink packs what ArduPilot would send (LOCAL_POSITION_NED and ATTITUDE of one
    # time_boot_ms at 25 Hz); the driver reads them 2, 2, 42, 2 and 22 ms after that time
    now = [0.0]
    link = MavlinkLink(_params(14550), LinkSetup(clock=lambda: now[0], receive="poll"))
    link.pose_gate = PoseGate()
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    reader = mavlink.MAVLink(None)
    delays = []
    for k, late_s in enumerate((0.002, 0.002, 0.042, 0.002, 0.022)):
        t_ms = 60_000 + 40 * k
        now[0] = 100.0 + t_ms * 1e-3 + late_s
        for message in (
            mavlink.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0),
            mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0),
        ):
            link._handle(reader.decode(bytearray(message.pack(vehicle))))
        delays.append(link.latest_pose().delay_s)
    assert delays == pytest.approx([0.0, 0.0, 0.040, 0.0, 0.020], abs=2e-4)


def _odometry_message(t_us: int, x: float, y: float, yaw: float) -> object:
    unknown = [math.nan] + [0.0] * 20
    half = 0.5 * yaw
    return mavlink.MAVLink_odometry_message(
        t_us,
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_BODY_FRD,
        x,
        y,
        0.0,
        [math.cos(half), 0.0, 0.0, math.sin(half)],
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        unknown,
        unknown,
        0,
        mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
        100,
    )


@pytest.mark.parametrize("pose_source", ["odometry", "local_position"])
def test_only_the_configured_pose_source_makes_poses(pose_source: str) -> None:
    # ArduPilot streams LOCAL_POSITION_NED and ATTITUDE at MAV1_POSITION's 1 Hz unasked;
    # with ODOMETRY as the pose they made a second, interleaved pose stream (measured:
    # 1 pose a second rejected as time_backwards against the ODOMETRY of the same time)
    link = MavlinkLink(_params(14550, pose_source=pose_source), LinkSetup(receive="poll"))
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    reader = mavlink.MAVLink(None)
    for message in (
        mavlink.MAVLink_local_position_ned_message(1000, 5.0, 6.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_attitude_message(1000, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0),
        _odometry_message(1_020_000, 1.0, 2.0, 0.5),
    ):
        link._handle(reader.decode(bytearray(message.pack(vehicle))))
    pose = link.latest_pose().pose
    expected = (1.02, 1.0, 2.0, 0.5) if pose_source == "odometry" else (1.0, 5.0, 6.0, 0.25)
    assert (pose.t, pose.x, pose.y, pose.theta) == pytest.approx(expected, abs=1e-6)
    assert link.health().poses_received == 1


def test_as_the_pose_link_it_never_asks_for_guided_or_arming_nor_judges_the_mode() -> None:
    # an autopilot that only localises (the wheels on ODrive): in MANUAL and disarmed it is
    # ready and obeying; set_guided / arm / on_finish do not apply; its estimate streams
    port = free_udp_port()
    rover = SimulatedRover(start=Pose2D(0.0, 1.5, -2.0, 0.5))
    vehicle = MavlinkSimVehicle(
        rover,
        f"udpout:127.0.0.1:{port}",
        MavlinkVehicleParams(boot_time_s=0.0, initial_mode="MANUAL"),
        drives_plant=False,
    )
    params = _params(port, set_guided=True, arm=True, on_finish="disarm", pose_rate_hz=25)
    setup = LinkSetup(role="pose")
    with vehicle, RealTimeRunner(vehicle, step_s=0.002), MavlinkLink(params, setup) as link:
        pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
        # (its estimate's heading: 0.018 rad above the plant's, as ArduPilot's EKF)
        assert (pose.x, pose.y, pose.theta) == pytest.approx((1.5, -2.0, 0.518), abs=1e-6)
        assert link.readiness() == "" and link.disobedience() == ""
        assert link.vehicle_mode() == ("MANUAL", False)
        assert link.stream_rates()["LOCAL_POSITION_NED"] == 25.0
        link.finish()
        time.sleep(0.3)  # a mode change or arming would have been acknowledged by now
        assert (vehicle.mode, vehicle.armed) == (ROVER_MODES["MANUAL"], False)
        assert vehicle.setpoints_received == 0
        assert link.problem() == ""


@pytest.mark.parametrize("scheme", ["udpin", "udp"])
def test_a_listening_connection_on_a_held_udp_port_is_refused(scheme) -> None:
    # pymavlink's "udp:" listens as "udpin:" does; a sending "udpout:" binds no port
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(LinkError, match=f"UDP port {port} is already in use"):
            refuse_a_held_udp_port(f"{scheme}:127.0.0.1:{port}")
        refuse_a_held_udp_port(f"udpout:127.0.0.1:{port}")  # not listening: no probe
    finally:
        holder.close()
    refuse_a_held_udp_port(f"{scheme}:127.0.0.1:{port}")  # free again


def test_a_text_banner_before_the_first_mavlink_message_is_not_a_rejection() -> None:
    """Issue 28: every cold start counted `rejected 23 (bad_data 23)`, SITL's text banner on
    its first port. What pymavlink's parser makes of bytes before this connection's first
    MAVLink message is not counted; the same garbage after it is."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True  # as the link's own parser: junk becomes BAD_DATA messages
    link = MavlinkLink(MavlinkLinkParams(connect="udpin:127.0.0.1:14559"))
    banner = mav.parse_buffer(b"Init ArduRover V4.8.0-dev (abcdef12)\r\nFree RAM: 65535\r\n")
    assert banner and all(m.get_type() == "BAD_DATA" for m in banner)
    for message in banner:
        link._handle(message)
    assert dict(link.health().rejected) == {}
    heartbeat = mav.heartbeat_encode(
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
    )
    heartbeat.pack(mav)
    link._handle(heartbeat)
    for message in banner:
        link._handle(message)
    assert dict(link.health().rejected) == {"bad_data": len(banner)}


def test_a_pose_stream_a_ground_station_turned_down_is_asked_for_again(caplog) -> None:
    """Issue 28: MAVProxy's REQUEST_DATA_STREAM at 4 Hz took the 40 Hz pose stream to 4 Hz
    (on real ArduPilot, and so on the simulated one) and the link never asked again. The
    request is sent here as a ground station sends it, on the vehicle's link; the link sees
    the rate fall within its next check (1 s) and asks again, and the stream comes back."""
    port = free_udp_port()
    vehicle = MavlinkSimVehicle(
        SimulatedRover(), f"udpout:127.0.0.1:{port}", MavlinkVehicleParams(boot_time_s=0.0)
    )

    def pose_rate_hz(link: MavlinkLink, over_s: float = 0.5) -> float:
        before = link.health().poses_received
        time.sleep(over_s)
        return (link.health().poses_received - before) / over_s

    with vehicle, RealTimeRunner(vehicle, step_s=0.002), MavlinkLink(_params(port)) as link:
        assert link.stream_rates()["LOCAL_POSITION_NED"] == 40.0
        time.sleep(1.5)  # flowing at its rate: watched from now on
        with caplog.at_level("WARNING", logger="rover_driver.links.mavlink_link"):
            link._send(lambda mav: mav.request_data_stream_send(1, 1, 0, 4, 1))  # MAVProxy's
            deadline = time.monotonic() + 5.0
            while "asking again" not in caplog.text and time.monotonic() < deadline:
                time.sleep(0.05)
            # (without the ask the stream stays at 4 Hz: the vehicle did turn it down)
            assert "LOCAL_POSITION_NED stream " in caplog.text
            assert ", granted 40 Hz: asking again" in caplog.text
            rate = 0.0
            while rate < 30.0 and time.monotonic() < deadline:
                rate = pose_rate_hz(link)
        assert rate >= 30.0  # back near 40 Hz
        assert link.problem() == ""
