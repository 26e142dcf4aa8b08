"""The rover service: the fixed-rate control loop, its states and the failsafe.

Each period (absolute deadlines ``t0 + k·T``, so no drift; a missed deadline counts as an
overrun and the loop skips to the next one instead of bursting):

1. take the latest pose from the link (never blocks) and the link's health;
2. decide the state (below);
3. run the period through the :class:`~rover_driver.control.cycle.ControlCycle`: while
   tracking, the reference at the trajectory's time, the controller stepped with the
   elapsed measurement time and the limiter with the elapsed loop time; otherwise a stop
   within the limits;
4. send the command (wheel speeds on CAN, (v, ω) on MAVLink) and hand the period's
   :class:`~rover_driver.control.cycle.ControlRow` to the recorder.

With ``trigger = "pose"`` the loop instead runs as soon as a new pose arrives (and at
least every 1/rate_hz without one, at most ``max_trigger_rate_hz`` times a second), which
removes the wait for the next tick from the
pose-to-setpoint latency; there is no fixed schedule then, and no overruns are counted.

States (:class:`~rover_driver.types.DriverState`): WAITING_FOR_LINK (opening the link,
retried every second for ``link_timeout_s``: is there a vehicle at all?) →
WAITING_FOR_POSE (zero setpoints until a fresh valid pose from an obeying vehicle; while
the link says the vehicle is not ready — a booting autopilot refusing to arm — for up to
``ready_timeout_s``, its reason on the status line; once ready, ``pose_wait_timeout_s``
more) → TRACKING →
FINISHED (the trajectory's duration is over: brake to zero, hold ``finish_hold_s``, exit).

The trajectory's clock is the service's own: the local receive time of the poses since
tracking began (paused during failsafes), never the time a sender wrote on them.

FAILSAFE is entered from TRACKING when the pose is older than ``pose_timeout_s``, the
controller rejects it, or the link reports itself unhealthy (bus error, vehicle heartbeat
lost, contested counters): the command goes to zero at once, within the deceleration
limits. With ``resume_after_failsafe`` the run resumes when fresh poses return, the
trajectory's clock having been paused meanwhile (the rover picks up where it stopped
instead of racing to catch up); a failsafe *episode* lasts until tracking held
``_STABLE_TRACKING_S``, retries within it wait 0.25–2 s, repeats are reported once, and the
run ends with exit 4 when the episode lasted ``resume_timeout_s``. Without, the run ends with
exit 4 as soon as the rover is stopped (zero command held ``finish_hold_s``).

The obedience monitor (``link.disobedience()``: out of GUIDED, disarmed, a vehicle-reported
fault or e-stop, impersonation) commands zero at once, without a ramp, and ends the run
(exit 4), in TRACKING and in FAILSAFE alike (the operator's word sticks) — or, with
``resume_when_obeyed``, is a failsafe that resumes once the vehicle obeys again.
``max_run_s`` bounds a run in every state (exit 4).

A link that stays unhealthy in failsafe is reopened on its own thread (opening waits for
the vehicle): the loop keeps its rate and keeps sending zero meanwhile; identical warnings
("setpoint not sent: ...") are throttled with a count.

When the run ends the link's :meth:`~rover_driver.links.base.Link.finish` leaves the
vehicle as configured (MAVLink ``on_finish``: HOLD, then disarm once stopped).

Every transition is logged with its reason (a failsafe at WARNING). A stop request
(SIGINT/SIGTERM/SIGHUP) brakes within the limits, sends zero setpoints and returns; an
exception anywhere in the loop sends zero setpoints (bounded, best effort), is recorded
and propagates.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

from rover_driver.clock import Clock, LockStepClock
from rover_driver.control.cycle import ControlCycle, ControlRow
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams, within_limits
from rover_driver.control.trajectories import Anchored, Trajectory
from rover_driver.errors import HostError, LinkError
from rover_driver.links.base import Link, LinkHealth, PoseSample
from rover_driver.params import param
from rover_driver.throttle import ThrottledLog
from rover_driver.tracking import TrackingStats, TrackingTrace
from rover_driver.types import DriverState, Pose2D, Twist, VehicleLimit, WheelSpeeds

log = logging.getLogger(__name__)

#: how often the driver's state goes to the vehicle (CAN heartbeat; MAVLink sends 1 Hz)
_STATUS_PERIOD_S = 0.1
#: periods of zero setpoints sent after braking, before the link is closed
_FINAL_ZERO_PERIODS = 3
#: tracking this long without a failsafe ends a failsafe episode
_STABLE_TRACKING_S = 1.0
#: an emergency stop (an exception in the loop) sends zero setpoints this many times ...
_EMERGENCY_ZERO_SENDS = 5
#: ... this far apart (s): bounded in time, and spread so one lost frame does not matter
_EMERGENCY_ZERO_SPACING_S = 0.02
#: at the end of a run, wait at most this long for a reconnect that is still running
_RECONNECT_JOIN_S = 2.0
#: an identical 'link not ready' is said again at most this often while it waits (s)
_OPEN_REPEAT_S = 10.0
#: how the log's events begin that end a run which never reached the vehicle (``info`` and
#: ``report`` read a run's end from them, as from its last ``-> FINISHED`` transition)
LINK_FAILED_EVENT = "link failed"
STOPPED_WAITING_EVENT = "stopped while waiting for the vehicle"
EMERGENCY_STOP_EVENT = "emergency stop"
ENDING_EVENTS = (LINK_FAILED_EVENT, STOPPED_WAITING_EVENT, EMERGENCY_STOP_EVENT)
#: states in which a late period is not an overrun: nothing is being controlled yet
_NOT_YET_RUNNING = (DriverState.WAITING_FOR_LINK, DriverState.WAITING_FOR_POSE)
#: the status line's name for WAITING_FOR_POSE while the vehicle is not ready
WAITING_FOR_VEHICLE = "WAITING_FOR_VEHICLE"


#: builds the run's control cycle (again when the vehicle's own limits tighten the config's)
CycleFactory = Callable[[Trajectory, ControllerParams, VehicleParams, float], ControlCycle]


def _doubling_s(attempt: int, *, first_s: float, cap_s: float) -> float:
    """The wait before retry ``attempt`` (1, 2, 3, ...): ``first_s``, doubling, at most
    ``cap_s`` — the reconnect backoff and the failsafe's resume holdoff."""
    return min(first_s * 2.0 ** (attempt - 1), cap_s)


@dataclass(frozen=True, slots=True)
class ServiceParams:
    """``[service]``: loop rate, timeouts and the failsafe policy."""

    rate_hz: float = param(100.0, unit="Hz", ge=10.0, le=1000.0, description="control loop rate")
    clock: str = param(
        "realtime",
        choices=("realtime", "lockstep"),
        description="lockstep: simulated time, only with the in-process simulator",
    )
    trigger: str = param(
        "timer",
        choices=("timer", "pose"),
        description="timer: fixed-rate absolute deadlines; pose: run as soon as a new pose "
        "arrives (and at least at rate_hz)",
    )
    max_trigger_rate_hz: float = param(
        250.0,
        unit="Hz",
        ge=10.0,
        le=2000.0,
        description="trigger = pose: at most this many periods per second, however fast poses come",
    )
    pose_timeout_s: float = param(
        0.2, unit="s", gt=0.0, le=10.0, description="a pose older than this: failsafe"
    )
    pose_latency_s: float = param(
        0.0,
        unit="s",
        ge=0.0,
        le=1.0,
        description="the link's constant delay from a pose's measurement to its fastest "
        "arrival (what its timestamps cannot show): added to the age the link measures from "
        "the pose's timestamp; the controller pairs the pose with the reference of its "
        "measurement time and propagates it over its age (pose-age compensation)",
    )
    resume_after_failsafe: bool = param(
        True, description="resume when fresh poses return; false: stop the run (exit 4)"
    )
    resume_timeout_s: float = param(
        30.0,
        unit="s",
        gt=0.0,
        le=3600.0,
        description="in failsafe, wait this long for fresh poses, then stop the run (exit 4)",
    )
    resume_when_obeyed: bool = param(
        False,
        description="the vehicle stopped obeying (left GUIDED, disarmed, e-stop, fault, "
        "impersonation): false: end the run (exit 4) once stopped; true: resume when it obeys "
        "again, the trajectory's clock paused meanwhile",
    )
    max_run_s: float = param(
        0.0,
        unit="s",
        ge=0.0,
        le=1e6,
        description="end the run (exit 4) after this long in any state; 0: twice the "
        "trajectory's duration + 60 s + ready_timeout_s",
    )
    link_timeout_s: float = param(
        30.0, unit="s", ge=0.0, le=3600.0, description="keep trying to open the link this long"
    )
    pose_wait_timeout_s: float = param(
        30.0,
        unit="s",
        gt=0.0,
        le=3600.0,
        description="wait this long for the first pose once the vehicle is ready",
    )
    ready_timeout_s: float = param(
        120.0,
        unit="s",
        gt=0.0,
        le=3600.0,
        description="wait this long for a vehicle that says it is not ready (booting, arming "
        "refused): a cold ArduPilot needs ~45 s",
    )
    finish_hold_s: float = param(
        0.5, unit="s", ge=0.0, le=60.0, description="hold still this long after the end"
    )
    reconnect_after_s: float = param(
        2.0,
        unit="s",
        gt=0.0,
        le=600.0,
        description="in failsafe with the link unhealthy this long, reopen it (backoff 1–10 s)",
    )


def far_start(trajectory: Trajectory, pose: Pose2D, max_distance_m: float) -> str:
    """Why tracking must not start: the rover farther than ``max_distance_m`` (0: no limit)
    from where the trajectory starts (it would drive there at full speed), or ""."""
    start = trajectory.sample(0.0)
    distance_m = math.hypot(pose.x - start.x, pose.y - start.y)
    if max_distance_m <= 0.0 or not distance_m > max_distance_m:
        return ""
    return (
        f"the rover is {distance_m:.1f} m from the trajectory's start ({start.x:.2f}, "
        f"{start.y:.2f}), more than [trajectory] max_start_distance_m = {max_distance_m:g}: "
        'drive it closer, set [trajectory] anchor = "start_pose", or raise the limit'
    )


class ExitReason(IntEnum):
    """How a run ended; the values are ``rover-driver run``'s exit codes."""

    FINISHED = 0  # the trajectory is done (or a stop was requested)
    LINK_FAILED = 3  # the link could not be opened, or no pose ever came
    FAILSAFE_STOP = 4  # a failsafe stop that ended the run: not allowed to resume, or the
    # vehicle did not come back within resume_timeout_s (or a start too far to drive to)


class Recorder(Protocol):
    """Where the service hands what it does (the MCAP recorder implements it)."""

    def record(self, row: ControlRow) -> None: ...
    def event(self, now_s: float, text: str, level: str = "info") -> None: ...
    def vehicle(self, vehicle: VehicleParams) -> None: ...
    def plan(self, now_s: float, start: Pose2D, points: list[tuple[float, float]]) -> None: ...
    def health(self, now_s: float, health: LinkHealth) -> None: ...
    def close(self) -> None: ...


class NullRecorder:
    def record(self, row: ControlRow) -> None:
        del row

    def event(self, now_s: float, text: str, level: str = "info") -> None:
        del now_s, text, level

    def vehicle(self, vehicle: VehicleParams) -> None:
        pass

    def plan(self, now_s: float, start: Pose2D, points: list[tuple[float, float]]) -> None:
        del now_s, start, points

    def health(self, now_s: float, health: LinkHealth) -> None:
        del now_s, health

    def close(self) -> None:
        pass


class PeriodHooks(Protocol):
    """Lets a lock-step simulator take its turn around each period."""

    def before_period(self, now_s: float) -> None: ...
    def after_period(self, now_s: float, dt_s: float) -> None: ...


@dataclass
class LoopStats:
    periods: int = 0
    overruns: int = 0
    failsafes: int = 0
    max_pose_age_s: float = 0.0
    started_s: float = math.nan  # service clock
    ended_s: float = math.nan
    wall_s: float = math.nan  # wall-clock time the run took

    @property
    def loop_rate_hz(self) -> float:
        """Periods per second of the service's clock (simulated time in lock-step)."""
        elapsed = self.ended_s - self.started_s
        return self.periods / elapsed if elapsed > 0 else math.nan

    @property
    def speed_vs_wall_clock(self) -> float:
        """Service-clock seconds per wall-clock second: 1 in real time, more in lock-step."""
        return (self.ended_s - self.started_s) / self.wall_s if self.wall_s > 0 else math.nan


@dataclass
class RunResult:
    reason: ExitReason
    stats: LoopStats
    tracking: TrackingStats
    trace: TrackingTrace | None = None
    transitions: list[tuple[float, DriverState, str]] = field(default_factory=list)
    #: what the mismatch monitor last reported during the run (None: the rover responded
    #: as configured throughout)
    mismatch: str | None = None


@dataclass(frozen=True)
class Status:
    """The one-line status the command line prints at most once a second."""

    state: DriverState
    trajectory_t: float | None
    duration_s: float
    position_error_m: float | None
    pose_age_s: float | None
    loop_rate_hz: float | None  # periods per second since the last status line (None: first)
    overruns: int
    recording_problem: str = ""
    rejected: Mapping[str, int] = field(default_factory=dict)  # the link's, by reason
    failsafes: int = 0
    waiting_for: str = ""  # WAITING_FOR_POSE: what for (e.g. the vehicle's arming refusal)
    mismatch: str = ""  # the mismatch monitor's report while the rover departs from the config
    vehicle_ready: bool = True  # WAITING_FOR_POSE: False while the link says it is not

    @property
    def state_name(self) -> str:
        """The state as the line shows it: WAITING_FOR_POSE is WAITING_FOR_VEHICLE while
        the vehicle is not ready (poses may arrive: ArduPilot not yet GUIDED and armed).
        The state itself, in the log and on the wire, stays WAITING_FOR_POSE."""
        if self.state is DriverState.WAITING_FOR_POSE and not self.vehicle_ready:
            return WAITING_FOR_VEHICLE
        return self.state.name

    def line(self) -> str:
        t = "-" if self.trajectory_t is None else f"{self.trajectory_t:7.2f}"
        err = "-" if self.position_error_m is None else f"{self.position_error_m:.3f} m"
        age = "-" if self.pose_age_s is None else f"{self.pose_age_s * 1000:.0f} ms"
        rate = "-" if self.loop_rate_hz is None else f"{self.loop_rate_hz:.1f} Hz"
        line = (
            f"{self.state_name:<16} t {t}/{self.duration_s:g} s  error {err}  pose age {age}  "
            f"loop {rate}  overruns {self.overruns}  failsafes {self.failsafes}  "
            f"rejected {self._rejected_text()}"
        )
        if self.waiting_for:
            line += f"  waiting: {self.waiting_for}"
        if self.mismatch:
            line += f"  MISMATCH: {self.mismatch}"
        return line + (f"  RECORDING: {self.recording_problem}" if self.recording_problem else "")

    def _rejected_text(self) -> str:
        """``0``, or the total and the three commonest reasons: ``12 (clock_skew 10, ...)``."""
        total = sum(self.rejected.values())
        if not total:
            return "0"
        top = sorted(self.rejected.items(), key=lambda item: (-item[1], item[0]))[:3]
        return f"{total} (" + ", ".join(f"{name} {count}" for name, count in top) + ")"


class Service:
    """Runs one trajectory over one link. Build it, call :meth:`run`, read the result."""

    def __init__(
        self,
        link: Link,
        trajectory: Trajectory,
        duration_s: float,
        *,
        controller: ControllerParams,
        vehicle: VehicleParams,
        params: ServiceParams,
        clock: Clock,
        anchor: str = "absolute",
        max_start_distance_m: float = 0.0,
        hooks: PeriodHooks | None = None,
        recorder: Recorder | None = None,
        on_status: Callable[[Status], None] | None = None,
        status_interval_s: float = 1.0,
        keep_trace: bool = False,
        recording_problem: Callable[[], str] | None = None,
        cycle_factory: CycleFactory = ControlCycle,
    ) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"duration_s must be finite and > 0, got {duration_s!r}")
        if params.trigger == "pose" and isinstance(clock, LockStepClock):
            raise ValueError("trigger 'pose' needs a real-time clock")
        self.link = link
        self.trajectory = trajectory
        self.duration_s = duration_s
        self.params = params
        self.clock = clock
        self.anchor = anchor
        self.max_start_distance_m = max_start_distance_m
        self.hooks = hooks
        self.recorder = recorder or NullRecorder()
        self.on_status = on_status
        self.status_interval_s = status_interval_s
        self.keep_trace = keep_trace
        self.recording_problem = recording_problem or (lambda: "")
        self._period_s = 1.0 / params.rate_hz
        self.controller = controller
        self.vehicle = vehicle  # the config's, until the vehicle's own limits tighten it
        self._cycle_factory = cycle_factory  # ControlCycle; identify's ExcitationCycle
        self._cycle = cycle_factory(trajectory, controller, vehicle, self._period_s)
        self._stop_requested = False
        self._state = DriverState.WAITING_FOR_LINK
        self._result = RunResult(ExitReason.FINISHED, LoopStats(), TrackingStats())
        self._rows: list[ControlRow] = []
        # tracking bookkeeping: the trajectory's clock is the service's own (the local
        # receive time of the poses), never the time a sender writes on them
        self._t0_local: float | None = None  # local time at trajectory time 0
        self._paused_at: float | None = None  # trajectory time when the failsafe began
        self._last_trajectory_t: float | None = None  # of the last tracked period
        self._state_since = 0.0
        self._reconnects = 0
        self._next_reconnect_s = -math.inf
        self._max_run_s = params.max_run_s or 2.0 * duration_s + 60.0 + params.ready_timeout_s
        self._reconnecting: threading.Thread | None = None
        self._closing = False  # the run is over: the link stays closed
        self._ready_since: float | None = None  # when the link first said it was ready
        self._throttled = ThrottledLog(log)
        self._run_started_s = 0.0
        # a failsafe episode: from the first failsafe until tracking held _STABLE_TRACKING_S
        self._episode_since_s: float | None = None
        self._episode_failsafes = 0
        self._last_failsafe_reason = ""
        self._repeat_failsafe = False
        self._waiting_for = ""  # what the first pose is waiting on (logged once)
        self._mismatch = False  # the mismatch monitor's last verdict seen

    # --- control ------------------------------------------------------------------------

    def request_stop(self) -> None:
        """Ask the loop to brake and return (safe to call from a signal handler)."""
        self._stop_requested = True
        self.clock.interrupt()
        self.link.interrupt_open()  # a link still waiting for the vehicle gives up

    @property
    def state(self) -> DriverState:
        return self._state

    @property
    def ever_tracked(self) -> bool:
        """The run reached TRACKING at least once (its log holds a tracking run)."""
        return any(state is DriverState.TRACKING for _, state, _ in self._result.transitions)

    def run(self) -> RunResult:
        """Run to the end. Every way out sends the vehicle a stop: the loop's own end
        brakes and sends zero; an exception from anywhere in it sends zero setpoints (best
        effort, bounded in time), is logged and recorded with its reason, and propagates."""
        stats = self._result.stats
        stats.started_s = self._run_started_s = self.clock.now()
        wall_start = time.monotonic()
        try:
            if not self._open_link():
                if self._stop_requested:  # asked to stop while it waited: a clean end
                    text = f"{STOPPED_WAITING_EVENT} (stop requested)"
                    log.info("%s", text)
                    self.recorder.event(self.clock.now(), text)
                    self._result.reason = ExitReason.FINISHED
                else:
                    self._result.reason = ExitReason.LINK_FAILED
                return self._result
            self._plan_within(self.link.vehicle_limits())
            self._enter(DriverState.WAITING_FOR_POSE, "link open")
            self._loop()
        except HostError as exc:  # the link never opened: there is nothing to stop
            self.recorder.event(self.clock.now(), f"{LINK_FAILED_EVENT}: {exc}", "error")
            raise
        except BaseException as exc:
            self._emergency_stop(exc)
            raise
        finally:
            stats.ended_s = self.clock.now()
            stats.wall_s = time.monotonic() - wall_start
            self._final_health()
            self._closing = True  # a reconnect that opens the link after this closes it
            if self._reconnecting is not None:
                self._reconnecting.join(_RECONNECT_JOIN_S)  # bounded: it may be waiting
            self._finish_link()
            self.link.close()
            self.recorder.close()
        if self.keep_trace and self._rows:
            self._result.trace = TrackingTrace.from_rows(self._rows)
        return self._result

    # --- the loop -----------------------------------------------------------------------

    def _open_link(self) -> bool:
        """Open the link, retrying each second up to ``link_timeout_s``: said at once (what
        it waits for and where), then each failure once, and the same one again only every
        ``_OPEN_REPEAT_S`` with how many it held back."""
        deadline = self.clock.now() + self.params.link_timeout_s
        log.info(
            "opening the link to the vehicle: %s (up to %g s)",
            self.link.describe(),
            self.params.link_timeout_s,
        )
        waits = ThrottledLog(log, _OPEN_REPEAT_S, self.clock.now)
        while not self._stop_requested:
            try:
                self.link.open()
                return True
            except LinkError as exc:
                if self._stop_requested:  # the stop interrupted the wait: not a failure
                    return False
                if self.clock.now() >= deadline:
                    log.error("giving up on the link: %s", exc)
                    self.recorder.event(self.clock.now(), f"{LINK_FAILED_EVENT}: {exc}")
                    return False
                waits.warning(f"link not ready ({exc}); retrying each second")
                self.clock.sleep_until(self.clock.now() + 1.0)
        return False

    def _plan_within(self, limits: tuple[VehicleLimit, ...]) -> None:
        """Plan with the tighter of the config's limits and the vehicle's own (read as the
        link opened), before the first period: each one it tightens said once, and the
        vehicle planned with recorded so that a replay plans with the same."""
        vehicle, lines = within_limits(self.vehicle, limits)
        for line in lines:
            log.info("%s", line)
            self.recorder.event(self.clock.now(), line)
        if vehicle != self.vehicle:
            self.vehicle = vehicle
            self._cycle = self._cycle_factory(
                self.trajectory, self.controller, vehicle, self._period_s
            )
            self.recorder.vehicle(vehicle)

    def _loop(self) -> None:
        stats = self._result.stats
        start = self.clock.now()
        stats.started_s = start  # the loop's rate counts from here, not from opening the link
        k = 0
        last_send_s = start - self._period_s
        last_status_s = -math.inf
        last_status_periods = 0
        last_status_sent_s = -math.inf
        zero_periods_left = _FINAL_ZERO_PERIODS
        while True:
            now = self.clock.now()
            if self.hooks is not None:
                self.hooks.before_period(now)
            row = self._step(now, now - last_send_s)
            last_send_s = now
            self._send(row)
            if row.tracked:
                self._result.tracking.add(row)
                if self.keep_trace:
                    self._rows.append(row)
            if now - last_status_sent_s >= _STATUS_PERIOD_S:
                self.link.send_status(self._state)
                last_status_sent_s = now
            self.recorder.record(row)
            stats.periods += 1
            if self.hooks is not None:
                self.hooks.after_period(now, self._period_s)
            if now - last_status_s >= self.status_interval_s:
                rate_hz = (
                    (stats.periods - last_status_periods) / (now - last_status_s)
                    if math.isfinite(last_status_s) and now > last_status_s
                    else None
                )
                last_status_s, last_status_periods = now, stats.periods
                health = self.link.health()
                self.recorder.health(now, health)
                self._report_status(self._status(now, row, rate_hz, health))
            if self._done(row):
                zero_periods_left -= 1
                if zero_periods_left <= 0:
                    return
            if self.params.trigger == "pose":
                # run again as soon as a newer pose arrives, or one period from now at the
                # latest (the failsafe checks still run at rate_hz without poses), but never
                # sooner than 1/max_trigger_rate_hz after this period: a pose flood cannot
                # make a setpoint flood
                self.clock.sleep_until(now + 1.0 / self.params.max_trigger_rate_hz)
                newest = row.pose_t if row.pose_t is not None else -math.inf
                self.link.wait_for_new_pose(newest, now + self._period_s)
                continue
            k = self._sleep_to_next_deadline(start, k + 1)

    def _sleep_to_next_deadline(self, start: float, k: int) -> int:
        """Sleep until deadline ``k`` (``start + k·T``) or, when it has passed already, the
        next one after now, counting the miss as an overrun; the ``k`` slept to."""
        after = self.clock.now()
        if after > start + k * self._period_s:
            missed = math.floor((after - start) / self._period_s) + 1 - k
            if self._state not in _NOT_YET_RUNNING:  # waiting costs the vehicle nothing
                self._result.stats.overruns += 1
            k += missed
        self.clock.sleep_until(start + k * self._period_s)
        return k

    def _step(self, now: float, loop_dt_s: float) -> ControlRow:
        """Decide the state and run this period through the control cycle."""
        sample = self.link.latest_pose()
        pose = None if sample is None else sample.pose
        age = None if sample is None else now - sample.received_s
        stats = self._result.stats
        if age is not None:
            stats.max_pose_age_s = max(stats.max_pose_age_s, age)
        usable = (
            sample is not None
            and age is not None
            and age <= self.params.pose_timeout_s
            and sample.pose.is_finite()
        )
        link_problem = self.link.problem()
        disobedience = self.link.disobedience()
        good = sample if usable and not link_problem and not disobedience else None
        if self._stop_requested:
            self._enter(DriverState.FINISHED, "stop requested")
        elif now - self._run_started_s > self._max_run_s and self._state is not (
            DriverState.FINISHED
        ):
            self._result.reason = ExitReason.FAILSAFE_STOP
            self._enter(DriverState.FINISHED, f"run-time limit {self._max_run_s:g} s reached")
        if self._state is DriverState.WAITING_FOR_POSE:
            self._await_first_pose(now, good, link_problem or disobedience)
        elif self._state is DriverState.FAILSAFE:
            self._in_failsafe(now, good, disobedience)
        if self._state is DriverState.TRACKING:
            if disobedience:
                self._vehicle_disobeys(disobedience)
            elif sample is None or not usable:
                why = "no pose" if sample is None else "invalid pose"
                if age is not None and age > self.params.pose_timeout_s:
                    why = f"pose {age:.3f} s old (limit {self.params.pose_timeout_s:g} s)"
                self._failsafe(why)
            elif link_problem:
                self._failsafe(f"link unhealthy: {link_problem}")
            else:
                assert good is not None
                return self._track_step(now, good, loop_dt_s)
        return self._cycle.hold(
            self._run_t(now),
            self._state.name,
            pose,
            None if sample is None else self._measured_age(now, sample),
            loop_dt_s,
            at_once=bool(disobedience),
        )

    def _measured_age(self, now: float, sample: PoseSample) -> float:
        """How long ago the pose was measured: since its timestamp, mapped to the local
        clock by the link, says it was measured, plus the link's constant latency."""
        return now - sample.measured_s + self.params.pose_latency_s

    def _track_step(self, now: float, sample: PoseSample, loop_dt_s: float) -> ControlRow:
        assert self._t0_local is not None
        pose = sample.pose
        # the trajectory time at which the pose was measured, and its age on the local clock
        trajectory_t = sample.measured_s - self._t0_local - self.params.pose_latency_s
        measured_age = self._measured_age(now, sample)
        if trajectory_t >= self.duration_s or self._cycle.done:
            self._enter(DriverState.FINISHED, f"trajectory done at t = {trajectory_t:.3f} s")
            return self._cycle.hold(
                self._run_t(now), self._state.name, pose, measured_age, loop_dt_s
            )
        row = self._cycle.track(self._run_t(now), pose, measured_age, trajectory_t, loop_dt_s)
        self._last_trajectory_t = trajectory_t
        if bool(row.mismatch) != self._mismatch:
            self._report_mismatch(now, bool(row.mismatch))
        if not row.valid:
            self._failsafe("the controller rejected the pose or reference")
            return row._replace(state=self._state.name)
        if row.diverging:
            self._failsafe(self._divergence_reason(row))
            return row._replace(state=self._state.name)
        if self._episode_since_s is not None and now - self._state_since >= _STABLE_TRACKING_S:
            log.info("tracking held %g s: the failsafe episode is over", _STABLE_TRACKING_S)
            self._episode_since_s, self._episode_failsafes = None, 0
        return row

    def _report_mismatch(self, now: float, mismatch: bool) -> None:
        """The mismatch monitor's verdict changed: said once each way (log and events), and
        kept for the run's summary."""
        self._mismatch = mismatch
        report = self._cycle.mismatch_report
        if mismatch and report is not None:
            self._result.mismatch = report
            log.warning("%s; tracking on in the robust fallback", report)
            self.recorder.event(self._run_t(now), report, "warning")
        elif not mismatch:
            text = "the rover responds as configured again: the fallback is over"
            log.info(text)
            self.recorder.event(self._run_t(now), text)

    def _divergence_reason(self, row: ControlRow) -> str:
        """Why a growing tracking error stopped the run, with what the monitor measured."""
        assert row.x is not None and row.y is not None
        assert row.x_ref is not None and row.y_ref is not None
        error_m = math.hypot(row.x - row.x_ref, row.y - row.y_ref)
        reason = self._cycle.divergence_reason or (
            f"tracking error {error_m:.2f} m and growing: the rover cannot follow the "
            "reference (slower, or more limited, than [vehicle] and [controller] say)"
        )
        report = self._cycle.mismatch_report
        return reason if report is None else f"{reason}; {report}"

    def _run_t(self, now: float) -> float:
        """Service clock time since the run started (the rows' ``t``)."""
        return now - self._result.stats.started_s

    def _await_first_pose(self, now: float, sample: PoseSample | None, waiting_for: str) -> None:
        not_ready = self.link.readiness()
        if sample is not None and not not_ready:
            self._start_tracking(sample)
            return
        waiting_for = not_ready or waiting_for
        if waiting_for and waiting_for != self._waiting_for:
            log.info("waiting for the first pose: %s", waiting_for)
            self.recorder.event(now, f"waiting: {waiting_for}")
        self._waiting_for = waiting_for
        why = f" (last: {self._waiting_for})" if self._waiting_for else ""
        if not_ready:
            if now - self._state_since > self.params.ready_timeout_s:
                self._result.reason = ExitReason.LINK_FAILED
                self._enter(
                    DriverState.FINISHED,
                    f"vehicle not ready within {self.params.ready_timeout_s:g} s{why}",
                )
            return
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since > self.params.pose_wait_timeout_s:
            self._result.reason = ExitReason.LINK_FAILED
            self._enter(
                DriverState.FINISHED,
                f"no pose within {self.params.pose_wait_timeout_s:g} s{why}",
            )

    def _in_failsafe(self, now: float, good: PoseSample | None, disobedience: str) -> None:
        """A period in FAILSAFE: a vehicle that stops obeying now ends the run as it does
        while tracking (the operator's HOLD is not forgotten because the driver was already
        stopped); otherwise resume when a good pose allows (none while it disobeys)."""
        if disobedience and not self.params.resume_when_obeyed:
            self._vehicle_disobeys(disobedience)
        else:
            self._consider_resuming(now, good)

    def _consider_resuming(self, now: float, sample: PoseSample | None) -> None:
        if not self.params.resume_after_failsafe:
            self._result.reason = ExitReason.FAILSAFE_STOP
            self._enter(DriverState.FINISHED, "failsafe stop (resume_after_failsafe = false)")
            return
        if sample is not None and now - self._state_since >= self._resume_holdoff_s():
            self._resume(sample)
            return
        self._maybe_reconnect(now)
        if self._state is not DriverState.FAILSAFE:
            return
        episode_since = self._episode_since_s  # set by every failsafe
        assert episode_since is not None
        if now - episode_since > self.params.resume_timeout_s:
            self._result.reason = ExitReason.FAILSAFE_STOP
            self._enter(
                DriverState.FINISHED,
                f"no steady tracking for {self.params.resume_timeout_s:g} s in failsafe "
                f"({self._episode_failsafes} failsafes, last: {self._last_failsafe_reason})",
            )

    def _resume_holdoff_s(self) -> float:
        """How long a failsafe waits before resuming: at once the first time in an episode,
        then 0.25, 0.5, 1, 2, 2, ... s, so a fault that comes straight back (a reference the
        controller always rejects) cannot flip the state every period."""
        repeats = self._episode_failsafes - 1
        return 0.0 if repeats <= 0 else _doubling_s(repeats, first_s=0.25, cap_s=2.0)

    def _maybe_reconnect(self, now: float) -> None:
        """Reopen a link that stayed unhealthy in failsafe, with backoff 1, 2, 4, 8, 10 s.

        Opening can block (a MAVLink link waits for the heartbeat), so it runs on its own
        thread and the loop keeps its rate, commanding zero; one attempt at a time."""
        if not self.link.problem() or now - self._state_since < self.params.reconnect_after_s:
            return
        if now < self._next_reconnect_s:
            return
        if self._reconnecting is not None and self._reconnecting.is_alive():
            return  # the last attempt is still waiting for the vehicle
        self._reconnects += 1
        self._next_reconnect_s = now + _doubling_s(self._reconnects, first_s=1.0, cap_s=10.0)
        self.recorder.event(now, f"reconnecting the link (attempt {self._reconnects})", "warning")
        log.warning("link unhealthy in failsafe: reconnecting (attempt %d)", self._reconnects)
        self._reconnecting = threading.Thread(
            target=self._reopen_link, name="link reconnect", daemon=True
        )
        self._reconnecting.start()
        if isinstance(self.clock, LockStepClock):
            self._reconnecting.join()  # lock-step: nothing moves while the link reopens

    def _reopen_link(self) -> None:
        """Close and reopen the link (its own thread: opening waits for the vehicle; a split
        link reopens the half that is unhealthy)."""
        try:
            self.link.reopen()
        except LinkError as exc:
            self._throttled.warning(f"reconnect failed: {exc}")
        except Exception as exc:  # the thread must not die silently
            log.error("reconnect failed unexpectedly: %s", exc)
        if self._closing:  # the run ended while the link was opening: it stays closed
            self.link.close()

    # --- states -------------------------------------------------------------------------

    def _enter(self, state: DriverState, reason: str, *, quiet: bool = False) -> None:
        """Change state; logged and recorded with its reason unless ``quiet`` (a repeat
        within one failsafe episode: it is counted, and reported once)."""
        if state is self._state:
            return
        now = self.clock.now()
        if not quiet:
            level_no = logging.WARNING if state is DriverState.FAILSAFE else logging.INFO
            log.log(level_no, "%s → %s: %s", self._state.name, state.name, reason)
            self._result.transitions.append((now, state, reason))
            level = "warning" if state is DriverState.FAILSAFE else "info"
            self.recorder.event(now, f"{self._state.name} -> {state.name}: {reason}", level)
        self._state = state
        self._state_since = now

    def _start_tracking(self, sample: PoseSample) -> None:
        pose = sample.pose
        active = self.trajectory
        if self.anchor == "start_pose":
            active = Anchored(self.trajectory, pose.x, pose.y, pose.theta)
        elif far := far_start(active, pose, self.max_start_distance_m):
            self._result.reason = ExitReason.FAILSAFE_STOP
            self._enter(DriverState.FINISHED, far)
            return
        self._t0_local = sample.measured_s
        self._last_trajectory_t = None
        self._cycle.restart(active)
        self._enter(DriverState.TRACKING, f"first pose at ({pose.x:.3f}, {pose.y:.3f})")
        count = 500
        path = [active.sample(self.duration_s * k / count) for k in range(count + 1)]
        self.recorder.plan(self.clock.now(), pose, [(r.x, r.y) for r in path])

    def _failsafe(self, reason: str) -> None:
        stats = self._result.stats
        stats.failsafes += 1
        if self._episode_since_s is None:
            self._episode_since_s, self._episode_failsafes = self.clock.now(), 0
        self._episode_failsafes += 1
        repeat = self._episode_failsafes > 1 and reason == self._last_failsafe_reason
        if self._episode_failsafes == 2 and repeat:
            log.warning("failsafe again for the same reason; repeats are counted, not logged")
        self._last_failsafe_reason, self._repeat_failsafe = reason, repeat
        self._paused_at = self._last_trajectory_t
        self._enter(DriverState.FAILSAFE, reason, quiet=repeat)

    def _vehicle_disobeys(self, why: str) -> None:
        """The obedience monitor fired: the vehicle left GUIDED, was disarmed, reports a
        fault or e-stop, or somebody else drives it. The command is zero at once; the run
        ends (exit 4) unless ``resume_when_obeyed``, when it is a failsafe like any other
        and resumes, the trajectory's clock paused, once the vehicle obeys again."""
        if self.params.resume_when_obeyed:
            self._failsafe(f"vehicle not obeying: {why}")
            return
        self._result.stats.failsafes += 1
        self._result.reason = ExitReason.FAILSAFE_STOP
        self._enter(
            DriverState.FINISHED, f"vehicle not obeying: {why} (resume_when_obeyed = false)"
        )

    def _resume(self, sample: PoseSample) -> None:
        paused_at = self._paused_at or 0.0
        self._t0_local = sample.measured_s - paused_at  # the trajectory's clock was paused
        self._last_trajectory_t = None
        self._cycle.restart()
        self._enter(
            DriverState.TRACKING,
            f"fresh poses again; resuming at t = {paused_at:.3f} s",
            quiet=self._repeat_failsafe,
        )

    def _done(self, row: ControlRow) -> bool:
        if self._state is not DriverState.FINISHED:
            return False
        stopped = row.v == 0.0 and row.omega == 0.0
        held = self.clock.now() - self._state_since >= (
            0.0 if self._stop_requested else self.params.finish_hold_s
        )
        return stopped and held

    # --- output -------------------------------------------------------------------------

    def _send(self, row: ControlRow) -> None:
        try:
            if self.link.command_type is WheelSpeeds:
                self.link.send(WheelSpeeds(row.wheel_left, row.wheel_right))
            else:
                self.link.send(Twist(row.v, row.omega))
        except LinkError as exc:
            if self._throttled.warning(f"setpoint not sent: {exc}"):  # repeats: counted
                self.recorder.event(self.clock.now(), f"setpoint not sent: {exc}", "warning")

    def _emergency_stop(self, exc: BaseException) -> None:
        """Something broke inside the loop: zero setpoints to the vehicle, best effort and
        bounded in time (never raises), and the reason in the log."""
        why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        # (logging never raises: a handler that fails reports it and carries on)
        log.error("the loop stopped on an unexpected error (%s): sending zero setpoints", why)
        zero: Twist | WheelSpeeds = (
            WheelSpeeds(0.0, 0.0) if self.link.command_type is WheelSpeeds else Twist(0.0, 0.0)
        )
        for attempt in range(_EMERGENCY_ZERO_SENDS):
            try:
                self.link.send(zero)
                if attempt == 0:
                    self.link.send_status(DriverState.FAILSAFE)
            except Exception:  # best effort: try the next one
                continue
            finally:
                time.sleep(_EMERGENCY_ZERO_SPACING_S)
        self._result.stats.failsafes += 1
        with contextlib.suppress(Exception):
            self.recorder.event(self.clock.now(), f"{EMERGENCY_STOP_EVENT}: {why}", "error")

    def _finish_link(self) -> None:
        """The link's end-of-run policy (MAVLink ``on_finish``); never raises."""
        try:
            self.link.finish()
        except Exception as exc:
            log.warning("finishing the link failed: %s", exc)

    def _final_health(self) -> None:
        """The link's health as the run ends, so the log's last record is not a second old."""
        try:
            self.recorder.health(self.clock.now(), self.link.health())
        except Exception as exc:  # the recorder reports its own trouble
            log.warning("final health record not written: %s", exc)

    def _report_status(self, status: Status) -> None:
        """Hand the status line on; a status reader that fails (a closed pipe, anything
        else) is dropped, never allowed to stop the loop."""
        if self.on_status is None:
            return
        try:
            self.on_status(status)
        except Exception as exc:
            self.on_status = None
            log.warning("status output failed (%s); no more status lines", exc)

    def _status(
        self, now: float, row: ControlRow, loop_rate_hz: float | None, health: LinkHealth
    ) -> Status:
        error = None
        if row.x is not None and row.y is not None and row.x_ref is not None:
            assert row.y_ref is not None
            error = math.hypot(row.x - row.x_ref, row.y - row.y_ref)
        stats = self._result.stats
        return Status(
            state=self._state,
            trajectory_t=row.trajectory_t,
            duration_s=self.duration_s,
            position_error_m=error,
            pose_age_s=row.pose_age_s,
            loop_rate_hz=loop_rate_hz,
            overruns=stats.overruns,
            recording_problem=self.recording_problem(),
            rejected=health.rejected,
            failsafes=stats.failsafes,
            waiting_for=self._waiting_for if self._state is DriverState.WAITING_FOR_POSE else "",
            mismatch=self._cycle.mismatch_report or "",
            vehicle_ready=self._state is not DriverState.WAITING_FOR_POSE
            or not self.link.readiness(),
        )
