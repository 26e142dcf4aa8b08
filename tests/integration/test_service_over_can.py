"""The service over the virtual CAN bus with the in-process simulated rover, lock-step."""

import itertools
import math

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.simulation import SimulationSetup, simulate
from rover_driver.app.stack import build_stack
from rover_driver.service import ExitReason, NullRecorder
from rover_driver.tracking import summarize
from rover_driver.types import DriverState

_channels = itertools.count()
LOCKSTEP = [
    "simulator.in_process=true",
    "service.clock=lockstep",
    "service.rate_hz=100",
    "trajectory.duration_s=20",
    "vehicle.max_speed_mps=2.0",
    "vehicle.max_wheel_speed_radps=30",
    "simulator.plant.max_wheel_speed_radps=30",
]


def _config(*extra: str):
    channel = f'link.can.channel="service-{next(_channels)}"'
    return load_config(None, [*LOCKSTEP, channel, *extra])


def test_the_service_over_virtual_can_reproduces_the_offline_figures() -> None:
    config = _config()
    with build_stack(config, keep_trace=True) as stack:
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED
    assert result.stats.overruns == 0 and result.stats.failsafes == 0
    online = result.tracking.summary()
    setup = SimulationSetup(
        stack.service.trajectory, 20.0, 100.0, config.controller, config.vehicle
    )
    offline = summarize(simulate(setup))
    assert online.rms_error_m == pytest.approx(offline.rms_error_m, rel=0.005)
    assert online.max_error_m == pytest.approx(offline.max_error_m, abs=0.002)
    assert online.final_error_m == pytest.approx(offline.final_error_m, abs=0.001)
    assert result.trace is not None and summarize(result.trace).samples == online.samples


def test_a_pose_dropout_on_the_bus_stops_the_rover_and_it_resumes() -> None:
    config = _config("service.pose_timeout_s=0.2", "trajectory.duration_s=8")
    with build_stack(config) as stack:
        stack.node.pose_dropout = (3.0, 4.0)
        result = stack.service.run()
        rover_speed_at_end = stack.node.rover.wheels
    states = [state for _, state, _ in result.transitions]
    assert states.count(DriverState.FAILSAFE) == 1
    failsafe_at = next(t for t, state, _ in result.transitions if state is DriverState.FAILSAFE)
    assert failsafe_at == pytest.approx(3.0 + 0.2, abs=0.02)
    assert result.reason is ExitReason.FINISHED  # resumed and ran the trajectory to its end
    assert rover_speed_at_end.left == pytest.approx(0.0, abs=1e-9)
    assert result.tracking.summary().duration_s == pytest.approx(8.0, abs=0.02)


def test_an_anchored_run_starts_where_the_rover_stands() -> None:
    config = _config(
        "trajectory.anchor=start_pose",
        "trajectory.name=circle",
        "trajectory.duration_s=5",
        "simulator.initial_x_m=5.0",
        "simulator.initial_y_m=3.0",
        "simulator.initial_theta_rad=1.0",
    )
    recorder = FirstReference()
    with build_stack(config, recorder=recorder) as stack:
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED
    first = recorder.first
    assert first is not None
    assert (first.x, first.y) == pytest.approx((5.0, 3.0), abs=1e-9)
    assert math.atan2(first.vy, first.vx) == pytest.approx(1.0, abs=1e-9)
    # the rover only lags while it accelerates to the circle's speed (1 m/s²): no approach leg
    assert result.tracking.summary().max_error_m < 0.15


def test_a_start_far_from_the_reference_is_refused_with_the_distance_and_the_fix() -> None:
    """Before: a rover 40 m from where the trajectory starts drove the 40 m at full speed."""
    config = _config("trajectory.name=line", "simulator.initial_x_m=40.0")
    recorder = Recorded()
    with build_stack(config, recorder=recorder) as stack:
        result = stack.service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    _, state, why = result.transitions[-1]
    assert state is DriverState.FINISHED
    assert why == (
        "the rover is 40.0 m from the trajectory's start (0.00, 0.00), more than [trajectory] "
        'max_start_distance_m = 5: drive it closer, set [trajectory] anchor = "start_pose", '
        "or raise the limit"
    )
    assert not any(row.tracked for row in recorder.rows)  # never tracked
    assert all(row.v == 0.0 and row.omega == 0.0 for row in recorder.rows)


def test_a_start_within_the_limit_tracks_and_the_limit_can_be_lifted() -> None:
    for extra in (
        ["simulator.initial_x_m=-4.0"],
        ["simulator.initial_x_m=40.0", "trajectory.max_start_distance_m=0"],
    ):
        config = _config("trajectory.name=line", "trajectory.duration_s=2", *extra)
        with build_stack(config, recorder=NullRecorder()) as stack:
            assert stack.service.run().reason is ExitReason.FINISHED, extra


class Recorded(NullRecorder):
    def __init__(self) -> None:
        self.rows = []

    def record(self, period) -> None:
        self.rows.append(period)


class FirstReference(NullRecorder):
    def __init__(self) -> None:
        self.first = None

    def record(self, period) -> None:
        if self.first is None and period.reference is not None:
            self.first = period.reference
