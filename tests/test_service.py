"""The service's loop and state machine, against a scripted link on a simulated clock.

No threads, no bus: ``ScriptedLink`` delivers whatever pose the test says at each period,
so every transition, timeout and command can be checked exactly.
"""

import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Callable

import pytest
from rover_driver.clock import LockStepClock, MonotonicClock
from rover_driver.control.cycle import ControlRow
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import Circle, Line
from rover_driver.errors import LinkError
from rover_driver.links.base import LinkBase, LinkSetup
from rover_driver.links.pose_gate import PoseGate
from rover_driver.service import ExitReason, Service, ServiceParams, Status, far_start
from rover_driver.tracking import TrackingTrace
from rover_driver.types import DriverState, Pose2D, Reference, Twist, VehicleLimit, WheelSpeeds

RATE_HZ = 10.0
FAST_VEHICLE = VehicleParams(
    max_speed_mps=10,
    max_yaw_rate_radps=10,
    max_wheel_speed_radps=1000,
    max_accel_mps2=100,
    max_decel_mps2=100,
    max_yaw_accel_radps2=1000,
)


class ScriptedLink(LinkBase):
    """A link whose poses come from ``pose_at(now)`` (None: no new pose this period)."""

    kind = "scripted"
    command_type = Twist

    def __init__(self, clock: LockStepClock, pose_at: Callable[[float], Pose2D | None]) -> None:
        super().__init__(LinkSetup(clock=clock.now, receive="poll"))
        self.pose_at = pose_at
        self.sent: list[tuple[float, Twist]] = []
        self.statuses: list[DriverState] = []
        self.unhealthy_between = (math.inf, math.inf)
        self.disobeying_between = (math.inf, math.inf)
        self.not_ready_until = -math.inf  # the vehicle says it is not ready before this
        self.open_failures = 0
        self._clock_obj = clock

    def _open(self) -> None:
        if self.open_failures > 0:
            self.open_failures -= 1
            raise LinkError("vehicle not there yet")

    def _close(self) -> None:
        pass

    def _send_command(self, command) -> None:
        self.sent.append((self._clock_obj.now(), command))

    def _send_status(self, state: DriverState) -> None:
        self.statuses.append(state)

    def _condition(self, now: float) -> str:
        start, end = self.unhealthy_between
        return "vehicle heartbeat lost" if start <= now < end else ""

    def _disobedience(self, now: float) -> str:
        start, end = self.disobeying_between
        return "vehicle in HOLD, not GUIDED" if start <= now < end else ""

    def _readiness_now(self) -> str:
        ready = self._clock_obj.now() >= self.not_ready_until
        return "" if ready else "vehicle in HOLD: asking for GUIDED"

    def deliver(self, now: float) -> None:
        pose = self.pose_at(now)
        if pose is not None:
            self._deliver_pose(pose)


class Hooks:
    def __init__(self, link: ScriptedLink) -> None:
        self.link = link

    def before_period(self, now_s: float) -> None:
        self.link.deliver(now_s)

    def after_period(self, now_s: float, dt_s: float) -> None:
        del now_s, dt_s


class Recorder:
    def __init__(self) -> None:
        self.periods: list[ControlRow] = []
        self.events: list[str] = []
        self.event_log: list[tuple[float, str, str]] = []  # (now_s, level, text)
        self.plans: list = []
        self.vehicles: list = []
        self.healths: list = []
        self.health_times: list[float] = []
        self.closed = False

    def record(self, row: ControlRow) -> None:
        self.periods.append(row)

    def event(self, now_s: float, text: str, level: str = "info") -> None:
        self.events.append(text)
        self.event_log.append((now_s, level, text))

    def plan(self, now_s, start, points) -> None:
        self.plans.append((start, points))

    def vehicle(self, vehicle) -> None:
        self.vehicles.append(vehicle)

    def health(self, now_s, health) -> None:
        self.healths.append(health)
        self.health_times.append(now_s)

    def close(self) -> None:
        self.closed = True


def _service(
    pose_at,
    *,
    duration_s=3.0,
    params=None,
    vehicle=FAST_VEHICLE,
    anchor="absolute",
    trajectory=None,
    clock_start_s=0.0,
    controller=None,
):
    clock = LockStepClock(clock_start_s)
    link = ScriptedLink(clock, pose_at)
    recorder = Recorder()
    service = Service(
        link,
        trajectory or Line(speed_mps=1.0),
        duration_s,
        # the full heading law without the pose-age compensation: x_e is then the distance
        # from the reference at the pose's own time, which these tests read the clock by
        controller=controller or ControllerParams.paper(mode="full"),
        vehicle=vehicle,
        params=params or ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25),
        clock=clock,
        anchor=anchor,
        hooks=Hooks(link),
        recorder=recorder,
    )
    return service, link, recorder


def on_the_line(now: float) -> Pose2D:
    """A rover exactly on Line(speed 1) at the vehicle's time = service time."""
    return Pose2D(now, now, 0.0, 0.0)


def breaking_at(t_s: float, exc: BaseException) -> Callable[[float], Pose2D]:
    """on_the_line until ``t_s``, then ``exc`` from inside the loop (a bug's stand-in)."""

    def pose_at(now: float) -> Pose2D:
        if now >= t_s:
            raise exc
        return on_the_line(now)

    return pose_at


def _states(recorder: Recorder) -> list[DriverState]:
    return [DriverState[p.state] for p in recorder.periods]


def test_a_run_goes_waiting_tracking_finished_and_stops_at_zero() -> None:
    service, link, recorder = _service(on_the_line)
    result = service.run()
    assert result.reason is ExitReason.FINISHED
    assert [t[1] for t in result.transitions] == [
        DriverState.WAITING_FOR_POSE,
        DriverState.TRACKING,
        DriverState.FINISHED,
    ]
    assert link.sent[-1][1] == Twist(0.0, 0.0) and not link.health().is_open
    assert result.tracking.summary().max_error_m == pytest.approx(0.0, abs=1e-9)
    assert result.tracking.samples == 30  # 3 s at 10 Hz
    assert recorder.closed and any("TRACKING -> FINISHED" in e for e in recorder.events)


def test_the_loop_runs_on_absolute_deadlines() -> None:
    service, _, recorder = _service(on_the_line)
    service.run()
    times = [p.t for p in recorder.periods]
    assert times == pytest.approx([k / RATE_HZ for k in range(len(times))], abs=1e-12)
    assert service._result.stats.overruns == 0


def test_an_overrun_is_counted_and_the_loop_skips_ahead_without_drift() -> None:
    service, _, recorder = _service(on_the_line)
    clock = service.clock

    class SlowHooks(Hooks):
        def after_period(self, now_s: float, dt_s: float) -> None:
            if abs(now_s - 1.0) < 1e-9:
                clock.sleep_until(now_s + 0.25)  # this period's work took 2.5 periods

    service.hooks = SlowHooks(service.link)
    result = service.run()
    times = [round(p.t, 9) for p in recorder.periods]
    assert result.stats.overruns == 1
    assert 1.1 not in times and 1.2 not in times and 1.3 in times  # back on the grid


def test_the_state_goes_to_the_vehicle_about_ten_times_a_second() -> None:
    service, link, _ = _service(on_the_line)
    service.run()
    assert DriverState.TRACKING in link.statuses
    assert 25 <= len(link.statuses) <= 35  # 3 s of periods at 10 Hz, status every 0.1 s


def test_stale_poses_cause_failsafe_and_the_next_setpoint_is_zero() -> None:
    service, link, recorder = _service(
        lambda now: on_the_line(now) if not 1.0 <= now < 1.6 else None,
        params=ServiceParams(
            rate_hz=RATE_HZ,
            pose_timeout_s=0.25,
            resume_after_failsafe=False,
            pose_wait_timeout_s=1.0,
        ),
    )
    result = service.run()
    first_failsafe = next(p for p in recorder.periods if p.state == "FAILSAFE")
    assert first_failsafe.t == pytest.approx(1.2)  # last pose at 0.9 s: 0.3 s > 0.25 s
    assert (first_failsafe.v, first_failsafe.omega) == (0.0, 0.0)
    failsafe_sends = [cmd for t, cmd in link.sent if t >= first_failsafe.t]
    assert all(cmd == Twist(0.0, 0.0) for cmd in failsafe_sends)
    assert result.reason is ExitReason.FAILSAFE_STOP  # stayed stopped though poses came back
    assert any("pose 0.300 s old" in reason for _, _, reason in result.transitions)


def test_failsafe_brakes_within_the_deceleration_limit() -> None:
    vehicle = VehicleParams(
        max_speed_mps=2.0, max_decel_mps2=2.0, max_accel_mps2=100.0, max_yaw_accel_radps2=1000.0
    )
    service, link, _recorder = _service(
        lambda now: on_the_line(now) if now < 1.0 else None, vehicle=vehicle
    )
    service.run()
    speeds = [cmd.v for t, cmd in link.sent if t >= 1.0]
    assert speeds[0] == pytest.approx(1.0, abs=1e-6)  # still tracking until the pose is stale
    steps = [a - b for a, b in itertools.pairwise(speeds)]
    assert max(steps) <= 2.0 / RATE_HZ + 1e-9  # 2 m/s² at 10 Hz: 0.2 m/s per period
    assert speeds[-1] == 0.0


def test_failsafe_resumes_when_poses_return_with_the_trajectory_paused() -> None:
    def pose_at(now: float) -> Pose2D | None:
        # poses stop after the one at 0.9 s; the rover waits at x = 0.9 m until they return at
        # 2.0 s, and then drives on along the line
        if 1.0 <= now < 2.0:
            return None
        return Pose2D(now, now if now < 1.0 else 0.9 + (now - 2.0), 0.0, 0.0)

    service, _, recorder = _service(pose_at, duration_s=3.0)
    result = service.run()
    states = [t[1] for t in result.transitions]
    assert states == [
        DriverState.WAITING_FOR_POSE,
        DriverState.TRACKING,
        DriverState.FAILSAFE,
        DriverState.TRACKING,
        DriverState.FINISHED,
    ]
    resumed = [p for p in recorder.periods if p.state == "TRACKING" and p.t >= 2.0]
    # the reference picked up where it stopped (t ≈ 0.9 s), so the rover is still on it
    assert resumed[0].trajectory_t == pytest.approx(0.9, abs=1e-9)
    assert max(abs(p.x_e) for p in resumed if p.tracked) == pytest.approx(0.0, abs=1e-9)
    assert result.stats.failsafes == 1
    # the plots mark it: the last tracked time before the failsafe (the pose at 0.9 s)
    trace = TrackingTrace.from_rows(recorder.periods)
    assert trace.failsafe_t == pytest.approx((0.9,), abs=1e-9)
    import matplotlib.pyplot as plt  # noqa: PLC0415 - the [plot] extra
    from rover_driver.app.plotting import tracking_figure  # noqa: PLC0415

    fig = tracking_figure(trace)
    try:
        _, heading_ax, error_ax, command_ax, _ = fig.axes
        for ax in (heading_ax, error_ax, command_ax):
            marks = [list(line.get_xdata()) for line in ax.get_lines()]
            assert [0.9, 0.9] in [[round(float(x), 9) for x in m] for m in marks]
    finally:
        plt.close(fig)


def test_an_unhealthy_link_causes_failsafe() -> None:
    service, link, _ = _service(on_the_line)
    link.unhealthy_between = (1.5, 1.8)
    result = service.run()
    reasons = [reason for _, state, reason in result.transitions if state is DriverState.FAILSAFE]
    assert reasons == ["link unhealthy: vehicle heartbeat lost"]
    assert result.reason is ExitReason.FINISHED  # resumed once the heartbeat came back


def test_no_pose_at_all_ends_the_run_with_the_link_failed_code() -> None:
    service, link, _ = _service(
        lambda now: None, params=ServiceParams(rate_hz=RATE_HZ, pose_wait_timeout_s=0.5)
    )
    result = service.run()
    assert result.reason is ExitReason.LINK_FAILED
    assert {cmd for _, cmd in link.sent} == {Twist(0.0, 0.0)}


def test_the_link_is_retried_every_second_until_it_opens() -> None:
    service, link, _ = _service(on_the_line)
    link.open_failures = 2
    result = service.run()
    assert result.reason is ExitReason.FINISHED
    assert result.transitions[0][0] == pytest.approx(2.0)  # opened on the third try


def test_a_link_that_never_opens_gives_up_after_link_timeout() -> None:
    service, link, _ = _service(
        on_the_line, params=ServiceParams(rate_hz=RATE_HZ, link_timeout_s=2.5)
    )
    link.open_failures = 100
    result = service.run()
    assert result.reason is ExitReason.LINK_FAILED and link.sent == []


def test_waiting_for_the_vehicle_says_where_at_once_and_repeats_itself_rarely(caplog) -> None:
    """Issue 27: 30 identical warnings, one a second, then exit 3. Now: what it waits for
    and where before the first try, each failure once, the same one again every 10 s with
    how many it held back. A lock-step clock: tries at t = 0, 1, …, 29 s; said at 0, at 10
    (1–9 held back) and at 20 (11–19); at 30 s the deadline: it gives up."""
    service, link, _ = _service(
        on_the_line, params=ServiceParams(rate_hz=RATE_HZ, link_timeout_s=30.0)
    )
    link.open_failures = 100
    with caplog.at_level("INFO", logger="rover_driver.service"):
        result = service.run()
    assert result.reason is ExitReason.LINK_FAILED
    lines = [r.getMessage() for r in caplog.records if r.name == "rover_driver.service"]
    assert lines[0] == "opening the link to the vehicle: scripted (up to 30 s)"
    waits = [line for line in lines if line.startswith("link not ready")]
    assert waits == [
        "link not ready (vehicle not there yet); retrying each second",
        "link not ready (vehicle not there yet); retrying each second (9 more like this in 10.0 s)",
        "link not ready (vehicle not there yet); retrying each second (9 more like this in 10.0 s)",
    ]
    assert lines[-1] == "giving up on the link: vehicle not there yet"


class WaitingLink(ScriptedLink):
    """A link whose open waits for a vehicle that never comes, until interrupted."""

    def __init__(self, clock: LockStepClock) -> None:
        super().__init__(clock, on_the_line)
        self.waiting = threading.Event()
        self._interrupted = threading.Event()

    def _open(self) -> None:
        self.waiting.set()
        if not self._interrupted.wait(10.0):
            raise LinkError("no vehicle within 10 s")
        raise LinkError("stopped while waiting for the vehicle's heartbeat")

    def interrupt_open(self) -> None:
        self._interrupted.set()


def test_a_stop_while_waiting_for_the_vehicle_ends_the_run_at_once_and_cleanly() -> None:
    """Issue 27: Ctrl-C while waiting took 8.8 s more and reported LINK_FAILED (exit 3).
    Now the wait gives up at once, the run ends FINISHED (exit 0), and the log says how."""
    clock = MonotonicClock()
    link = WaitingLink(LockStepClock())
    recorder = Recorder()
    service = Service(
        link,
        Line(speed_mps=1.0),
        3.0,
        controller=ControllerParams.paper(mode="full"),
        vehicle=FAST_VEHICLE,
        params=ServiceParams(rate_hz=RATE_HZ, link_timeout_s=30.0),
        clock=clock,
        recorder=recorder,
    )
    results: list = []
    runner = threading.Thread(target=lambda: results.append(service.run()), daemon=True)
    runner.start()
    assert link.waiting.wait(5.0)
    asked = time.monotonic()
    service.request_stop()
    runner.join(5.0)
    assert not runner.is_alive() and time.monotonic() - asked < 1.0
    assert results[0].reason is ExitReason.FINISHED
    assert "stopped while waiting for the vehicle (stop requested)" in recorder.events
    assert link.sent == []


def test_a_stop_request_brakes_and_returns() -> None:
    service, link, _ = _service(on_the_line, duration_s=60.0)

    class StopAt(Hooks):
        def after_period(self, now_s: float, dt_s: float) -> None:
            if now_s >= 1.0:
                service.request_stop()

    service.hooks = StopAt(link)
    result = service.run()
    assert result.reason is ExitReason.FINISHED
    assert result.transitions[-1][2] == "stop requested"
    assert link.sent[-1][1] == Twist(0.0, 0.0)
    assert link.sent[-1][0] < 2.0


def test_an_anchored_trajectory_starts_at_the_rovers_pose() -> None:
    start = Pose2D(0.0, 5.0, 3.0, math.pi / 2)

    def pose_at(now: float) -> Pose2D:
        return Pose2D(now, start.x, start.y, start.theta)

    service, _, recorder = _service(pose_at, anchor="start_pose", trajectory=Circle())
    service.run()
    first = next(p for p in recorder.periods if p.reference is not None)
    assert (first.reference.x, first.reference.y) == pytest.approx((5.0, 3.0), abs=1e-12)
    assert math.atan2(first.reference.vy, first.reference.vx) == pytest.approx(math.pi / 2)


def test_wheel_speed_links_get_wheel_speeds() -> None:
    service, link, _ = _service(on_the_line)
    link.command_type = WheelSpeeds
    service.run()
    assert all(isinstance(cmd, WheelSpeeds) for _, cmd in link.sent)


def test_a_failsafe_that_may_not_resume_ends_the_run_once_the_rover_is_stopped() -> None:
    # poses stop at 0.9 s; the failsafe comes at 1.2 s (0.3 s > 0.25 s); the rover is at
    # zero by then (1 m/s braked at 2 m/s² ≤ 0.5 s) and holds still finish_hold_s = 0.5 s:
    # the run ends about 2.2 s in, not when the 10 s trajectory would have
    service, _, _ = _service(
        lambda now: on_the_line(now) if now < 1.0 else None,
        duration_s=10.0,
        params=ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_after_failsafe=False),
    )
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    assert 1.7 <= result.stats.ended_s <= 2.5


def test_a_vehicle_that_never_comes_back_ends_the_run_after_resume_timeout_s() -> None:
    service, _, _ = _service(
        lambda now: on_the_line(now) if now < 1.0 else None,
        duration_s=10.0,
        params=ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_timeout_s=2.0),
    )
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    reasons = [reason for _, _, reason in result.transitions]
    assert any(r.startswith("no steady tracking for 2 s in failsafe") for r in reasons), reasons
    assert 3.2 <= result.stats.ended_s <= 4.0  # failsafe at 1.2 s + 2 s, then the hold


def test_a_late_period_while_waiting_for_the_first_pose_is_not_an_overrun() -> None:
    # no pose until 1.5 s; the period at 1.0 s (waiting) takes 2.5 periods, and so does the
    # one at 2.0 s (tracking): only the second is an overrun
    service, _, _ = _service(lambda now: on_the_line(now) if now >= 1.5 else None)
    clock = service.clock

    class SlowHooks(Hooks):
        def after_period(self, now_s: float, dt_s: float) -> None:
            if abs(now_s - 1.0) < 1e-9 or abs(now_s - 2.0) < 1e-9:
                clock.sleep_until(now_s + 0.25)

    service.hooks = SlowHooks(service.link)
    result = service.run()
    assert result.stats.overruns == 1


def test_the_first_status_line_has_no_loop_rate_and_later_ones_the_rate_since_the_last() -> None:
    lines: list[str] = []
    service, _, _ = _service(on_the_line)
    service.on_status = lambda status: lines.append(status.line())
    service.run()
    assert "loop -  " in lines[0]
    assert all(f"loop {RATE_HZ:.1f} Hz" in line for line in lines[1:-1]) and len(lines) >= 3


# --- safety: obedience, the trajectory clock, bounded failure loops, every exit stops ---

SLOW_VEHICLE = VehicleParams(
    max_speed_mps=2.0, max_decel_mps2=1.0, max_accel_mps2=100.0, max_yaw_accel_radps2=1000.0
)


def test_an_operator_switch_to_hold_ends_the_run_with_zero_at_once_and_exit_4() -> None:
    service, link, _ = _service(on_the_line, vehicle=SLOW_VEHICLE)
    link.disobeying_between = (1.0, math.inf)
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    sent_after = [cmd for t, cmd in link.sent if t >= 1.0]
    # no braking ramp (1 m/s at 1 m/s² would take 1 s): zero in the very first period
    assert sent_after[0] == Twist(0.0, 0.0) and set(sent_after) == {Twist(0.0, 0.0)}
    assert [cmd.v for t, cmd in link.sent if 0.5 <= t < 1.0] == pytest.approx([1.0] * 5)
    finished = [r for _, state, r in result.transitions if state is DriverState.FINISHED]
    assert finished == [
        "vehicle not obeying: vehicle in HOLD, not GUIDED (resume_when_obeyed = false)"
    ]


def test_with_resume_when_obeyed_the_trajectory_clock_is_paused_while_not_obeyed() -> None:
    def pose_at(now: float) -> Pose2D:  # the rover waits at 0.9 m while in HOLD
        return Pose2D(now, min(now, 0.9) if now < 2.0 else 0.9 + (now - 2.0), 0.0, 0.0)

    params = ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_when_obeyed=True)
    service, link, recorder = _service(pose_at, params=params)
    link.disobeying_between = (1.0, 2.0)
    result = service.run()
    assert result.reason is ExitReason.FINISHED
    resumed = [p for p in recorder.periods if p.tracked and p.t >= 2.0]
    # the reference waited at t = 0.9 s: no catch-up lunge towards where it would be now
    assert resumed[0].t == pytest.approx(2.0) and resumed[0].trajectory_t == pytest.approx(0.9)
    assert max(abs(p.x_e) for p in resumed) == pytest.approx(0.0, abs=1e-9)
    reasons = [r for _, state, r in result.transitions if state is DriverState.FAILSAFE]
    assert reasons == ["vehicle not obeying: vehicle in HOLD, not GUIDED"]


def test_the_trajectory_clock_is_the_services_not_the_timestamp_on_the_pose() -> None:
    """Before: one pose stamped 100 s ahead finished a 3 s run at once, with exit 0."""

    def pose_at(now: float) -> Pose2D:
        forged = abs(now - 1.0) < 1e-9
        return Pose2D(now + (100.0 if forged else 0.0), now, 0.0, 0.0)

    service, _, recorder = _service(pose_at)
    result = service.run()
    tracked = [p for p in recorder.periods if p.tracked]
    assert [p.trajectory_t for p in tracked] == pytest.approx([p.t for p in tracked])
    assert tracked[-1].trajectory_t == pytest.approx(2.9) and result.tracking.samples == 30
    assert result.reason is ExitReason.FINISHED


class FarAway:
    """A reference the controller always rejects (1e308 m, its sums overflow)."""

    end_time_s = math.inf

    def sample(self, t: float) -> Reference:
        return Reference(t, 1e308, 1e308, 1.0, 0.0, 0.0, 0.0)  # x + y overflows


def test_a_reference_the_controller_always_rejects_is_reported_once_and_ends_with_exit_4() -> None:
    """Before: it flipped TRACKING ↔ FAILSAFE every period (122,249 failsafes in 60 s)."""
    params = ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_timeout_s=10.0)
    service, _, recorder = _service(
        on_the_line, duration_s=60.0, params=params, trajectory=FarAway()
    )
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    # holdoff 0, 0.25, 0.5, 1, 2, 2, ... s before each retry: the failsafes come at 0, 0.1,
    # 0.4, 0.9, 1.9, 3.9, 5.9, 7.9 and 9.9 s; 10 s after the first, the episode ends the run
    tries = [p.t for p in recorder.periods if p.tracked]  # each ends in FAILSAFE at once
    assert tries == pytest.approx([0.0, 0.1, 0.4, 0.9, 1.9, 3.9, 5.9, 7.9, 9.9])
    assert result.stats.failsafes == 9
    warnings = [e for e in recorder.events if "-> FAILSAFE" in e]
    assert warnings == ["TRACKING -> FAILSAFE: the controller rejected the pose or reference"]
    assert result.transitions[-1][:2] == (pytest.approx(10.1), DriverState.FINISHED)


def test_the_run_time_limit_ends_a_run_stuck_in_failsafe() -> None:
    params = ServiceParams(
        rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_timeout_s=3600.0, max_run_s=5.0
    )
    service, _, _ = _service(
        lambda now: on_the_line(now - 1000.0) if now < 1001.0 else None,
        params=params,
        clock_start_s=1000.0,  # a monotonic clock does not start at 0
    )
    service.duration_s = 60.0
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    assert result.transitions[-1][1:] == (DriverState.FINISHED, "run-time limit 5 s reached")
    assert result.transitions[-1][0] == pytest.approx(1005.1)


def test_an_exception_in_the_loop_sends_zero_setpoints_records_why_and_propagates() -> None:
    pose_at = breaking_at(1.0, RuntimeError("boom"))
    service, link, recorder = _service(pose_at, vehicle=SLOW_VEHICLE)
    with pytest.raises(RuntimeError, match="boom"):
        service.run()
    assert link.sent[-6][1].v == pytest.approx(1.0)  # driving when it broke
    assert [cmd for _, cmd in link.sent[-5:]] == [Twist(0.0, 0.0)] * 5
    assert link.statuses[-1] is DriverState.FAILSAFE
    assert recorder.events[-1] == "emergency stop: RuntimeError: boom"
    assert recorder.closed and not link.health().is_open


def test_a_status_writer_that_raises_anything_is_dropped_and_the_run_goes_on() -> None:
    calls: list[int] = []

    def broken(status) -> None:
        calls.append(1)
        raise RuntimeError("closed pipe, or worse")

    service, _, _ = _service(on_the_line)
    service.on_status = broken
    result = service.run()
    assert result.reason is ExitReason.FINISHED and len(calls) == 1


def test_a_final_health_record_is_written_as_the_run_ends() -> None:
    service, _, recorder = _service(on_the_line)
    service.run()
    assert recorder.health_times[-1] == service.clock.now()
    assert recorder.health_times[-2] < recorder.health_times[-1] - 0.1


def test_the_status_line_shows_failsafes_and_the_commonest_rejections() -> None:
    status = Status(
        DriverState.TRACKING,
        trajectory_t=1.5,
        duration_s=20.0,
        position_error_m=0.012,
        pose_age_s=0.004,
        loop_rate_hz=50.0,
        overruns=0,
        rejected={"teleport": 2, "clock_skew": 10, "bad_checksum": 2, "unknown_id": 1},
        failsafes=1,
    )
    assert status.line().endswith(
        "overruns 0  failsafes 1  rejected 15 (clock_skew 10, bad_checksum 2, teleport 2)"
    )


def test_the_status_line_names_the_wait_for_the_vehicle_apart_from_the_wait_for_a_pose() -> None:
    def waiting(vehicle_ready: bool) -> str:
        return Status(
            DriverState.WAITING_FOR_POSE,
            trajectory_t=None,
            duration_s=20.0,
            position_error_m=None,
            pose_age_s=0.004,
            loop_rate_hz=50.0,
            overruns=0,
            waiting_for="vehicle in HOLD: asking for GUIDED",
            vehicle_ready=vehicle_ready,
        ).line()

    assert waiting(vehicle_ready=False).startswith("WAITING_FOR_VEHICLE t -/20 s  error -")
    assert waiting(vehicle_ready=False).endswith("  waiting: vehicle in HOLD: asking for GUIDED")
    assert waiting(vehicle_ready=True).startswith("WAITING_FOR_POSE t -/20 s  error -")


def test_poses_arriving_before_the_vehicle_is_ready_show_waiting_for_vehicle_then_tracking() -> (
    None
):
    # the vehicle streams its pose from the start but takes 2.5 s to be GUIDED and armed:
    # the line names that wait; the state (log, wire) stays WAITING_FOR_POSE throughout
    service, link, _ = _service(on_the_line)
    link.not_ready_until = 2.5
    statuses: list[Status] = []
    service.on_status = statuses.append
    service.run()
    names = [status.state_name for status in statuses]
    assert names[:3] == ["WAITING_FOR_VEHICLE"] * 3 and "TRACKING" in names
    assert all(status.state is not DriverState.IDLE for status in statuses)
    assert "WAITING_FOR_VEHICLE" not in {state.name for state in link.statuses}


class FloodLink(ScriptedLink):
    """Poses as fast as a thread can deliver them (a forged 2 kHz+ stream)."""

    def _open(self) -> None:
        self._flooding = threading.Event()
        self._flooding.set()
        start = self._clock()

        def flood() -> None:  # on the line, the vehicle's clock starting at 0
            while self._flooding.is_set():
                self._deliver_pose(on_the_line(self._clock() - start))
                time.sleep(0.0002)

        self._flood = threading.Thread(target=flood, daemon=True)
        self._flood.start()

    def _close(self) -> None:
        self._flooding.clear()
        self._flood.join(2.0)


def test_a_pose_triggered_loop_honours_its_maximum_rate_under_a_pose_flood() -> None:
    """Before: 2 kHz forged poses made 1,706 setpoints/s."""
    clock = MonotonicClock()
    link = FloodLink(clock, on_the_line)  # type: ignore[arg-type]
    link._clock = clock.now
    params = ServiceParams(
        rate_hz=20.0, trigger="pose", max_trigger_rate_hz=50.0, finish_hold_s=0.0
    )
    service = Service(
        link,
        Line(speed_mps=1.0),
        1.0,
        controller=ControllerParams(),
        vehicle=FAST_VEHICLE,
        params=params,
        clock=clock,
    )
    result = service.run()
    poses = link.health().poses_received
    elapsed_s = result.stats.ended_s - result.stats.started_s
    assert poses > 3 * len(link.sent)  # far more poses came than periods ran
    # never two periods closer than 1/50 s: at most 50 a second, whatever the machine
    assert len(link.sent) <= 50.0 * elapsed_s + 1


def test_a_failsafe_in_a_new_episode_is_reported_again_even_for_the_same_reason() -> None:
    def pose_at(now: float) -> Pose2D | None:  # dropouts at 0.5-0.8 s and 2.2-2.5 s
        return None if 0.5 <= now < 0.8 or 2.2 <= now < 2.5 else on_the_line(now)

    service, _, recorder = _service(pose_at, duration_s=4.0)
    result = service.run()
    warnings = [e for e in recorder.events if "-> FAILSAFE" in e]
    assert warnings == ["TRACKING -> FAILSAFE: pose 0.300 s old (limit 0.25 s)"] * 2
    assert result.stats.failsafes == 2 and result.reason is ExitReason.FINISHED


def test_a_vehicle_that_stops_obeying_after_a_failsafe_counts_as_a_second_failsafe() -> None:
    service, link, _ = _service(lambda now: None if 0.5 <= now < 0.8 else on_the_line(now))
    link.disobeying_between = (1.5, math.inf)
    result = service.run()
    assert result.stats.failsafes == 2 and result.reason is ExitReason.FAILSAFE_STOP


class WheelLink(ScriptedLink):
    command_type = WheelSpeeds


def test_the_emergency_stop_sends_the_links_own_zero_and_tells_the_vehicle_once(
    caplog,
) -> None:
    pose_at = breaking_at(1.0, RuntimeError())  # no message: the reason is the type alone
    clock = LockStepClock()
    link = WheelLink(clock, pose_at)
    recorder = Recorder()
    service = Service(
        link,
        Line(speed_mps=1.0),
        3.0,
        controller=ControllerParams(),
        vehicle=FAST_VEHICLE,
        params=ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25),
        clock=clock,
        hooks=Hooks(link),
        recorder=recorder,
    )
    with pytest.raises(RuntimeError):
        service.run()
    assert [cmd for _, cmd in link.sent[-5:]] == [WheelSpeeds(0.0, 0.0)] * 5
    assert link.statuses[-1] is DriverState.FAILSAFE
    assert link.statuses.count(DriverState.FAILSAFE) == 1
    assert recorder.event_log[-1] == (1.0, "error", "emergency stop: RuntimeError")
    assert service._result.stats.failsafes == 1
    assert (
        "the loop stopped on an unexpected error (RuntimeError): sending zero setpoints"
        in caplog.messages
    )


def test_the_emergency_stop_survives_a_recorder_that_fails_too() -> None:
    pose_at = breaking_at(1.0, RuntimeError("boom"))
    service, link, recorder = _service(pose_at)

    def broken(now_s: float, text: str, level: str = "info") -> None:
        if text.startswith("emergency"):
            raise OSError("disk full")

    recorder.event = broken
    with pytest.raises(RuntimeError, match="boom"):  # the loop's error, not the recorder's
        service.run()
    assert [cmd for _, cmd in link.sent[-5:]] == [Twist(0.0, 0.0)] * 5


def test_the_emergency_stop_goes_on_when_a_send_fails() -> None:
    pose_at = breaking_at(1.0, RuntimeError("boom"))
    service, link, _ = _service(pose_at)
    send = link._send_command
    failing = {"on": False}

    def flaky(command) -> None:
        if failing["on"]:
            failing["on"] = False  # every other emergency send fails
            raise LinkError("bus off for a moment")
        failing["on"] = service._result.stats.periods >= 10
        send(command)

    link._send_command = flaky
    with pytest.raises(RuntimeError, match="boom"):
        service.run()
    tail = [cmd for t, cmd in link.sent if t >= 1.0]
    assert tail == [Twist(0.0, 0.0)] * 3  # tries 1, 3 and 5 of the five went through


def test_a_known_pose_latency_pairs_the_pose_with_the_reference_of_its_measurement() -> None:
    # the rover is where Line(speed 1) was 50 ms before the pose arrives
    def pose_at(now: float) -> Pose2D:
        return Pose2D(now - 0.05, now - 0.05, 0.0, 0.0)

    params = ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, pose_latency_s=0.05)
    service, _, recorder = _service(pose_at, params=params)
    service.run()
    tracked = [p for p in recorder.periods if p.tracked]
    assert [p.trajectory_t for p in tracked] == pytest.approx([p.t - 0.05 for p in tracked])
    assert all(p.pose_age_s == pytest.approx(0.05) for p in tracked)  # arrived this period
    assert all(abs(p.x_e) < 1e-9 for p in tracked)  # on the line at its measurement time


def test_a_pose_the_link_measured_late_is_paired_with_the_reference_of_its_timestamp() -> None:
    # poses reach the driver 0, 30 or 60 ms after their measurement, in turn (a queue); the
    # link maps each timestamp to the local clock, so no latency is configured
    def pose_at(now: float) -> Pose2D:
        measured = now - (0.0, 0.03, 0.06)[round(now * RATE_HZ) % 3]
        return Pose2D(measured, measured, 0.0, 0.0)

    service, link, recorder = _service(pose_at)
    link.pose_gate = PoseGate()
    service.run()
    tracked = [p for p in recorder.periods if p.tracked]
    # its age is what the link measured, within the gate's 1 ms/s offset creep (≤ 0.2 ms)
    late = [p.pose_age_s for p in tracked[:6]]
    assert late == pytest.approx([0.0, 0.03, 0.06, 0.0, 0.03, 0.06], abs=2.5e-4)
    assert [p.trajectory_t for p in tracked] == pytest.approx([p.t - p.pose_age_s for p in tracked])
    # on the line at its measurement time (arrival time would put it 30 or 60 mm behind)
    assert max(abs(p.x_e) for p in tracked) < 2.5e-4


class SlowReopenLink(ScriptedLink):
    """Healthy for 0.3 s, then its transport fails; reopening it blocks until released."""

    def __init__(self, clock, pose_at) -> None:
        super().__init__(clock, pose_at)
        self.opens = 0
        self.release = threading.Event()
        self.fails_from_s = clock.now() + 0.3

    def _open(self) -> None:
        self.opens += 1
        if self.opens > 1:
            self.release.wait(10.0)  # the vehicle answers only when the test says so

    def _condition(self, now: float) -> str:
        return "bus gone" if now >= self.fails_from_s else ""


def test_a_reconnect_that_completes_after_the_run_ended_leaves_the_link_closed() -> None:
    clock = MonotonicClock()
    link = SlowReopenLink(clock, on_the_line)  # type: ignore[arg-type]
    link._clock = clock.now
    params = ServiceParams(
        rate_hz=20.0, reconnect_after_s=0.1, resume_timeout_s=0.3, finish_hold_s=0.0
    )
    hooks = Hooks(link)
    service = Service(
        link,
        Line(speed_mps=1.0),
        5.0,
        controller=ControllerParams(),
        vehicle=FAST_VEHICLE,
        params=params,
        clock=clock,
        hooks=hooks,
    )
    result = service.run()  # ends in failsafe while the reconnect is still opening
    assert result.reason is ExitReason.FAILSAFE_STOP and link.opens == 2
    reconnect = service._reconnecting
    assert reconnect is not None and reconnect.is_alive()
    link.release.set()  # now the vehicle answers: the late open must not stay open
    reconnect.join(5.0)
    assert not reconnect.is_alive() and not link.health().is_open


def test_a_tracking_error_that_keeps_growing_is_a_failsafe_not_a_runaway() -> None:
    # the rover stays at the origin while Line(speed 1) runs away: the error is t metres.
    # The watch keeps a sample every 0.3 s; the first above divergence_error_m = 2 m is at
    # 2.1 s, and 3 s after it (5.1 − 2.1 rounds to just under 3: at 5.2 s) the error,
    # 5.2 m, is more than 1.25 × 2.1 m
    params = ServiceParams(rate_hz=RATE_HZ, pose_timeout_s=0.25, resume_after_failsafe=False)
    service, link, recorder = _service(
        lambda now: Pose2D(now, 0.0, 0.0, 0.0),
        duration_s=10.0,
        params=params,
        controller=ControllerParams.paper(mode="full", divergence_error_m=2.0),
    )
    result = service.run()
    assert result.reason is ExitReason.FAILSAFE_STOP
    failsafe = [e for e in recorder.events if "-> FAILSAFE" in e]
    assert failsafe == [
        "TRACKING -> FAILSAFE: tracking error 5.20 m and growing: the rover cannot follow the "
        "reference (slower, or more limited, than [vehicle] and [controller] say)"
    ]
    assert link.sent[-1][1] == Twist(0.0, 0.0)


def test_a_rover_that_turns_slower_than_configured_is_reported_once_with_its_lag() -> None:
    # the vehicle's heading follows the commanded ω through a 0.2 s first-order lag the
    # config does not mention: the mismatch monitor measures it, the status line and the
    # run's result say so, the event is logged once
    from rover_driver.control.drivetrain import Drivetrain, DrivetrainParams  # noqa: PLC0415

    drivetrain = Drivetrain(DrivetrainParams(time_constant_s=0.2))
    state = {"x": 0.0, "y": 0.0, "theta": 0.0, "t": 0.0}
    statuses: list[Status] = []

    def pose_at(now: float) -> Pose2D:
        sent = link.sent[-1][1] if link.sent else Twist(0.0, 0.0)
        dt = now - state["t"]
        if dt > 0.0:
            v, omega = drivetrain.step(state["t"], sent.v, sent.omega, dt)
            state["x"] += v * math.cos(state["theta"]) * dt
            state["y"] += v * math.sin(state["theta"]) * dt
            state["theta"] += omega * dt
            state["t"] = now
        return Pose2D(now, state["x"], state["y"], state["theta"])

    params = ServiceParams(rate_hz=50.0, pose_timeout_s=0.25)
    service, link, recorder = _service(
        pose_at,
        duration_s=12.0,
        params=params,
        controller=ControllerParams(),
        trajectory=Circle(center_x_m=0.0, center_y_m=1.0, radius_m=1.0, speed_mps=0.5),
    )
    service.on_status = statuses.append
    result = service.run()
    assert result.mismatch is not None
    assert result.mismatch.startswith(
        "the rover responds slower than configured: measured delay ≈ 0.00 s, lag ≈ 0.20 s"
    )
    # the advice is a key to set, with the value (no command that does not exist)
    assert "set [controller] actuator_delay_s to about 0.20 s" in result.mismatch
    assert any("MISMATCH: the rover responds slower" in s.line() for s in statuses)
    assert sum("responds slower than configured" in e for e in recorder.events) == 1


@pytest.mark.parametrize(
    ("pose_xy", "limit_m", "refused"),
    [
        ((3.0, 6.0), 5.0, False),  # 5.0 m from the start (3, 1): at the limit, allowed
        ((3.0, 6.01), 5.0, True),  # 5.01 m: refused
        ((0.0, 1.0), 2.9, True),  # 3 m along x, the start off the origin: refused
        ((3.0, 1.6), 0.5, True),  # 0.6 m with a limit under 1 m: still a limit
        ((30.0, 1.0), 0.0, False),  # 0: no limit
    ],
)
def test_far_start_measures_the_distance_to_the_trajectory_start(pose_xy, limit_m, refused) -> None:
    # the start of this line is (3, 1); the distance is the plane distance to it
    line = Line(start_x_m=3.0, start_y_m=1.0)
    why = far_start(line, Pose2D(0.0, *pose_xy, 0.0), limit_m)
    assert bool(why) is refused
    if refused:
        distance_m = math.hypot(pose_xy[0] - 3.0, pose_xy[1] - 1.0)
        assert why.startswith(f"the rover is {distance_m:.1f} m from the trajectory's start")


def test_the_run_plans_with_the_vehicles_tighter_limits_from_its_first_period() -> None:
    """Issue 28: a limit the vehicle reports as it opens (ArduPilot's ATC_*) tighter than
    the config's is the one every command keeps, said once and recorded for the replay; a
    looser one changes nothing."""

    def off_the_line(now: float) -> Pose2D:  # 1 m off and 1 rad off: a turn to make
        return Pose2D(now, 0.0, 1.0, 1.0)

    service, link, recorder = _service(off_the_line, duration_s=1.0)
    link.vehicle_limits = lambda: (  # type: ignore[method-assign]
        VehicleLimit("max_yaw_rate_radps", 0.5, "ATC_STR_RAT_MAX = 28.65 deg/s"),
        VehicleLimit("max_speed_mps", 20.0, "a looser one"),
    )
    service.run()
    assert recorder.vehicles == [dataclasses.replace(FAST_VEHICLE, max_yaw_rate_radps=0.5)]
    assert [e for e in recorder.events if "limited to" in e] == [
        "yaw rate limited to 0.5 rad/s by ATC_STR_RAT_MAX = 28.65 deg/s "
        "([vehicle] max_yaw_rate_radps = 10)"
    ]
    turns = [abs(command.omega) for _, command in link.sent]
    assert max(turns) == pytest.approx(0.5)  # it wanted more (1 m off, heading 1 rad off)

    service, link, recorder = _service(off_the_line, duration_s=1.0)
    looser = (VehicleLimit("max_speed_mps", 20.0, "a looser one"),)
    link.vehicle_limits = lambda: looser  # type: ignore[method-assign]
    service.run()
    assert recorder.vehicles == [] and not [e for e in recorder.events if "limited to" in e]
    assert max(abs(command.omega) for _, command in link.sent) > 0.5
