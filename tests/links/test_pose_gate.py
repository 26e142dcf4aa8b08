"""Pose plausibility: time going backwards or jumping, and teleports, are rejected."""

import math

from rover_driver.links.pose_gate import PoseGate
from rover_driver.types import Pose2D


def _gate() -> PoseGate:
    return PoseGate(max_speed_mps=2.0, max_yaw_rate_radps=3.0, max_time_jump_s=1.0)


def test_a_plausible_track_passes() -> None:
    gate = _gate()
    poses = [Pose2D(0.1 * k, 0.15 * k, 0.0, 0.2 * k) for k in range(20)]  # 1.5 m/s, 2 rad/s
    assert [gate.check(p, p.t) for p in poses] == [None] * 20


def test_time_going_backwards_is_rejected_without_moving_the_reference() -> None:
    gate = _gate()
    assert gate.check(Pose2D(1.0, 0.0, 0.0, 0.0), 1.0) is None
    assert gate.check(Pose2D(0.5, 0.0, 0.0, 0.0), 1.1) == "time_backwards"
    assert gate.check(Pose2D(1.1, 0.1, 0.0, 0.0), 1.1) is None


def test_a_clock_jump_is_rejected_once_then_followed() -> None:
    gate = _gate()
    assert gate.check(Pose2D(1.0, 0.0, 0.0, 0.0), 1.0) is None
    # 0.1 s later locally, the vehicle says 10 s later: its clock jumped (rebooted?)
    assert gate.check(Pose2D(11.0, 0.0, 0.0, 0.0), 1.1) == "time_jump"
    assert gate.check(Pose2D(11.1, 0.1, 0.0, 0.0), 1.2) is None  # consistent: re-based


def test_a_single_far_future_packet_cannot_lock_the_vehicle_out() -> None:
    gate = _gate()
    assert gate.check(Pose2D(1.0, 0.0, 0.0, 0.0), 1.0) is None
    assert gate.check(Pose2D(4308.5, 7.0, 3.0, 0.0), 1.05) == "time_jump"  # a forged sample
    assert gate.check(Pose2D(1.1, 0.1, 0.0, 0.0), 1.1) is None  # the real vehicle goes on
    assert gate.check(Pose2D(1.2, 0.2, 0.0, 0.0), 1.2) is None


def test_a_long_outage_is_not_a_clock_jump() -> None:
    gate = _gate()
    assert gate.check(Pose2D(1.0, 0.0, 0.0, 0.0), 1.0) is None
    assert gate.check(Pose2D(31.0, 1.0, 0.0, 0.0), 31.0) is None  # 30 s of silence, both clocks


def test_a_teleport_is_rejected_and_a_single_glitch_costs_one_pose() -> None:
    gate = _gate()
    assert gate.check(Pose2D(0.0, 0.0, 0.0, 0.0), 0.0) is None
    assert gate.check(Pose2D(0.1, 50.0, 0.0, 0.0), 0.1) == "teleport"  # 500 m/s
    assert gate.check(Pose2D(0.2, 0.2, 0.0, 0.0), 0.2) is None  # plausible from before it


def test_a_real_position_reset_is_followed_after_one_pose() -> None:
    gate = _gate()
    assert gate.check(Pose2D(0.0, 0.0, 0.0, 0.0), 0.0) is None
    assert gate.check(Pose2D(0.1, 50.0, 0.0, 0.0), 0.1) == "teleport"  # the EKF re-based
    assert gate.check(Pose2D(0.2, 50.1, 0.0, 0.0), 0.2) is None


def test_turning_faster_than_possible_is_a_teleport() -> None:
    gate = _gate()
    assert gate.check(Pose2D(0.0, 0.0, 0.0, 0.0), 0.0) is None
    assert gate.check(Pose2D(0.1, 0.0, 0.0, math.pi), 0.1) == "teleport"


def test_non_finite_poses_are_rejected() -> None:
    assert _gate().check(Pose2D(0.0, math.nan, 0.0, 0.0), 0.0) == "non_finite"
