"""Contract of the CAN link against the simulated rover's CAN node, on every bus backend.

Each test opens a link and a node on the same bus (a fresh ``virtual`` channel, or vcan0
where the host has it) and closes both; the leak guard in ``tests/conftest.py`` fails a
test that does not.
"""

import errno
import math
import socket
import time
from collections.abc import Iterator
from dataclasses import replace

import can
import pytest
from rover_driver.errors import ConfigError, HostError, LinkError
from rover_driver.links.base import LINK_KINDS, LinkSetup, link_class, make_link
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_codec import CanFrame, FrameKind, RoverCanCodec
from rover_driver.links.can_link import CanLink, _TimeUnwrapper
from rover_driver.links.pose_gate import PoseGate
from rover_driver.types import DriverState, Pose2D, Twist, WheelSpeeds
from sim_bridge.can_node import CanSimNode
from sim_bridge.config import CanNodeParams
from sim_bridge.plant import PlantParams, SimulatedRover

TIMEOUT_S = 2.0


def as_message(frame: CanFrame) -> can.Message:
    """A codec frame as python-can's own message, for the raw test bus."""
    return can.Message(
        arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=frame.is_extended_id
    )


@pytest.fixture
def link(bus_params: CanLinkParams) -> Iterator[CanLink]:
    with CanLink(bus_params) as opened:
        yield opened


@pytest.fixture
def node(bus_params: CanLinkParams) -> Iterator[CanSimNode]:
    rover = SimulatedRover(PlantParams(), Pose2D(12.5, 1.234, -5.678, 2.5))
    with CanSimNode(rover, bus_params, CanNodeParams(setpoint_timeout_s=0.3)) as opened:
        yield opened


@pytest.fixture
def raw_bus(bus_params: CanLinkParams) -> Iterator[can.BusABC]:
    bus = can.Bus(interface=bus_params.interface, channel=bus_params.channel)
    yield bus
    bus.shutdown()


def test_the_pose_arrives_with_its_values_and_measurement_time(link, node) -> None:
    node.publish_pose()
    pose = link.wait_for_pose(-math.inf, TIMEOUT_S).pose
    assert pose.t == pytest.approx(12.5, abs=1e-6)  # the vehicle's clock, not arrival time
    assert (pose.x, pose.y) == pytest.approx((1.234, -5.678), abs=5e-4)
    assert pose.theta == pytest.approx(2.5, abs=5e-5)
    health = link.health()
    assert health.poses_received == 1 and health.frames_received == 2
    assert health.last_pose_age_s is not None and health.last_pose_age_s < TIMEOUT_S
    assert health.frames_rejected == 0 and health.healthy


def test_wheel_setpoints_move_the_plant_as_the_kinematics_say(link, node) -> None:
    # left 5, right 15 rad/s with r = 0.1, b = 0.5: v = 1 m/s, ω = 2 rad/s
    link.send(WheelSpeeds(5.0, 15.0))
    assert node.wait_for_setpoints(1, TIMEOUT_S)
    start = node.rover.state
    for _ in range(100):
        node.advance(0.001)  # 0.1 s, within the 0.3 s watchdog
    end = node.rover.state
    assert end.theta - start.theta == pytest.approx(2.0 * 0.1, abs=1e-9)
    travelled = math.hypot(end.x - start.x, end.y - start.y)
    assert travelled == pytest.approx(2 * (1.0 / 2.0) * math.sin(0.1), abs=1e-9)  # chord
    assert node.last_setpoint == WheelSpeeds(5.0, 15.0)


def test_the_vehicle_watchdog_stops_the_wheels_and_the_link_sees_it(link, node, wait_until) -> None:
    link.send(WheelSpeeds(10.0, 10.0))
    assert node.wait_for_setpoints(1, TIMEOUT_S)
    for _ in range(40):
        node.advance(0.01)  # 0.4 s without a setpoint > 0.3 s
    assert node.watchdog_tripped and node.rover.wheels == WheelSpeeds(0.0, 0.0)
    node.publish_status()
    node.publish_feedback()
    assert wait_until(lambda: "SetpointTimeout" in link.health().vehicle_state)
    assert link.health().vehicle_state.startswith("STOPPED")
    assert wait_until(lambda: link.latest_wheel_feedback() == WheelSpeeds(0.0, 0.0))


def test_the_driver_heartbeat_reaches_the_vehicle(link, node, wait_until) -> None:
    link.send_status(DriverState.TRACKING)
    assert wait_until(lambda: node.driver_state is DriverState.TRACKING)


def test_garbage_on_the_bus_is_counted_by_reason_and_the_pose_still_comes(
    link, node, raw_bus, wait_until
) -> None:
    codec = RoverCanCodec()
    good = codec.encode(FrameKind.POSE_POSITION, {"X": 0.0, "Y": 0.0}, 0)
    for frame in (
        CanFrame(0x555, bytes(8)),  # unknown id
        CanFrame(good.arbitration_id, good.data[:5]),  # wrong length
        CanFrame(good.arbitration_id, good.data[:7] + bytes([good.data[7] ^ 0xFF])),  # checksum
        CanFrame(0x120, bytes(8)),  # a driver frame: not ours to receive
    ):
        raw_bus.send(as_message(frame))
    assert wait_until(lambda: link.health().frames_rejected == 4)
    assert link.health().rejected == {"unknown_id": 1, "wrong_length": 1, "bad_checksum": 2}
    node.publish_pose()
    assert link.wait_for_pose(-math.inf, TIMEOUT_S).pose.t == pytest.approx(12.5)


def test_repeated_and_stale_counters_are_rejected(link, raw_bus, wait_until) -> None:
    codec = RoverCanCodec()
    frames = [
        codec.encode(FrameKind.WHEEL_FEEDBACK, {"Left": 1.0, "Right": 1.0}, c) for c in (4, 4, 12)
    ]
    for frame in frames:
        raw_bus.send(as_message(frame))
    assert wait_until(lambda: sum(link.health().rejected.values()) == 2)
    assert link.health().rejected == {"repeated_counter": 1, "stale_counter": 1}


def test_a_pose_half_without_its_partner_is_counted_and_not_used(
    link, node, raw_bus, wait_until
) -> None:
    codec = RoverCanCodec()
    raw_bus.send(as_message(codec.encode(FrameKind.POSE_POSITION, {"X": 9, "Y": 9}, 7)))
    raw_bus.send(as_message(codec.encode(FrameKind.POSE_POSITION, {"X": 1, "Y": 1}, 8)))
    assert wait_until(lambda: link.health().rejected.get("unpaired_pose") == 1)
    assert link.latest_pose() is None


def test_measurement_time_is_unwrapped_across_the_32_bit_microsecond_wrap(link, raw_bus) -> None:
    codec = RoverCanCodec()
    for counter, raw_us in enumerate((2**32 - 1000, 500)):  # 71.6 min, then just past it
        for kind, signals in (
            (FrameKind.POSE_POSITION, {"X": 0.0, "Y": 0.0}),
            (FrameKind.POSE_HEADING, {"Heading": 0.0, "MeasTime": raw_us}),
        ):
            raw_bus.send(as_message(codec.encode(kind, signals, counter)))
        # the first pose is at 4294.966296 s: wait for one after it
        link.wait_for_pose(-math.inf if counter == 0 else 4294.967, TIMEOUT_S)
    assert link.latest_pose().pose.t == pytest.approx((2**32 + 500) * 1e-6, abs=1e-9)


def test_a_failing_bus_is_counted_and_marks_the_link_unhealthy(link, wait_until) -> None:
    def broken_recv(timeout=None):
        raise can.CanOperationError("interface went down")

    python_can_bus = link._bus._bus
    working_recv = python_can_bus.recv
    python_can_bus.recv = broken_recv  # the python-can bus: what it raises when a socket dies
    assert wait_until(lambda: link.health().bus_errors >= 1)
    health = link.health()
    assert not health.healthy and "interface went down" in health.detail
    assert link.problem() == health.detail  # the control loop's cheap form says the same
    python_can_bus.recv = working_recv  # the interface came back: the next valid frame says so
    with can.Bus(interface=link.params.interface, channel=link.params.channel) as vehicle:
        frame = RoverCanCodec().encode(FrameKind.WHEEL_FEEDBACK, {"Left": 0.0, "Right": 0.0}, 0)
        vehicle.send(as_message(frame))
        assert wait_until(lambda: link.problem() == "")


def test_a_healthy_link_has_no_problem_and_a_closed_one_says_so(bus_params) -> None:
    link = CanLink(bus_params)
    with link:
        assert link.problem() == "" and link.health().healthy
    assert link.problem() == "not open" and not link.health().healthy


def test_an_out_of_protocol_setpoint_is_replaced_by_zero_and_counted(link, node) -> None:
    link.send(WheelSpeeds(math.nan, 400.0))
    assert node.wait_for_setpoints(1, TIMEOUT_S)
    assert node.last_setpoint == WheelSpeeds(0.0, 0.0)
    assert link.health().send_errors == 1


def test_the_link_sends_wheel_speeds_only_and_only_while_open(bus_params) -> None:
    link = CanLink(bus_params)
    with pytest.raises(LinkError, match="not open"):
        link.send(WheelSpeeds(0.0, 0.0))
    with link, pytest.raises(LinkError, match="sends WheelSpeeds, not Twist"):
        link.send(Twist(1.0, 0.0))
    link.close()  # idempotent
    assert not link.health().is_open


def test_a_vehicle_faster_than_the_protocol_is_refused_at_start() -> None:
    with pytest.raises(ConfigError, match="carries at most 300 rad/s"):
        CanLink(CanLinkParams(), LinkSetup(max_wheel_speed_radps=400.0))


def test_configured_ids_are_used_by_both_ends(bus_params) -> None:
    params = replace(bus_params, ids=replace(bus_params.ids, base_id=0x400))
    rover = SimulatedRover(PlantParams(), Pose2D(1.0, 0.0, 0.0, 0.0))
    with CanLink(params) as link, CanSimNode(rover, params) as node:
        node.publish_pose()
        assert link.wait_for_pose(-math.inf, TIMEOUT_S).pose.t == pytest.approx(1.0)


def _kernel_has_socketcan() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return True


def test_a_socketcan_bus_fails_as_this_kernel_says() -> None:
    """For real, on this machine: without SocketCAN in the kernel the error is permanent and
    says how to load it (issue 27: it was retried for 30 s); with it, a channel that does
    not exist (a USB adapter not plugged in yet) is a LinkError, waited for."""
    link = CanLink(CanLinkParams(interface="socketcan", channel="no-such-can9"))
    if _kernel_has_socketcan():
        with pytest.raises(LinkError, match="cannot open CAN bus"):
            link.open()
    else:
        with pytest.raises(HostError, match=r"this kernel has no SocketCAN.*sudo modprobe can_raw"):
            link.open()


@pytest.mark.parametrize(
    ("error", "raised"),
    [
        (OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"), HostError),
        (OSError(errno.ENODEV, "No such device"), LinkError),
        (can.CanInitializationError("adapter not found"), LinkError),
    ],
)
def test_only_a_kernel_without_socketcan_is_a_permanent_error(monkeypatch, error, raised) -> None:
    def fail(**kwargs):
        raise error

    monkeypatch.setattr(can, "Bus", fail)
    with pytest.raises(raised) as caught:
        CanLink(CanLinkParams(interface="socketcan", channel="can0")).open()
    assert type(caught.value) is raised  # HostError is not a LinkError: never retried


def test_an_interface_python_can_does_not_know_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="interface 'no-such-interface' is not one python-can"):
        CanLink(CanLinkParams(interface="no-such-interface", channel="x")).open()


def test_the_registry_builds_links_by_kind(bus_params) -> None:
    assert "can" in LINK_KINDS and link_class("can") is CanLink
    link = make_link("can", bus_params)
    assert isinstance(link, CanLink) and not link.health().is_open
    with pytest.raises(LinkError, match="unknown link kind 'carrier-pigeon'"):
        link_class("carrier-pigeon")


def test_the_node_publishes_pose_feedback_and_status_at_their_rates(link, node, wait_until) -> None:
    # 0.1 s of plant time in 1 ms steps, both ends of it included: pose at 100 Hz (11),
    # feedback at 50 Hz (6), status at 10 Hz (2)
    for _ in range(100):
        node.advance(0.001)
        node.publish_due()
    assert wait_until(lambda: link.health().poses_received == 11)
    assert wait_until(lambda: link.health().frames_received == 11 * 2 + 6 + 2)
    assert link.health().vehicle_state == "READY"


def test_an_empty_interface_and_channel_come_from_python_can_config(monkeypatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-the-environment")
    explicit = CanLinkParams(interface="virtual", channel="from-the-environment")
    rover = SimulatedRover(PlantParams(), Pose2D(3.0, 0.0, 0.0, 0.0))
    with (
        CanLink(CanLinkParams(interface="", channel="")) as link,
        CanSimNode(rover, explicit) as node,
    ):
        node.publish_pose()
        assert link.wait_for_pose(-math.inf, TIMEOUT_S).pose.t == pytest.approx(3.0)


# --- the MeasTime unwrap and the wheel-feedback check, on a clock the test holds -------


def test_the_unwrap_follows_the_time_predicted_from_the_last_accepted_pose() -> None:
    unwrap = _TimeUnwrapper()
    assert unwrap.seconds(1_000_000, local_s=5.0) == 1.0  # nothing accepted yet: as it is
    unwrap.accepted(0.0, local_s=0.0)
    assert unwrap.seconds(2_200_000_000, local_s=2200.0) == 2200.0  # 36.7 min on: no wrap
    unwrap.accepted(4294.0, local_s=100.0)  # just before the 4294.967296 s wrap
    assert unwrap.seconds(32_704, local_s=101.0) == pytest.approx(4295.0)  # after it
    assert unwrap.seconds(4_294_000_000, local_s=100.1) == pytest.approx(4294.0)  # before it


def _feedback_link(channel: str, now: list[float]):
    params = CanLinkParams(interface="virtual", channel=channel)
    link = CanLink(params, LinkSetup(clock=lambda: now[0], receive="poll"))
    link.open()
    return link


@pytest.mark.parametrize(
    ("measured", "times", "impersonated"),
    [
        # setpoint 10 rad/s: tolerance 3 + 0.3 × 10 = 6 rad/s
        ((16.0, 10.0), (0.0, 0.25, 0.5, 0.75), False),  # at the edge: no contradiction
        ((16.1, 10.0), (0.0, 0.25, 0.5), True),  # beyond it for exactly the 0.5 s window
        ((16.1, 10.0), (0.0, 0.25, 0.49), False),  # ... not quite long enough
        ((10.0, 3.9), (0.0, 0.25, 0.5), True),  # either wheel
    ],
)
def test_wheel_feedback_against_the_setpoint(measured, times, impersonated) -> None:
    channel = f"feedback-{measured}-{times[-1]}"
    now = [0.0]
    link = _feedback_link(channel, now)
    vehicle = can.Bus(interface="virtual", channel=channel)
    codec = RoverCanCodec()
    try:
        link.send(WheelSpeeds(10.0, 10.0))
        for counter, t in enumerate(times):
            now[0] = t
            signals = {"Left": measured[0], "Right": measured[1]}
            vehicle.send(as_message(codec.encode(FrameKind.WHEEL_FEEDBACK, signals, counter)))
            link.poll()
        said = link.disobedience()
    finally:
        vehicle.shutdown()
        link.close()
    if impersonated:
        assert said.startswith("impersonation: wheels at (") and "for 0.5 s" in said
        assert link.health().rejected["impersonation"] == 1
    else:
        assert said == ""


def test_a_rebased_pose_stream_is_followed_and_counted() -> None:
    channel = "rebase-counted"
    now = [0.0]
    link = _feedback_link(channel, now)
    link.pose_gate = PoseGate()
    vehicle = can.Bus(interface="virtual", channel=channel)
    codec = RoverCanCodec()

    def pose(counter: int, t: float, x: float) -> None:
        now[0] = t
        for kind, signals in (
            (FrameKind.POSE_POSITION, {"X": x, "Y": 0.0}),
            (FrameKind.POSE_HEADING, {"Heading": 0.0, "MeasTime": round(t * 1e6)}),
        ):
            vehicle.send(as_message(codec.encode(kind, signals, counter)))
        link.poll()

    try:
        pose(0, 1.0, 0.0)
        for k in range(1, 6):  # the EKF re-based 500 m away: 5 poses over 0.5 s
            pose(k, 1.0 + 0.125 * k, 500.0)
        health = link.health()
    finally:
        vehicle.shutdown()
        link.close()
    assert health.rejected == {"teleport": 4} and health.rebased == 1
    assert link.latest_pose().pose.x == pytest.approx(500.0)


def test_the_vehicle_status_lost_for_longer_than_its_timeout_makes_the_link_unhealthy() -> None:
    channel = "status-lost"
    now = [0.0]
    link = _feedback_link(channel, now)
    vehicle = can.Bus(interface="virtual", channel=channel)
    codec = RoverCanCodec()
    flags = {"SetpointTimeout": 0, "WheelLimit": 0, "MotorFault": 0, "EmergencyStop": 0}
    try:
        status = {"State": 1, "LocalisationLost": 0, **flags}
        now[0] = 10.0
        vehicle.send(as_message(codec.encode(FrameKind.VEHICLE_STATUS, status, 0)))
        link.poll()
        now[0] = 10.9
        before_the_timeout = link.problem()
        now[0] = 11.5  # [link.can] status_timeout_s is 1 s
        after_the_timeout = link.problem()
    finally:
        vehicle.shutdown()
        link.close()
    assert before_the_timeout == "" and after_the_timeout == "vehicle status lost (1.5 s old)"


def test_a_pose_frame_that_sat_in_a_queue_carries_its_delay_from_measure_time() -> None:
    channel = "queued-poses"
    now = [0.0]
    link = _feedback_link(channel, now)
    link.pose_gate = PoseGate()
    vehicle = can.Bus(interface="virtual", channel=channel)
    codec = RoverCanCodec()
    samples = []
    try:
        # 40 Hz of MeasTime; the frames reach the driver 1, 1, 31, 1 and 16 ms after it
        for counter, late_s in enumerate((0.001, 0.001, 0.031, 0.001, 0.016)):
            t = 5.0 + 0.025 * counter
            now[0] = t + late_s
            for kind, signals in (
                (FrameKind.POSE_POSITION, {"X": 0.0, "Y": 0.0}),
                (FrameKind.POSE_HEADING, {"Heading": 0.0, "MeasTime": round(t * 1e6)}),
            ):
                vehicle.send(as_message(codec.encode(kind, signals, counter)))
            link.poll()
            samples.append(link.latest_pose())
    finally:
        vehicle.shutdown()
        link.close()
    # the delay past the fastest delivery, within the gate's 1 ms/s creep of its offset
    delays = [s.delay_s for s in samples]
    assert delays == pytest.approx([0.0, 0.0, 0.030, 0.0, 0.015], abs=1e-4)
    # the measurement time on the local clock: received less the delay, on a 25 ms grid
    measured = [s.measured_s - samples[0].measured_s for s in samples]
    assert measured == pytest.approx([0.0, 0.025, 0.050, 0.075, 0.100], abs=1e-4)


def test_as_the_pose_link_it_hears_only_its_ids_sends_nothing_and_judges_no_feedback(
    bus_params: CanLinkParams, raw_bus
) -> None:
    # wheels on ODrive share the bus: their heartbeat (node 0, 0x001) is not this link's
    # to count; the pose node's wheels turn at 5 rad/s while this link commanded nothing,
    # which for the link that drives them would be someone else driving (impersonation)
    params = replace(bus_params, feedback_window_s=0.01)
    rover = SimulatedRover(PlantParams(), Pose2D(1.0, 2.0, 3.0, 0.5))
    rover.command(WheelSpeeds(5.0, 5.0))
    rover.advance(0.5)
    with (
        CanLink(params, LinkSetup(role="pose")) as link,
        CanSimNode(rover, params, drives_plant=False) as node,
    ):
        for _ in range(3):
            raw_bus.send(can.Message(arbitration_id=0x001, data=bytes(8), is_extended_id=False))
            node.publish_feedback()
            node.publish_pose()
        link.wait_for_pose(-math.inf, TIMEOUT_S)
        link.send_status(DriverState.TRACKING)
        with pytest.raises(LinkError, match="pose source only"):
            link.send(WheelSpeeds(0.0, 0.0))
        deadline = time.monotonic() + TIMEOUT_S
        while link.latest_wheel_feedback() is None or link.health().frames_received < 9:
            assert time.monotonic() < deadline, link.health()
            time.sleep(0.01)
        health = link.health()
        assert health.frames_received == 9 and health.frames_rejected == 0  # 3 × 3 own
        assert health.frames_sent == 0 and link.disobedience() == ""
        assert link.latest_wheel_feedback().left == pytest.approx(5.0, abs=0.05)
