"""Serial links without hardware, over a pseudo-terminal pair (the ``pty_pair`` fixture;
pyserial underneath): MAVLink on a serial port (docs/mavlink.md's real-autopilot path) and
python-can's serial and slcan interfaces."""

import math
import os
import select
import time

import pytest
import serial
from pymavlink import mavutil
from rover_driver.app.config import check_link, load_config
from rover_driver.errors import LinkError
from rover_driver.links.base import LinkSetup
from rover_driver.links.can import CanLinkParams
from rover_driver.links.can_link import CanLink
from rover_driver.links.mavlink import MavlinkLinkParams
from rover_driver.links.mavlink_link import MavlinkLink
from rover_driver.types import Pose2D, Twist, WheelSpeeds
from sim_bridge.can_node import CanSimNode
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.runner import RealTimeRunner

TIMEOUT_S = 5.0

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")


def test_mavlink_over_a_serial_port_arms_streams_and_takes_setpoints(pty_pair) -> None:
    driver_port, vehicle_port = pty_pair
    rover = SimulatedRover(PlantParams(), Pose2D(0.0, 2.0, -1.0, 0.5))
    vehicle = MavlinkSimVehicle(rover, vehicle_port, MavlinkVehicleParams(boot_time_s=0.0))
    params = MavlinkLinkParams(
        connect=driver_port, baud=115200, pose_rate_hz=20, set_guided=True, arm=True
    )
    with vehicle, RealTimeRunner(vehicle), MavlinkLink(params) as link:
        link.wait_until_ready(TIMEOUT_S)
        sample = link.wait_for_pose(-math.inf, TIMEOUT_S)
        assert (sample.pose.x, sample.pose.y) == pytest.approx((2.0, -1.0), abs=1e-3)
        assert link.vehicle_mode() == ("GUIDED", True)
        for _ in range(5):
            link.send(Twist(0.5, 0.1))
            time.sleep(0.05)
        assert vehicle.wait_for_setpoints(5, TIMEOUT_S)
        assert vehicle.last_command == Twist(0.5, pytest.approx(0.1))


def test_a_serial_device_passes_the_config_check_whether_it_is_there_yet_or_not(
    pty_pair, tmp_path
) -> None:
    """Issue 27: a missing device was a config error (exit 1), so the systemd unit never
    retried an autopilot on USB that enumerated after the service started."""
    port, _ = pty_pair
    for connect in (port, str(tmp_path / "ttyACM0")):
        config = load_config(None, ["link.kind=mavlink", f'link.mavlink.connect="{connect}"'])
        check_link(config)


def test_a_serial_autopilot_that_enumerates_later_is_waited_for(pty_pair, tmp_path) -> None:
    """Opening a device that is not there yet is a LinkError (the service retries it each
    second, as it does a network peer that is not up yet) saying what it waits for; once
    the device appears (udev's /dev/serial/by-id/ link, here a symlink to a pty) the same
    link opens and talks to the vehicle."""
    driver_port, vehicle_port = pty_pair
    device = tmp_path / "usb-ArduPilot_fmuv3-if00"
    params = MavlinkLinkParams(connect=str(device), baud=115200, pose_rate_hz=20)
    link = MavlinkLink(params)
    with pytest.raises(LinkError, match=rf"serial device {device} does not exist \(yet\)"):
        link.open()
    device.symlink_to(driver_port)  # the autopilot is plugged in
    rover = SimulatedRover(PlantParams(), Pose2D(0.0, 1.5, 0.5, 0.0))
    vehicle = MavlinkSimVehicle(rover, vehicle_port, MavlinkVehicleParams(boot_time_s=0.0))
    with vehicle, RealTimeRunner(vehicle), link:
        link.wait_until_ready(TIMEOUT_S)
        sample = link.wait_for_pose(-math.inf, TIMEOUT_S)
        assert (sample.pose.x, sample.pose.y) == pytest.approx((1.5, 0.5), abs=1e-3)


def test_can_over_python_cans_serial_interface_carries_poses_and_setpoints(pty_pair) -> None:
    driver_port, vehicle_port = pty_pair
    driver = CanLinkParams(interface="serial", channel=driver_port)
    vehicle = CanLinkParams(interface="serial", channel=vehicle_port)
    rover = SimulatedRover(PlantParams(), Pose2D(7.5, 1.0, 2.0, 0.25))
    with CanLink(driver, LinkSetup()) as link, CanSimNode(rover, vehicle) as node:
        node.publish_pose()
        sample = link.wait_for_pose(-math.inf, TIMEOUT_S)
        assert sample.pose.t == pytest.approx(7.5) and sample.pose.x == pytest.approx(1.0)
        link.send(WheelSpeeds(3.0, 4.0))
        assert node.wait_for_setpoints(1, TIMEOUT_S)
        assert node.last_setpoint == WheelSpeeds(3.0, 4.0)


def test_the_slcan_interface_opens_a_serial_port_and_writes_its_ascii_frames(pty_pair) -> None:
    driver_port, adapter_port = pty_pair
    fd = os.open(adapter_port, os.O_RDWR | os.O_NOCTTY)
    try:
        with CanLink(CanLinkParams(interface="slcan", channel=driver_port), LinkSetup()) as link:
            deadline, written = time.monotonic() + TIMEOUT_S, b""
            while b"t1208" not in written and time.monotonic() < deadline:
                # sent again each round, as the service does each period: the link gives a
                # send 2 ms, which a stalled VM's pty forwarder can miss (a counted failure)
                link.send(WheelSpeeds(0.0, 0.0))
                if select.select([fd], [], [], 0.05)[0]:  # never block past the deadline
                    written += os.read(fd, 4096)
        # slcan: open the channel ("O\r"), then "t" + 3-digit id + length + data per frame
        assert b"O\r" in written and b"t1208" in written
    finally:
        os.close(fd)


def test_a_serial_device_this_user_may_not_open_says_which_group_to_join(
    monkeypatch, tmp_path
) -> None:
    """pyserial's own error for a device without permission (tests run as root here, who
    may open anything: the error is pyserial's exception, raised as it raises it)."""
    device = tmp_path / "ttyACM0"
    device.touch()

    def refuse(connect, **kwargs):
        raise serial.SerialException(13, f"could not open port {connect}: Permission denied")

    monkeypatch.setattr(mavutil, "mavlink_connection", refuse)
    link = MavlinkLink(MavlinkLinkParams(connect=str(device)))
    with pytest.raises(LinkError, match=r"Permission denied — .*sudo usermod -aG dialout"):
        link.open()
