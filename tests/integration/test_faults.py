"""Faults injected by the simulated rover, and the service surviving them (lock-step CAN)."""

import itertools
import threading

import can
import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.service import ExitReason
from rover_driver.types import DriverState

_channels = itertools.count()


def _run(*extra: str):
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=6",
            "recording.enabled=false",
            f'link.can.channel="faults-{next(_channels)}"',
            *extra,
        ],
    )
    sent = []
    with build_stack(config) as stack:
        link = stack.service.link
        send = link.send

        def spy(command):
            sent.append(command)
            send(command)

        link.send = spy
        result = stack.service.run()
        node, health = stack.node, link.health()
    return result, node, health, sent, config


def _failsafe_reasons(result) -> list[str]:
    return [reason for _, state, reason in result.transitions if state is DriverState.FAILSAFE]


def _within_limits(sent, vehicle) -> bool:
    w = vehicle.max_wheel_speed_radps
    return all(abs(c.left) <= w and abs(c.right) <= w for c in sent)


def test_a_dead_bus_stops_the_rover() -> None:
    result, node, _, sent, config = _run(
        "simulator.can.faults.silent_from_s=2.0", "service.pose_wait_timeout_s=1.0"
    )
    assert _failsafe_reasons(result)[0].startswith("pose 0.2")
    assert result.reason is ExitReason.FAILSAFE_STOP  # the bus never came back
    assert node.faults_injected["silent"] > 0
    assert _within_limits(sent, config.vehicle)


def test_losing_the_vehicle_status_is_a_failsafe() -> None:
    result, _, _, _, _ = _run(
        "simulator.can.faults.status_stop_s=2.0", "service.pose_wait_timeout_s=1.0"
    )
    assert _failsafe_reasons(result)[0].startswith("link unhealthy: vehicle status lost")


def test_corrupted_frames_are_counted_and_the_rover_keeps_tracking() -> None:
    result, node, health, sent, config = _run(
        "simulator.can.faults.corrupt_probability=0.05", "service.pose_timeout_s=0.2"
    )
    assert node.faults_injected["corrupt"] > 50
    assert health.rejected.get("bad_checksum", 0) >= 0.8 * node.faults_injected["corrupt"]
    assert result.reason is ExitReason.FINISHED
    assert _within_limits(sent, config.vehicle)
    clean, _, _, _, _ = _run()
    faulty_error = result.tracking.summary().final_error_m
    assert faulty_error == pytest.approx(clean.tracking.summary().final_error_m, rel=0.1)


def test_a_pose_dropout_from_config_is_a_failsafe_then_a_resume() -> None:
    result, node, _, _, _ = _run(
        "simulator.can.faults.pose_dropout_start_s=2.0", "simulator.can.faults.pose_dropout_s=0.5"
    )
    states = [state for _, state, _ in result.transitions]
    assert states.count(DriverState.FAILSAFE) == 1 and result.reason is ExitReason.FINISHED
    assert node.faults_injected["pose_dropped"] == pytest.approx(25, abs=1)  # 0.5 s at 50 Hz


def test_a_bus_that_goes_away_is_reopened_with_backoff_and_the_run_resumes() -> None:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            "service.rate_hz=50",
            "trajectory.duration_s=4",
            "recording.enabled=false",
            "service.pose_timeout_s=0.5",
            "service.reconnect_after_s=0.5",
            f'link.can.channel="faults-{next(_channels)}"',
        ],
    )
    with build_stack(config) as stack:
        link = stack.service.link

        def break_the_bus() -> None:
            def dead(timeout=None):
                raise can.CanOperationError("the interface went away")

            link._bus._bus.recv = dead  # the python-can bus: what it raises when the socket dies

        threading.Timer(1.0, break_the_bus).start()
        result = stack.service.run()
    states = [state for _, state, _ in result.transitions]
    reasons = [reason for _, state, reason in result.transitions if state is DriverState.FAILSAFE]
    assert DriverState.FAILSAFE in states and result.reason is ExitReason.FINISHED
    assert reasons[0].startswith("link unhealthy: bus error: the interface went away")
    assert states[-2:] == [DriverState.TRACKING, DriverState.FINISHED]  # resumed after reopening
