"""Pose plausibility: the sender's time anchored to the local clock; time going backwards,
teleports and forged timestamps rejected; a real re-base followed only after a consistent
track of poses."""

import math

import pytest
from rover_driver.links.pose_gate import REBASED, PoseGate, PoseGateParams
from rover_driver.types import Pose2D

# 2 m/s, 3 rad/s, 0.25 s skew, 1 ms/s drift; a re-base needs 5 poses over 0.5 s
PARAMS = PoseGateParams(max_speed_mps=2.0, max_yaw_rate_radps=3.0)


def _gate() -> PoseGate:
    return PoseGate(PARAMS)


def _still(t: float, x: float = 0.0) -> Pose2D:
    return Pose2D(t, x, 0.0, 0.0)


def test_a_plausible_track_passes() -> None:
    gate = _gate()
    poses = [Pose2D(0.1 * k, 0.15 * k, 0.0, 0.2 * k) for k in range(20)]  # 1.5 m/s, 2 rad/s
    assert [gate.check(p, p.t) for p in poses] == [None] * 20


def test_a_vehicle_clock_with_any_offset_and_a_jittery_latency_passes() -> None:
    gate = _gate()
    # the vehicle's clock is 1000 s behind ours; latency jitters between 2 and 60 ms
    latencies = [0.010, 0.002, 0.060, 0.030, 0.005, 0.045]
    verdicts = [
        gate.check(_still(0.1 * k), 1000.0 + 0.1 * k + lat) for k, lat in enumerate(latencies)
    ]
    assert verdicts == [None] * len(latencies)


def test_time_going_backwards_is_rejected_without_moving_the_reference() -> None:
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    assert gate.check(_still(0.9), 1.1) == "time_backwards"  # 0.2 s skew: within the bound
    assert gate.check(Pose2D(1.1, 0.1, 0.0, 0.0), 1.1) is None


def test_a_timestamp_five_seconds_ahead_is_clock_skew_not_a_licence_to_move_100_m() -> None:
    """Before: +5 s on the timestamp allowed a 100 m jump (20 m/s × 5 s)."""
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    assert gate.check(Pose2D(6.0, 100.0, 0.0, 0.0), 1.01) == "clock_skew"
    assert gate.check(_still(1.02, 0.01), 1.02) is None  # the genuine stream goes on


def test_chained_forged_poses_never_move_the_reference() -> None:
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    # each forged pose is plausible from the one before it, 1 s ahead of our clock each
    forged = [
        gate.check(Pose2D(2.0 + 0.01 * k, 0.02 * k, 0.0, 0.0), 1.0 + 0.01 * k) for k in range(1, 4)
    ]
    assert forged == ["clock_skew"] * 3
    assert gate.check(_still(1.04), 1.04) is None


def test_two_consecutive_forged_poses_anywhere_are_rejected_and_counted() -> None:
    """Before: two consecutive forged poses (even at 3e38 m) passed as a re-base, uncounted."""
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    assert gate.check(_still(1.01, 3e38), 1.01) == "teleport"
    assert gate.check(_still(1.02, 3e38), 1.02) == "teleport"
    assert gate.check(_still(1.03, 0.01), 1.03) is None


def test_a_real_position_reset_is_followed_after_five_consistent_poses_over_half_a_second() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    # the EKF re-based 50 m away; poses every 0.125 s: the fifth, at 0.5 s, re-bases
    verdicts = [gate.check(_still(0.125 * k, 50.0), 0.125 * k) for k in range(1, 6)]
    assert verdicts == ["teleport"] * 4 + [REBASED]
    assert gate.check(_still(0.75, 50.1), 0.75) is None


def test_a_vehicle_reboot_resets_its_clock_and_is_followed_after_the_rebase() -> None:
    gate = _gate()
    assert gate.check(_still(3000.0), 10.0) is None
    verdicts = [gate.check(_still(0.2 * k), 10.0 + 0.2 * k) for k in range(1, 6)]  # 0.2..1.0
    assert verdicts == ["clock_skew"] * 4 + [REBASED]
    assert gate.check(_still(1.2), 11.2) is None


def test_a_forger_interleaved_with_the_genuine_stream_never_builds_a_rebase() -> None:
    gate = _gate()
    verdicts = []
    for k in range(200):  # 2 s at 100 Hz, a consistent forged track 10 m away in between
        t = 0.01 * k
        verdicts.append(gate.check(_still(t), t))
        verdicts.append(gate.check(_still(t, 10.0), t + 0.001))
    assert verdicts[::2] == [None] * 200
    assert set(verdicts[1::2]) == {"teleport"}


def test_the_learned_offset_follows_a_drifting_clock_at_the_drift_rate() -> None:
    gate = _gate()
    # our clock gains 500 ppm on the vehicle's: after 1000 s the offset grew by 0.5 s
    verdicts = [gate.check(_still(10.0 * k), 10.0 * k * 1.0005) for k in range(101)]
    assert verdicts == [None] * 101


def test_a_long_outage_is_not_a_clock_jump() -> None:
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    assert gate.check(_still(31.0, 1.0), 31.0) is None  # 30 s of silence, both clocks


def test_a_teleport_is_rejected_and_a_single_glitch_costs_one_pose() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    assert gate.check(_still(0.1, 50.0), 0.1) == "teleport"  # 500 m/s
    assert gate.check(_still(0.2, 0.2), 0.2) is None  # plausible from before it


def test_turning_faster_than_possible_is_a_teleport() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    assert gate.check(Pose2D(0.1, 0.0, 0.0, math.pi), 0.1) == "teleport"


def test_non_finite_poses_and_receive_times_are_rejected() -> None:
    assert _gate().check(Pose2D(0.0, math.nan, 0.0, 0.0), 0.0) == "non_finite"
    assert _gate().check(_still(math.inf), 0.0) == "non_finite"


def test_a_teleport_sideways_is_a_teleport_too() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    assert gate.check(Pose2D(0.1, 0.0, 50.0, 0.0), 0.1) == "teleport"


def test_the_skew_allowance_grows_with_the_time_since_the_last_pose_not_the_clock_reading() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 1000.0) is None
    # 10 ms later a pose 0.26 s late: more than 0.25 s + 1 ms/s × 0.01 s
    assert gate.check(_still(0.01), 1000.27) == "clock_skew"


def test_the_learned_offset_creeps_up_no_faster_than_the_drift_rate() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 1000.0) is None
    # the latency grows 0.1 s per 0.1 s: within the skew at first, then past it, because the
    # offset may follow only at 1 ms/s (the poses would be fine from each other)
    verdicts = [gate.check(_still(0.1 * k), 1000.0 + 0.2 * k) for k in range(1, 5)]
    assert verdicts == [None, None, "clock_skew", "clock_skew"]


def test_after_a_rebase_the_next_pose_is_judged_from_the_newest_pose_of_the_track() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    verdicts = [gate.check(_still(0.125 * k, 50.0), 0.125 * k) for k in range(1, 6)]
    assert verdicts[-1] == REBASED  # the newest pose of the track was at 0.625 s
    assert gate.check(_still(0.6, 50.0), 0.7) == "time_backwards"


def test_a_clock_drifting_fast_is_followed_by_the_windowed_minimum() -> None:
    gate = _gate()
    # poses at 100 Hz, the local clock 5 % fast (far beyond any real clock): the offset
    # grows 0.5 ms a pose; the learned one, the smallest of the last 2 s, trails it by the
    # 190 poses (1.995 s) the window holds: 0.095 s, within the 0.25 s bound
    verdicts = [gate.check(_still(0.01 * k), 0.01 * k * 1.05) for k in range(600)]
    assert verdicts == [None] * 600
    assert gate.delay_s == pytest.approx(0.095, abs=1e-9)


def test_a_chain_of_poses_each_just_under_the_bound_ahead_cannot_add_up() -> None:
    """Before: the learned offset followed each forged pose down at once, so poses each
    0.24 s further ahead than the last were all accepted: 50 put the clock 12 s ahead."""
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    ahead = []
    for k in range(1, 51):  # 50 Hz, each stamped 0.24 s further ahead of our clock
        local = 0.02 * k
        if gate.check(_still(local + 0.24 * k), local) is None:
            ahead.append(gate.offset_s)
    # the first is within the bound (and accepted); the learned offset may not drop below
    # 0.25 s under where it was (less 1 ms/s), so every later one is clock_skew
    assert ahead == [pytest.approx(-0.24)]


def test_one_forged_stamp_ages_the_poses_after_it_for_the_window_not_for_minutes() -> None:
    """Before: one pose stamped 0.24 s ahead set the learned offset, which came back only
    at the drift rate: every genuine pose looked 0.24 s old for four minutes."""
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    assert gate.check(_still(0.26), 0.02) is None  # stamped 0.24 s ahead: within the bound
    delays = {}
    for k in range(2, 200):  # the genuine stream, on time, at 50 Hz, for 4 s
        verdict = gate.check(_still(0.02 * k), 0.02 * k)
        assert verdict == ("time_backwards" if k < 13 else None), k  # 13: 0.26 s, not before
        delays[k] = gate.delay_s
    # 0.24 s old while the forged pose is in the 2 s window, on time after it
    assert delays[20] == pytest.approx(0.24, abs=1e-9)
    assert delays[101] == pytest.approx(0.24, abs=1e-9)  # local 2.02 s: its last instant
    assert all(delays[k] == pytest.approx(0.0, abs=1e-9) for k in range(102, 200))


def test_after_a_silence_the_skew_allowance_has_grown_by_the_drift_bound() -> None:
    gate = _gate()
    assert gate.check(_still(0.0), 0.0) is None
    # 100 s without a pose: the clocks may have drifted 0.1 s apart, so 0.3 s is allowed
    assert gate.check(_still(100.0), 100.3) is None


def test_a_late_delivery_is_measured_against_the_fastest_one_seen() -> None:
    gate = _gate()
    # the vehicle's clock 1000 s behind ours; deliveries 10, 2, 60, 30, 5 and 45 ms after
    # the measurement: each delay counts from the fastest delivery seen up to that pose
    latencies = [0.010, 0.002, 0.060, 0.030, 0.005, 0.045]
    delays = []
    for k, lat in enumerate(latencies):
        assert gate.check(_still(0.1 * k), 1000.0 + 0.1 * k + lat) is None
        delays.append(gate.delay_s)
    # the first pose sets the offset (0); the second is 8 ms faster (0); then 2 ms is the
    # fastest of the window: 58, 28, 3 and 43 ms late
    assert delays == pytest.approx([0.0, 0.0, 0.058, 0.028, 0.003, 0.043], abs=1e-9)


def test_a_forged_timestamp_can_age_a_pose_by_at_most_the_skew_bound() -> None:
    gate = _gate()
    assert gate.check(_still(1.0), 1.0) is None
    # claims to have been measured 0.2 s before it arrived: within the 0.25 s bound, aged
    assert gate.check(_still(1.01), 1.21) is None
    assert gate.delay_s == pytest.approx(0.2)
    # 0.3 s: rejected, and the accepted delay stays what it was
    assert gate.check(_still(1.02), 1.32) == "clock_skew"
    assert gate.delay_s == pytest.approx(0.2)


def test_no_pose_yet_has_no_delay() -> None:
    assert _gate().delay_s == 0.0
