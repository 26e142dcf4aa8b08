"""The obedience monitor and the pose clock over MAVLink, in real time: the service (as
``rover-driver run`` builds it) against the simulated ArduPilot Rover on UDP 127.0.0.1, with
an operator who switches the mode or disarms mid-run, and a forger who stamps poses ahead.
Every run is bounded by its trajectory's duration (and the service's run-time limit)."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.control.cycle import ControlRow
from rover_driver.links.mavlink_adapter import MavlinkConnection
from rover_driver.service import ExitReason, RunResult
from rover_driver.types import DriverState, Pose2D, Twist
from sim_bridge.config import MavlinkVehicleParams
from sim_bridge.mavlink_node import MavlinkSimVehicle
from sim_bridge.plant import PlantParams, SimulatedRover
from sim_bridge.process import free_udp_port
from sim_bridge.runner import RealTimeRunner


@dataclass
class Rows:
    """A recorder that keeps the control rows and events."""

    rows: list[ControlRow] = field(default_factory=list)
    events: list[str] = field(default_factory=list)

    def record(self, row: ControlRow) -> None:
        self.rows.append(row)

    def event(self, now_s: float, text: str, level: str = "info") -> None:
        self.events.append(text)

    def plan(self, now_s, start, points) -> None:
        pass

    def vehicle(self, vehicle) -> None:
        pass

    def health(self, now_s, health) -> None:
        pass

    def close(self) -> None:
        pass


@dataclass
class Run:
    result: RunResult
    rows: list[ControlRow]
    sent: list[tuple[float, Twist]]  # (monotonic s, setpoint) as the driver sent them
    acted_at: list[float]  # monotonic s of each scripted act
    rejected: dict[str, int]  # the link's rejections at the end

    def transition(self, state: DriverState) -> tuple[float, str]:
        return next((t, why) for t, s, why in self.result.transitions if s is state)


@pytest.fixture
def drive() -> Iterator[Callable[..., Run]]:
    runners: list[RealTimeRunner] = []

    def run(
        script: Callable[[MavlinkSimVehicle, int], None],
        *overrides: str,
        duration_s: float = 5.0,
        **vehicle_params: object,
    ) -> Run:
        port = free_udp_port()
        vehicle = MavlinkSimVehicle(
            SimulatedRover(PlantParams(), Pose2D(0.0, 0.0, 0.0, 0.0)),
            f"udpout:127.0.0.1:{port}",
            MavlinkVehicleParams(boot_time_s=0.0, **vehicle_params),  # type: ignore[arg-type]
        )
        vehicle.open()
        runner = RealTimeRunner(vehicle, step_s=0.002)
        runners.append(runner)
        runner.start()
        config = load_config(
            None,
            [
                "link.kind=mavlink",
                f'link.mavlink.connect="udpin:127.0.0.1:{port}"',
                "link.mavlink.set_guided=true",
                "link.mavlink.arm=true",
                "link.mavlink.pose_rate_hz=50",
                "service.rate_hz=50",
                "trajectory.name=line",
                f"trajectory.duration_s={duration_s:g}",
                "recording.enabled=false",
                *overrides,
            ],
        )
        recorder = Rows()
        acted_at: list[float] = []
        try:
            with build_stack(config, recorder=recorder) as stack:
                service = stack.service
                sent: list[tuple[float, Twist]] = []
                send = service.link.send

                def spy(command: Twist) -> None:
                    sent.append((time.monotonic(), command))
                    send(command)

                service.link.send = spy  # type: ignore[method-assign]

                def act() -> None:  # the operator, once tracking has run for 1.5 s
                    deadline = time.monotonic() + 20.0
                    while service.state is not DriverState.TRACKING:
                        if time.monotonic() > deadline:
                            return
                        time.sleep(0.01)
                    time.sleep(1.5)
                    acted_at.append(time.monotonic())
                    script(vehicle, port)

                thread = threading.Thread(target=act, daemon=True)
                thread.start()
                result = service.run()
                rejected = dict(service.link.health().rejected)
                thread.join(5.0)
        finally:
            runner.stop()
            vehicle.close()
        return Run(result, recorder.rows, sent, acted_at, rejected)

    yield run
    for runner in runners:
        runner.stop()


def _moving(sent: list[tuple[float, Twist]], after_s: float) -> list[Twist]:
    return [c for t, c in sent if t > after_s and (c.v != 0.0 or c.omega != 0.0)]


def test_an_operator_switch_to_hold_ends_the_run_and_the_driver_sends_only_zero(drive) -> None:
    run = drive(lambda vehicle, port: vehicle.operator_switch("HOLD"))
    assert run.result.reason is ExitReason.FAILSAFE_STOP
    _, why = run.transition(DriverState.FINISHED)
    assert why == "vehicle not obeying: vehicle in HOLD, not GUIDED (resume_when_obeyed = false)"
    switched_s = run.acted_at[0]
    assert [c for t, c in run.sent if t < switched_s and c.v > 0.1]  # it was driving ...
    stopped = [t for t, c in run.sent if t > switched_s and c == Twist(0.0, 0.0)]
    assert stopped and not _moving(run.sent, stopped[0])  # ... then zero, and only zero


def test_a_disarm_mid_run_ends_the_run(drive) -> None:
    run = drive(lambda vehicle, port: vehicle.operator_switch(armed=False))
    assert run.result.reason is ExitReason.FAILSAFE_STOP
    assert run.transition(DriverState.FINISHED)[1].startswith(
        "vehicle not obeying: vehicle disarmed"
    )


def _nothing(vehicle: MavlinkSimVehicle, port: int) -> None:
    pass


#: the vehicle's poses stop at 2 s for 2 s (a failsafe); the operator switches to HOLD at
#: 2.6 s, inside it, and back to GUIDED at 3.2 s, before the poses return (simulation time)
HOLD_DURING_A_FAILSAFE = {
    "pose_dropout_start_s": 2.0,
    "pose_dropout_s": 2.0,
    "operator_mode_at_s": 2.6,
    "operator_guided_at_s": 3.2,
}


def test_an_operator_hold_during_a_failsafe_ends_the_run_though_guided_comes_back(drive) -> None:
    """Before: the obedience check only blocked the resume, so GUIDED again before the
    poses returned let the driver take the vehicle back and drive on (exit 0)."""
    run = drive(_nothing, duration_s=6.0, **HOLD_DURING_A_FAILSAFE)
    assert run.result.reason is ExitReason.FAILSAFE_STOP
    _, why = run.transition(DriverState.FAILSAFE)
    assert why.startswith("pose ")  # the dropout
    finished_s, why = run.transition(DriverState.FINISHED)
    assert why == "vehicle not obeying: vehicle in HOLD, not GUIDED (resume_when_obeyed = false)"
    states = [row.state for row in run.rows]
    assert "TRACKING" not in states[states.index("FAILSAFE") :]  # never taken back
    assert not _moving(run.sent, finished_s)


def test_with_resume_when_obeyed_guided_again_resumes_where_the_trajectory_paused(drive) -> None:
    def hold_for_a_second(vehicle: MavlinkSimVehicle, port: int) -> None:
        vehicle.operator_switch("HOLD")
        time.sleep(1.0)
        vehicle.operator_switch("GUIDED")

    run = drive(hold_for_a_second, "service.resume_when_obeyed=true", duration_s=4.0)
    assert run.result.reason is ExitReason.FINISHED
    _, why = run.transition(DriverState.FAILSAFE)
    assert why == "vehicle not obeying: vehicle in HOLD, not GUIDED"
    tracked = [row for row in run.rows if row.tracked]
    assert 3.7 <= tracked[-1].trajectory_t < 4.0  # all of it was driven (to a pose gap)
    gaps = [b.t - a.t for a, b in itertools.pairwise(tracked)]
    pause = max(gaps)
    assert pause > 0.8  # about a second in HOLD (plus the heartbeat that tells it) ...
    i = gaps.index(pause)
    # ... and the trajectory's clock stood still meanwhile: no catch-up lunge on resume
    assert tracked[i + 1].trajectory_t - tracked[i].trajectory_t < 0.1


def test_a_pose_stamped_four_and_a_half_seconds_ahead_cannot_finish_the_run_early(drive) -> None:
    """Before: the trajectory clock followed the poses' timestamps, so one forged pose
    jumped the trajectory (a 30 s run ended at 21 s, exit 0)."""

    def forge(vehicle: MavlinkSimVehicle, port: int) -> None:
        forger = MavlinkConnection(f"udpout:127.0.0.1:{port}", 115200, 1, 1)  # "the vehicle"
        try:
            t_ms = round((vehicle.rover.state.t + 4.5) * 1000.0)
            for _ in range(3):
                forger.mav.local_position_ned_send(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                forger.mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                t_ms += 20
        finally:
            forger.close()

    run = drive(forge, duration_s=5.0)
    assert run.result.reason is ExitReason.FINISHED
    tracked = [row for row in run.rows if row.tracked]
    # the last tracked period comes one pose gap before the end (40 Hz, 20/40 ms apart,
    # longer when this VM stalls), never seconds early
    assert 4.7 <= tracked[-1].trajectory_t < 5.0
    # the run took its whole 5 s (more if a late pose paused the trajectory's clock)
    assert tracked[-1].t - tracked[0].t >= 4.9
    assert run.rejected.get("clock_skew", 0) >= 1
    assert all(math.isfinite(row.v) and abs(row.v) <= 1.0 for row in run.rows)


def test_a_second_sender_stamping_poses_a_little_ahead_is_a_contested_stream(drive) -> None:
    """Before: the forger's poses (the vehicle's ids, 0.1 s ahead: inside the skew bound)
    were accepted and every genuine one became time_backwards (228 in 6 s): the driver
    followed the forger, drifting away from the truth, with no failsafe."""

    def forge(vehicle: MavlinkSimVehicle, port: int) -> None:
        forger = MavlinkConnection(f"udpout:127.0.0.1:{port}", 115200, 1, 1)  # "the vehicle"
        try:
            started = vehicle.rover.state.t
            for _ in range(100):  # 2 s at 50 Hz, drifting sideways at 0.5 m/s
                state = vehicle.rover.state
                t_ms = round((state.t + 0.1) * 1000.0)
                drift = 0.5 * (state.t - started)
                forger.mav.local_position_ned_send(t_ms, state.x, state.y + drift, 0, 0, 0, 0)
                forger.mav.attitude_send(t_ms, 0.0, 0.0, state.theta, 0.0, 0.0, 0.0)
                time.sleep(0.02)
        finally:
            forger.close()

    run = drive(forge, duration_s=6.0)
    failsafe_s, why = run.transition(DriverState.FAILSAFE)
    assert why.startswith("link unhealthy: pose stream contested: 10 poses went back in time")
    assert failsafe_s - run.acted_at[0] < 1.0  # within a second of the forger's start
    assert run.rejected.get("time_backwards", 0) >= 10
    # it resumed once the forger stopped, and finished
    assert run.result.reason is ExitReason.FINISHED
