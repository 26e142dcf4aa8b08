"""One control period, written once: reference at the pose's time → controller → limiter →
command + one typed :class:`ControlRow`.

The service, the offline simulation, the simulation over a link and the replay of a log
all run their periods through :class:`ControlCycle`, so "replay equals the service" holds
by construction: fed the recorded poses, references and loop times, the cycle computes the
recorded commands bit for bit. The batch simulator (:mod:`rover_driver.control.batch`) is
its vectorised twin, tested equal step for step.

Time: the controller steps with the elapsed *measurement* time of the poses (the first
step after :meth:`ControlCycle.restart` with ``period_s``); the limiter with the elapsed
*loop* time ``loop_dt_s`` the caller measured.

Pose age (``full`` mode, ``pose_age_compensation``): ``pose_age_s`` is how long ago, on the
caller's clock ``t``, the pose was measured, and ``trajectory_t`` the trajectory time of
that measurement. The cycle keeps every command it returned
(:class:`~rover_driver.control.prediction.CommandHistory`), propagates the pose over its
age with them (plus the heading disturbance the observer estimates) and samples the
reference ``lead_s`` = age (+ half a period with ``half_step_lead``) later, so controller
and reference meet at the time the command acts.

Order within a period (full mode; the batch simulator does the same): the mismatch
monitor takes the raw heading (and sets or lifts the fallback's heading gain, and behind
a measured turn ramp the limiter's and the stopping bound's turn acceleration); the pose
filter predicts the pose from its last estimate with the commands, the observers' d̂ and
ĝ, and blends in the measurement; the heading observer and the speed observer update on
the filtered pose, each frozen by its anti-windup rules (:mod:`~rover_driver.control.
observer`); the filtered pose is propagated over its age, the controller and the limiter
run; the divergence and follow watches see the position error (the batch has neither:
it does not stop).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from rover_driver.control.double_loop import (
    ControllerParams,
    ControlOutput,
    DoubleLoopController,
    HeadingMode,
    turn_accel_gain_scale,
)
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.limiter import CommandLimiter, LimitedCommand
from rover_driver.control.observer import (
    HeadingDisturbanceObserver,
    SpeedScaleObserver,
    speed_steady,
    turn_steady,
)
from rover_driver.control.pose_filter import PoseFilter
from rover_driver.control.prediction import CommandHistory
from rover_driver.control.response_monitor import (
    FOLLOW_WINDOW_S,
    DivergenceWatch,
    FollowWatch,
    ResponseMonitor,
    fallback_gain_scale,
)
from rover_driver.control.trajectories import Trajectory
from rover_driver.types import Pose2D, Reference, Twist


class ControlRow(NamedTuple):
    """One control period as the service ran it and the log records it (``/rover/control``).

    SI units; None where the period did not get that far (no pose yet, not tracking). The
    JSON schema of the log topic is generated from these fields and their types.
    """

    t: float  # service clock, s since the run started
    state: str  # the driver's state at the end of the period (DriverState name)
    loop_dt_s: float  # loop time since the previous period (what the limiter used)
    trajectory_t: float | None  # trajectory time of the pose (tracking periods only)
    pose_t: float | None  # the pose's measurement time (vehicle clock)
    x: float | None
    y: float | None
    theta: float | None
    pose_age_s: float | None  # local time since the pose was measured (see above)
    x_ref: float | None
    y_ref: float | None
    vx_ref: float | None
    vy_ref: float | None
    ax_ref: float | None
    ay_ref: float | None
    x_e: float | None
    y_e: float | None
    theta_e: float | None
    theta_d: float | None
    theta_d_dot: float | None
    u1: float | None
    u2: float | None
    s3: float | None
    valid: bool | None  # the controller accepted pose and reference
    lead_s: float | None  # the reference is this much after trajectory_t (pose-age compensation)
    omega_disturbance: float | None  # the observer's heading disturbance estimate, rad/s
    speed_scale: float | None  # the speed observer's ĝ: the vehicle moves ĝ·v (v/ĝ sent)
    x_lead: float | None  # the reference the controller aimed at, lead_s after trajectory_t
    y_lead: float | None
    vx_lead: float | None
    vy_lead: float | None
    ax_lead: float | None
    ay_lead: float | None
    v_desired: float | None  # the controller's (v, ω), before the limits
    omega_desired: float | None
    v: float  # the command sent, after the limits
    omega: float
    wheel_left: float  # the same command as wheel speeds, rad/s
    wheel_right: float
    saturated: bool  # a speed or wheel limit cut the request
    rate_limited: bool  # an acceleration limit held the command back
    # the mismatch monitor (response_monitor.py): None without it, or outside tracking
    mismatch: bool | None = None  # the rover's turn response departs from the configured
    response_delay_s: float | None = None  # the measured response: dead time, s
    response_lag_s: float | None = None  # and first-order lag, s
    response_ramp_radps2: float | None = None  # or turn-acceleration limit, rad/s² (None: none)
    diverging: bool | None = None  # the error keeps growing above divergence_error_m

    @property
    def pose(self) -> Pose2D | None:
        if self.pose_t is None or self.x is None or self.y is None or self.theta is None:
            return None
        return Pose2D(self.pose_t, self.x, self.y, self.theta)

    @property
    def reference(self) -> Reference | None:
        values = (self.x_ref, self.y_ref, self.vx_ref, self.vy_ref, self.ax_ref, self.ay_ref)
        return _reference_of(self.trajectory_t, values)

    @property
    def lead_reference(self) -> Reference | None:
        """The reference the controller aimed at (pose-age compensation), or None."""
        t, lead = self.trajectory_t, self.lead_s
        values = (self.x_lead, self.y_lead, self.vx_lead, self.vy_lead, self.ax_lead, self.ay_lead)
        return None if t is None or lead is None else _reference_of(t + lead, values)

    @property
    def tracked(self) -> bool:
        """The controller ran on this period's pose (``ControlCycle.track``)."""
        return self.trajectory_t is not None


_NO_POSE: tuple[float | None, ...] = (None,) * 4
_NO_REFERENCE: tuple[float | None, ...] = (None,) * 6
_NO_OUTPUT: tuple[float | bool | None, ...] = (None,) * 20


class ControlCycle:
    """The controller and limiter of one run, and the reference they follow."""

    def __init__(
        self,
        trajectory: Trajectory,
        controller: ControllerParams,
        vehicle: VehicleParams,
        period_s: float,
    ) -> None:
        self.trajectory = trajectory
        self.period_s = period_s
        self._controller = DoubleLoopController(controller, period_s, vehicle.max_yaw_accel_radps2)
        self._vehicle = vehicle
        self._limiter = CommandLimiter(vehicle)
        self._last_pose_t: float | None = None
        full = controller.mode == HeadingMode.FULL.value
        self._compensate = full and controller.pose_age_compensation
        self._half_period_s = 0.5 * period_s if controller.half_step_lead else 0.0
        self._delay_s = controller.actuator_delay_s if self._compensate else 0.0
        self._history = CommandHistory()
        self._observer = (
            HeadingDisturbanceObserver(
                controller.disturbance_observer_radps,
                controller.reset_after_s,
                max_estimate_radps=min(
                    vehicle.max_yaw_rate_radps, controller.disturbance_bound_radps
                ),
            )
            if full and controller.disturbance_observer_radps > 0.0
            else None
        )
        self._speed_observer = (
            SpeedScaleObserver(controller.speed_observer_s, controller.reset_after_s)
            if full and controller.speed_observer_s > 0.0
            else None
        )
        self._monitor = (
            ResponseMonitor(
                controller.actuator_delay_s,
                disturbance_bound_radps=min(
                    vehicle.max_yaw_rate_radps, controller.disturbance_bound_radps
                ),
            )
            if full and controller.response_monitor
            else None
        )
        self._divergence = DivergenceWatch(controller.divergence_error_m if full else 0.0)
        self._follow = FollowWatch(
            controller.follow_error_m if full and self._monitor is not None else 0.0
        )
        self._pose_filter = (
            PoseFilter(
                controller.pose_filter_s, controller.heading_filter_s, controller.reset_after_s
            )
            if full and controller.pose_filter_s > 0.0
            else None
        )
        self._gain_scale = 1.0
        self._ramped_exactly = False  # ... after the configured delay
        self._saturated = False  # the last command was cut by a limit

    def restart(self, trajectory: Trajectory | None = None) -> None:
        """Tracking starts or resumes: forget the controller's history (and follow
        ``trajectory`` from now on, if given). The limiter keeps the last command."""
        if trajectory is not None:
            self.trajectory = trajectory
        self._controller.reset()
        self._last_pose_t = None
        if self._observer is not None:
            self._observer.reset()
        if self._speed_observer is not None:
            self._speed_observer.reset()
        if self._monitor is not None:
            self._monitor.reset()
            self._fall_back(mismatch=False)
        self._divergence.reset()
        self._follow.reset()
        if self._pose_filter is not None:
            self._pose_filter.reset()

    @property
    def done(self) -> bool:
        """The cycle has nothing more to do before the trajectory's end (identify's
        excitation, whose rests wait for the rover: :mod:`.excitation`)."""
        return False

    @property
    def divergence_reason(self) -> str | None:
        """Why the last row was ``diverging``: the error grew, or the fallback did not follow."""
        if self._follow.stalled:
            return (
                f"tracking error {self._follow.mean_m:.2f} m on average over "
                f"{FOLLOW_WINDOW_S:g} s in the mismatch fallback and not shrinking: the rover "
                "cannot follow the reference even slowed down"
            )
        return None  # a growing error: the caller words it (it has the error now)

    @property
    def mismatch_report(self) -> str | None:
        """What the mismatch monitor says while the rover departs from the config."""
        monitor = self._monitor
        return monitor.report() if monitor is not None and monitor.mismatch else None

    def _fall_back(self, mismatch: bool) -> None:
        """Enter, adjust or leave the mismatch fallback: the heading gain below the measured
        response time (and the controller keeps the position gains below it); behind a
        measured turn ramp, the limiter's and the stopping bound's turn acceleration lowered
        to it and the gains within it (the ramp then starts from the turn rate the rover
        has, not the one last sent); the heading observer's estimate, which the lagging
        rover wound up, dropped as it starts (it stays frozen while the mismatch lasts,
        unless the ramp alone, at the configured delay, explains the rover)."""
        monitor, observer = self._monitor, self._observer
        assert monitor is not None
        measured = monitor.measured
        configured = self._vehicle.max_yaw_accel_radps2
        accel = min(configured, measured.ramp_radps2) if mismatch else configured
        limiter = self._limiter
        # the commands, ramped as the rover ramps, are then what it does, unless it was also
        # measured late: only then may the heading observer learn
        ramped = accel < configured
        self._ramped_exactly = (
            ramped and measured.delay_s == monitor.configured.delay_s and measured.lag_s == 0
        )
        if accel != limiter.params.max_yaw_accel_radps2:
            limiter.params = dataclasses.replace(self._vehicle, max_yaw_accel_radps2=accel)
            self._controller.set_yaw_accel(accel)
            if ramped:
                rate = float(monitor.measured_rates_radps()[0])
                limiter.reset(Twist(limiter.last.v, rate))
        if not mismatch:
            self._gain_scale = 1.0
            return
        if self._gain_scale == 1.0 and observer is not None:  # entering
            observer.estimate_radps = observer.rate_radps2 = 0.0
        heading_gain = self._controller.heading_gain
        self._gain_scale = min(
            fallback_gain_scale(heading_gain, measured.delay_s, measured.lag_s),
            turn_accel_gain_scale(heading_gain, accel),
            1.0 - 1e-12,
        )

    def track(
        self,
        t: float,
        pose: Pose2D,
        pose_age_s: float | None,
        trajectory_t: float,
        loop_dt_s: float,
        state: str = "TRACKING",
    ) -> ControlRow:
        """A tracking period: the reference at ``trajectory_t``, the controller on ``pose``,
        the limiter over ``loop_dt_s``. An invalid controller output (``row.valid`` False)
        commands a stop within the limits."""
        last = self._last_pose_t
        dt = self.period_s if last is None else pose.t - last
        self._last_pose_t = pose.t
        age_s = pose_age_s if pose_age_s is not None and math.isfinite(pose_age_s) else 0.0
        delay_s = self._delay_s  # the commands act this much after they were sent
        # the pose's time on the clock of the commands that moved the rover to it
        sent_s = (t - age_s) - delay_s
        monitor = self._monitor
        if monitor is not None:
            was = monitor.mismatch
            if monitor.update(pose.theta, t - age_s, self._history) or was:
                self._fall_back(monitor.mismatch)
        bias = 0.0 if self._observer is None else self._observer.estimate_radps
        scale = 1.0 if self._speed_observer is None else self._speed_observer.scale
        used = pose
        if self._pose_filter is not None:
            used = Pose2D(
                pose.t,
                *self._pose_filter.update(
                    pose.x, pose.y, pose.theta, sent_s, self._history, bias, scale
                ),
            )
        if self._observer is not None:  # on the filtered heading: less noise in d̂
            frozen = (
                self._saturated
                or not turn_steady(self._history, sent_s)
                or (monitor is not None and monitor.mismatch and not self._ramped_exactly)
            )
            bias = self._observer.update(used.theta, sent_s, self._history, frozen)
        if self._speed_observer is not None:  # on the filtered pose: less noise in ĝ
            frozen = self._saturated or not speed_steady(self._history, sent_s)
            scale = self._speed_observer.update(
                used.x, used.y, used.theta, sent_s, self._history, bias, frozen
            )
        reference = self.trajectory.sample(trajectory_t)  # at the pose's time: for the errors
        aimed, lead_s = reference, None
        if self._compensate:
            lead_s = age_s + delay_s + self._half_period_s
            if self._observer is not None:  # d̂ when the command acts
                bias = self._observer.at(sent_s + lead_s)
            x, y, theta = self._history.propagate(
                used.x, used.y, used.theta, sent_s, t + self._half_period_s, bias, scale
            )
            used = Pose2D(pose.t, x, y, theta)
            aimed = self.trajectory.sample(trajectory_t + lead_s)
        output = self._controller.step(used, aimed, dt, bias, self._gain_scale)
        if output.valid:
            v = output.v if scale == 1.0 else output.v / scale
            command = self._limiter.limit_values(v, output.omega, loop_dt_s)
        else:
            command = self._limiter.limit_values(0.0, 0.0, loop_dt_s)
        self._history.append(t, command.v, command.omega)
        self._saturated = command.saturated or command.rate_limited
        disturbance = None if self._observer is None else bias
        speed_scale = None if self._speed_observer is None else scale
        error_m = math.hypot(pose.x - reference.x, pose.y - reference.y)
        diverging = self._divergence.update(t, error_m) if self._divergence.error_m else None
        if self._follow.error_m and monitor is not None:
            diverging = self._follow.update(t, error_m, monitor.mismatch) or diverging
        row = control_row(
            t,
            state,
            loop_dt_s,
            trajectory_t,
            pose,
            pose_age_s,
            reference,
            output,
            command,
            lead_s,
            disturbance,
            speed_scale,
            None if lead_s is None else aimed,
        )
        if monitor is None:
            return row if diverging is None else row._replace(diverging=diverging)
        measured = monitor.measured
        return row._replace(
            mismatch=monitor.mismatch,
            response_delay_s=measured.delay_s,
            response_lag_s=measured.lag_s,
            response_ramp_radps2=measured.ramp_radps2 if measured.ramp_radps2 < math.inf else None,
            diverging=diverging,
        )

    def hold(
        self,
        t: float,
        state: str,
        pose: Pose2D | None,
        pose_age_s: float | None,
        loop_dt_s: float,
        *,
        at_once: bool = False,
    ) -> ControlRow:
        """A period that does not track: brake to zero within the limits, or command zero
        ``at_once`` (the vehicle is not following the commands: there is nothing to brake,
        and whatever it does once it obeys again starts from rest)."""
        if at_once:
            self._limiter.reset()
        command = self._limiter.limit_values(0.0, 0.0, loop_dt_s)
        self._history.append(t, command.v, command.omega)
        return control_row(t, state, loop_dt_s, None, pose, pose_age_s, None, None, command)


def control_row(
    t: float,
    state: str,
    loop_dt_s: float,
    trajectory_t: float | None,
    pose: Pose2D | None,
    pose_age_s: float | None,
    reference: Reference | None,
    output: ControlOutput | None,
    command: LimitedCommand,
    lead_s: float | None = None,
    omega_disturbance: float | None = None,
    speed_scale: float | None = None,
    aimed: Reference | None = None,
) -> ControlRow:
    """One period's row from its parts (None where the period did not get that far)."""
    p: tuple[float | None, ...] = _NO_POSE if pose is None else (pose.t, pose.x, pose.y, pose.theta)
    r = _NO_REFERENCE if reference is None else _reference_values(reference)
    o: tuple[float | bool | None, ...] = (
        _NO_OUTPUT
        if output is None
        else (
            output.x_e,
            output.y_e,
            output.theta_e,
            output.theta_d,
            output.theta_d_dot,
            output.u1,
            output.u2,
            output.s3,
            output.valid,
            lead_s,
            omega_disturbance,
            speed_scale,
            *(_NO_REFERENCE if aimed is None else _reference_values(aimed)),
            output.v,
            output.omega,
        )
    )
    return ControlRow(t, state, loop_dt_s, trajectory_t, *p, pose_age_s, *r, *o, *command)  # type: ignore[call-arg, arg-type]


def _reference_of(t: float | None, values: tuple[float | None, ...]) -> Reference | None:
    """A row's reference at ``t`` from its (x, y, vx, vy, ax, ay) columns; None if any is."""
    x, y, vx, vy, ax, ay = values
    if t is None or x is None or y is None or vx is None or vy is None:
        return None
    if ax is None or ay is None:
        return None
    return Reference(t, x, y, vx, vy, ax, ay)


def _reference_values(r: Reference) -> tuple[float | None, ...]:
    return (r.x, r.y, r.vx, r.vy, r.ax, r.ay)
