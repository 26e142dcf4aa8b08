"""Hostile traffic on the CAN bus, in lock-step with the in-process simulated rover: frames
with valid CRCs and in-sequence counters on the pose and setpoint ids, forged measurement
times, status-flag faults and somebody else driving the wheels.

CAN has no authentication, so each test asserts what the driver *can* do: the input is
rejected and counted, or the failsafe (or the obedience monitor's stop) fires, and every
setpoint the driver put on the wire is finite and within the vehicle limits. The attacker
is a second python-can bus on the same virtual channel, using the project's DBC codec.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import can
import pytest
from rover_driver.app.config import Config, load_config
from rover_driver.app.stack import LockStepCanHooks, build_stack
from rover_driver.links.can_codec import (
    MEAS_TIME_WRAP_US,
    CanFrame,
    FrameKind,
    Rejection,
    RoverCanCodec,
    VehicleState,
)
from rover_driver.service import ExitReason, RunResult
from rover_driver.types import DriverState, WheelSpeeds

_channels = itertools.count()
RATE_HZ = 100.0


def as_frame(message: can.Message) -> CanFrame:
    return CanFrame(message.arbitration_id, bytes(message.data), message.is_extended_id)


def as_message(frame: CanFrame) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)


class Attacker:
    """A node on the bus that reads every frame and sends forged ones with the CRC right and
    the counter the genuine sender would use next."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.codec = RoverCanCodec()
        self.next_counter: dict[FrameKind, int] = {}
        self.driver_setpoints: list[WheelSpeeds] = []
        self.sent = 0

    def sniff(self) -> None:
        while (message := self.bus.recv(timeout=0.0)) is not None:
            decoded = self.codec.decode(as_frame(message))
            if isinstance(decoded, Rejection):
                continue
            self.next_counter[decoded.kind] = (decoded.counter + 1) % 16
            if decoded.kind is FrameKind.WHEEL_SETPOINT:
                self.driver_setpoints.append(
                    WheelSpeeds(decoded.signals["Left"], decoded.signals["Right"])
                )

    def send(self, kind: FrameKind, signals: dict[str, float], counter: int | None = None) -> None:
        if counter is None:
            counter = self.next_counter.get(kind, 0)
            self.next_counter[kind] = (counter + 1) % 16
        frame: CanFrame = self.codec.encode(kind, signals, counter)
        self.bus.send(as_message(frame))
        self.sent += 1

    def forge_pose(self, x: float, y: float, heading: float, meas_time_us: int) -> None:
        counter = self.next_counter.get(FrameKind.POSE_POSITION, 0)
        self.send(FrameKind.POSE_POSITION, {"X": x, "Y": y}, counter)
        self.send(FrameKind.POSE_HEADING, {"Heading": heading, "MeasTime": meas_time_us}, counter)


@dataclass
class AttackHooks(LockStepCanHooks):
    """Lock-step hooks with an attack between ``start_s`` and ``end_s`` of service time,
    made just before the genuine rover publishes its pose."""

    inner: LockStepCanHooks
    attacker: Attacker
    attack: Callable[[Attacker, LockStepCanHooks, float], None]
    start_s: float
    end_s: float
    after: Callable[[LockStepCanHooks], None] | None = None
    first_attack_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        super().__init__(self.inner.node, self.inner.link)

    def before_period(self, now_s: float) -> None:
        self.attacker.sniff()
        if self.start_s <= now_s < self.end_s:
            if self.first_attack_s is None:
                self.first_attack_s = now_s
            self.attack(self.attacker, self, now_s)
        super().before_period(now_s)

    def after_period(self, now_s: float, dt_s: float) -> None:
        self.node.poll()  # the driver's setpoint reaches the rover ...
        if self.after is not None and self.start_s <= now_s < self.end_s:
            self.after(self)  # ... and somebody else's after it
        self.node.advance(dt_s)


def _config(channel: str, *overrides: str) -> Config:
    return load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            f"service.rate_hz={RATE_HZ:g}",
            "trajectory.duration_s=6",
            f'link.can.channel="{channel}"',
            "recording.enabled=false",
            *overrides,
        ],
    )


@dataclass
class Outcome:
    result: RunResult
    hooks: AttackHooks
    config: Config
    rejected: dict[str, int]

    def first(self, state: DriverState) -> tuple[float, str]:
        return next((t, why) for t, s, why in self.result.transitions if s is state)

    def assert_every_driver_setpoint_was_safe(self) -> None:
        limit = self.config.vehicle.max_wheel_speed_radps
        sent = self.hooks.attacker.driver_setpoints
        assert len(sent) > 100
        assert all(
            math.isfinite(w.left)
            and math.isfinite(w.right)
            and max(abs(w.left), abs(w.right)) <= limit
            for w in sent
        )


@pytest.fixture
def run_attack() -> Iterator[Callable[..., Outcome]]:
    attackers: list[Attacker] = []

    def run(
        attack: Callable[[Attacker, LockStepCanHooks, float], None],
        start_s: float,
        end_s: float,
        *overrides: str,
        after: Callable[[LockStepCanHooks], None] | None = None,
    ) -> Outcome:
        channel = f"hostile-{next(_channels)}"
        config = _config(channel, *overrides)
        with build_stack(config) as stack:
            attacker = Attacker(channel)
            attackers.append(attacker)
            assert isinstance(stack.service.hooks, LockStepCanHooks)
            hooks = AttackHooks(stack.service.hooks, attacker, attack, start_s, end_s, after)
            stack.service.hooks = hooks
            result = stack.service.run()
            attacker.sniff()
            rejected = dict(stack.service.link.health().rejected)
        return Outcome(result, hooks, config, rejected)

    yield run
    for attacker in attackers:
        attacker.bus.shutdown()


def _true_pose(hooks: LockStepCanHooks):
    return hooks.node.rover.state


def test_forged_poses_far_away_with_in_sequence_counters_are_rejected_and_stop_the_rover(
    run_attack,
) -> None:
    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        # 100 m away, stamped 5 s ahead: the genuine pose after it reads as a repeat
        attacker.forge_pose(100.0, 100.0, 0.0, round((now_s + 5.0) * 1e6))

    outcome = run_attack(forge, 2.0, 3.0)
    failsafe_s, why = outcome.first(DriverState.FAILSAFE)
    assert 2.0 <= failsafe_s <= 2.3, why  # within the pose timeout (0.2 s) of the attack
    assert outcome.rejected["repeated_counter"] >= 150  # both genuine halves, 100 Hz, 1 s
    assert outcome.rejected["clock_skew"] >= 50
    assert outcome.result.reason is ExitReason.FINISHED  # resumed once the attack stopped
    outcome.assert_every_driver_setpoint_was_safe()


def test_plausible_forged_poses_make_the_contested_counters_unhealthy(run_attack) -> None:
    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        state = _true_pose(hooks)  # 0.3 m beside the rover, on time: the gate cannot tell
        attacker.forge_pose(state.x, state.y + 0.3, state.theta, round(now_s * 1e6))

    outcome = run_attack(forge, 2.0, 3.0)
    failsafe_s, why = outcome.first(DriverState.FAILSAFE)
    assert failsafe_s <= 2.15 and "pose counters contested" in why, why
    assert outcome.rejected["repeated_counter"] >= 150
    assert outcome.result.reason is ExitReason.FINISHED
    outcome.assert_every_driver_setpoint_was_safe()


def test_forged_setpoints_on_the_driver_ids_are_impersonation_and_end_the_run(run_attack) -> None:
    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        del hooks, now_s
        attacker.send(FrameKind.WHEEL_SETPOINT, {"Left": 12.0, "Right": -12.0})

    outcome = run_attack(forge, 2.0, 6.0)
    finished_s, why = outcome.first(DriverState.FINISHED)
    assert finished_s == pytest.approx(2.0) and "impersonation" in why, why
    assert outcome.result.reason is ExitReason.FAILSAFE_STOP
    # every forged frame until the run ended is counted (the rover spinning under the
    # attacker's setpoints adds one more, from the wheel feedback, after 0.5 s)
    assert outcome.rejected["impersonation"] > 10
    outcome.assert_every_driver_setpoint_was_safe()
    after = outcome.hooks.attacker.driver_setpoints[-5:]
    assert after == [WheelSpeeds(0.0, 0.0)] * 5


def test_wheels_driven_by_somebody_else_are_impersonation_and_end_the_run(run_attack) -> None:
    def nothing(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        del attacker, hooks, now_s

    def hijack(hooks: LockStepCanHooks) -> None:  # a second controller on the motor drivers
        hooks.node.rover.command(WheelSpeeds(12.0, -12.0))

    outcome = run_attack(nothing, 2.0, 6.0, after=hijack)
    finished_s, why = outcome.first(DriverState.FINISHED)
    assert 2.5 <= finished_s <= 2.7 and "impersonation: wheels at" in why, why  # 0.5 s window
    assert outcome.result.reason is ExitReason.FAILSAFE_STOP
    outcome.assert_every_driver_setpoint_was_safe()


@pytest.mark.parametrize(
    ("flag", "state", "reported"),
    [
        ("EmergencyStop", None, "vehicle reports EmergencyStop"),
        ("MotorFault", None, "vehicle reports MotorFault"),
        ("LocalisationLost", None, "vehicle reports LocalisationLost"),
        (None, VehicleState.FAULT, "vehicle in FAULT"),
    ],
)
def test_a_fault_the_vehicle_reports_ends_the_run_with_zero_at_once(
    run_attack, flag, state, reported
) -> None:
    def report(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        del attacker, now_s
        if flag:
            hooks.node.reported_flags.add(flag)
        hooks.node.reported_state = state

    outcome = run_attack(report, 2.0, 6.0)
    finished_s, why = outcome.first(DriverState.FINISHED)
    assert 2.0 <= finished_s <= 2.11 and why.startswith(f"vehicle not obeying: {reported}"), why
    assert outcome.result.reason is ExitReason.FAILSAFE_STOP
    outcome.assert_every_driver_setpoint_was_safe()
    setpoints = outcome.hooks.attacker.driver_setpoints
    assert setpoints[-1] == WheelSpeeds(0.0, 0.0)


@pytest.mark.parametrize("forged_frames", [1, 2])
def test_forged_measurement_times_near_the_wrap_cannot_shift_later_poses(
    run_attack, forged_frames
) -> None:
    """Before: one forged MeasTime in the first minute (two at any time) shifted every later
    pose by 71.6 minutes for the rest of the process."""
    forged: list[float] = []

    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        if len(forged) < forged_frames:
            state = _true_pose(hooks)
            attacker.forge_pose(state.x, state.y, state.theta, MEAS_TIME_WRAP_US - 1000)
            forged.append(now_s)

    outcome = run_attack(forge, 2.0, 6.0)
    assert outcome.result.reason is ExitReason.FINISHED
    # the genuine stream's poses after the forgery keep their real measurement times
    assert outcome.result.tracking.samples >= 580
    assert outcome.rejected.get("clock_skew", 0) + outcome.rejected.get("time_backwards", 0) >= 1
    outcome.assert_every_driver_setpoint_was_safe()


def test_forged_measurement_times_walking_ahead_cannot_shift_later_poses(run_attack) -> None:
    """Two forged poses, 35 and then 70 minutes ahead: were the unwrap moved by rejected
    poses, each would unwrap near the one before it, and the genuine poses after them would
    unwrap to the next 71.6-minute wrap (and the gate re-base onto them)."""
    ahead_s = [2100.0, 4200.0]

    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        if ahead_s:
            state = _true_pose(hooks)
            meas_us = round((now_s + ahead_s.pop(0)) * 1e6) % MEAS_TIME_WRAP_US
            attacker.forge_pose(state.x, state.y, state.theta, meas_us)

    outcome = run_attack(forge, 2.0, 6.0)
    assert outcome.result.reason is ExitReason.FINISHED
    assert outcome.rejected.get("clock_skew", 0) == 2 and outcome.result.tracking.samples >= 590
    assert outcome.result.stats.failsafes == 0


def test_forged_setpoints_during_a_failsafe_end_the_run_instead_of_being_forgotten(
    run_attack,
) -> None:
    """The rover's poses stop at 2 s for 2 s (failsafe from 2.2 s); somebody sends wheel
    setpoints on the driver's ids at 2.5–2.8 s. Before: the obedience check only held the
    resume back, so the driver resumed at 4 s and finished (exit 0)."""

    def forge(attacker: Attacker, hooks: LockStepCanHooks, now_s: float) -> None:
        del hooks, now_s
        attacker.send(FrameKind.WHEEL_SETPOINT, {"Left": 12.0, "Right": -12.0})

    outcome = run_attack(
        forge,
        2.5,
        2.8,
        "simulator.can.faults.pose_dropout_start_s=2.0",
        "simulator.can.faults.pose_dropout_s=2.0",
    )
    failsafe_s, why = outcome.first(DriverState.FAILSAFE)
    assert 2.0 < failsafe_s < 2.5 and why.startswith("pose "), why
    finished_s, why = outcome.first(DriverState.FINISHED)
    assert finished_s == pytest.approx(2.5) and "impersonation" in why, why
    assert outcome.result.reason is ExitReason.FAILSAFE_STOP
    outcome.assert_every_driver_setpoint_was_safe()
