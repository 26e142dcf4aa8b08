"""The paper's double-loop trajectory-tracking controller, and this project's extensions.

Outer loop, position (eq. 5–18)::

    x_e = x − x_d,  y_e = y − y_d                      (6)
    u1 = ẋ_d − k1·x_e,  u2 = ẏ_d − k2·y_e              (9), (13)
    θ_d = arctan(u2/u1),  v = u1 / cos θ_d             (17), (18)

Inner loop, attitude (eq. 19–22), with the boundary-layer saturation of section 5 in
place of sgn::

    s3 = θ_e = θ − θ_d
    ω  = θ̇_d − k3·s3 − η3·sat(s3/φ)                   (20)

θ̇_d comes from the linear second-order differentiator of eq. 23
(:mod:`rover_driver.control.differentiator`), or analytically from the trajectory's
derivatives and the model (``theta_d_dot_source = "analytic"``).

Heading modes:

``paper``
    Exactly the paper: θ_d = arctan(u2/u1) ∈ (−π/2, π/2), v = u1/cos θ_d (evaluated as
    sign(u1)·√(u1² + u2²), which is the same number for u1 ≠ 0). At u1 = 0 the controller
    takes the one-sided limit u1 → 0⁺: θ_d = sign(u2)·π/2 and v = |u2| (θ_d = 0, v = 0
    when u2 = 0 too). θ_e = θ − θ_d is not wrapped; θ is the measured heading made
    continuous across ±π, as in the paper's simulation. Where u1 changes sign θ_d jumps by
    π: the singularity the paper warns about.
``full`` (default)
    θ_d = atan2(u2, u1), unwrapped so it is continuous through any number of turns; θ_e is
    wrapped to (−π, π]; v = √(u1² + u2²) ≥ 0, by default scaled by max(cos θ_e, 0) so the
    rover does not drive off while it is still turning towards θ_d (at θ_e = 0 this is
    the paper's v). Where u1 = u2 = 0 (at rest on the reference) θ_d is held. θ_d is
    also held where the reference is at rest (|ṗ_d| < 1 mm/s) and the rover is within
    ``hold_radius_m`` of it: a millimetre residual behind the rover must not turn it round
    (θ_d would point at the residual and flip by up to π); v is then the signed projection
    of u on the heading, u1·cos θ + u2·sin θ, so the rover settles along its heading.

Safety of the numbers: a non-finite or overflowing pose, reference or intermediate gives
``valid = False`` with v = ω = 0 and leaves the internal state untouched; ``dt <= 0`` (or
non-finite) does not advance the differentiator; a ``dt`` longer than ``reset_after_s``
(the controller was not called for a while) restarts the differentiator on the current
θ_d, as ArduPilot's controllers reset when they were not run recently.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NamedTuple

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.differentiator import (
    DifferentiatorParams,
    Discretisation,
    InitialState,
    LinearDifferentiator,
)
from rover_driver.control.xp import SCALAR, Real
from rover_driver.params import param
from rover_driver.types import Pose2D, Reference, Twist

_PI = math.pi
# the step's hot path calls these once or more every period: bound once, not looked up
_isfinite, _hypot, _atan2, _cos, _sin = math.isfinite, math.hypot, math.atan2, math.cos, math.sin
_HALF_PI = 0.5 * math.pi
#: below this |u| (m/s) the desired heading is undefined and held
_MIN_SPEED_FOR_HEADING_MPS = 1e-9
#: a reference slower than this (m/s) is at rest (full mode's heading hold)
REST_SPEED_MPS = 1e-3
_REST_SPEED_SQ = REST_SPEED_MPS * REST_SPEED_MPS


class HeadingMode(StrEnum):
    PAPER = "paper"
    FULL = "full"


class ThetaDDotSource(StrEnum):
    DIFFERENTIATOR = "differentiator"
    ANALYTIC = "analytic"


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Gains and options of the double-loop controller. The defaults are ``full`` mode's
    (docs/controller.md, "Controller extensions"); :meth:`paper` is the paper's own set."""

    mode: str = param(
        HeadingMode.FULL.value,
        choices=tuple(m.value for m in HeadingMode),
        description="paper: arctan heading law as published; full: atan2, any heading",
    )
    k1: float = param(2.0, unit="1/s", gt=0.0, le=100.0, description="outer loop gain on x_e")
    k2: float = param(2.0, unit="1/s", gt=0.0, le=100.0, description="outer loop gain on y_e")
    k3: float = param(5.0, unit="1/s", gt=0.0, le=1000.0, description="inner loop gain on θ_e")
    eta3: float = param(
        0.25, unit="rad/s", ge=0.0, le=100.0, description="inner loop switching gain η3"
    )
    boundary_layer_rad: float = param(
        0.10,
        unit="rad",
        gt=0.0,
        le=math.pi,
        description="φ: sat(s3/φ) replaces sgn(s3) (section 5: thickness 0.10)",
    )
    theta_d_dot_source: str = param(
        ThetaDDotSource.ANALYTIC.value,
        choices=tuple(s.value for s in ThetaDDotSource),
        description="θ̇_d from the eq. 23 differentiator, or analytic from the trajectory",
    )
    project_speed_on_heading: bool = param(
        True, description="full mode: v = |u|·max(cos θ_e, 0) instead of v = |u|"
    )
    hold_radius_m: float = param(
        0.05,
        unit="m",
        ge=0.0,
        le=10.0,
        description="full mode: hold θd while the reference is at rest this close; 0: off",
    )
    heading_gain_bound: float = param(
        0.5,
        ge=0.0,
        le=2.0,
        description="full mode: the heading loop's linear gain k3 + η3/φ is scaled down to "
        "at most this / the control period (K·dt ≤ c); 0: off",
    )
    disturbance_observer_radps: float = param(
        5.0,
        unit="rad/s",
        ge=0.0,
        le=100.0,
        description="full mode: bandwidth ω_o of the heading disturbance observer; 0: off",
    )
    disturbance_bound_radps: float = param(
        0.5,
        unit="rad/s",
        gt=0.0,
        le=100.0,
        description="full mode: the heading disturbance observer's |d̂| stays below this (and "
        "below max_yaw_rate_radps): what a slope or a pulling wheel can do, not what a "
        "lagging actuator's shortfall adds up to",
    )
    speed_observer_s: float = param(
        10.0,
        unit="s",
        ge=0.0,
        le=600.0,
        description="full mode: time constant of the speed-scale observer (the vehicle moves "
        "ĝ·v for a command v; v/ĝ is sent); 0: off",
    )
    pose_filter_s: float = param(
        0.3,
        unit="s",
        ge=0.0,
        le=10.0,
        description="full mode: the pose filter's time constant for x and y (each pose "
        "predicted from the last estimate with the commands sent, then moved 1 − exp(−Δ/τ) "
        "of the way to the measurement); 0: no pose filter",
    )
    heading_filter_s: float = param(
        0.05,
        unit="s",
        gt=0.0,
        le=10.0,
        description="full mode: the pose filter's time constant for θ (short: the turn a "
        "lagging drivetrain makes departs from the commands first)",
    )
    response_monitor: bool = param(
        True,
        description="full mode: measure the rover's turn response against the configured "
        "one (actuator_delay_s, no lag): the heading observer learns only once it is "
        "confirmed; a mismatch is reported and runs the fallback (heading gain below 2 / "
        "the measured response time)",
    )
    divergence_error_m: float = param(
        2.0,
        unit="m",
        ge=0.0,
        le=1000.0,
        description="full mode: a position error that was above this 3 s ago and has grown "
        "by 25 % since is a failsafe (the rover cannot follow); 0: off",
    )
    follow_error_m: float = param(
        0.2,
        unit="m",
        ge=0.0,
        le=1000.0,
        description="full mode, with response_monitor: a mismatch fallback whose mean "
        "position error over its last 10 s is above this and not shrinking is a failsafe "
        "(the rover cannot follow even in the fallback); 0: off",
    )
    pose_age_compensation: bool = param(
        True,
        description="full mode: propagate each pose over its age with the commands sent, "
        "and the reference to the same time",
    )
    actuator_delay_s: float = param(
        0.0,
        unit="s",
        ge=0.0,
        le=1.0,
        description="full mode, with pose_age_compensation: dead time from a command sent to "
        "the vehicle moving with it (ArduPilot Rover: about 0.07 s, its 40 ms dead time, "
        "50 Hz loop and turn lag; 0: at once)",
    )
    half_step_lead: bool = param(
        True,
        description="full mode, with pose_age_compensation: aim at the middle of the "
        "period the command is held for",
    )
    stopping_bound: bool = param(
        True,
        description="full mode: the heading feedback is at most √(2·a·|θ_e|), a the "
        "vehicle's max_yaw_accel_radps2 (ArduPilot's sqrt_controller): a turn it can stop "
        "in time instead of a limit cycle against the acceleration limit",
    )
    reset_after_s: float = param(
        0.5,
        unit="s",
        gt=0.0,
        le=60.0,
        description="a step longer than this restarts the differentiator",
    )
    differentiator: DifferentiatorParams = param(
        default_factory=DifferentiatorParams, description="the θ̇_d differentiator (eq. 23)"
    )

    @classmethod
    def paper(cls, **changes: object) -> ControllerParams:
        """The paper's section 5 exactly: ``paper`` mode, k1 = k2 = 0.30, k3 = 3.0,
        η3 = 0.50, φ = 0.10, θ̇_d from the eq. 23 differentiator (``changes`` on top). A
        config with ``mode = "paper"`` starts from these, not from full mode's defaults."""
        base = cls(
            mode=HeadingMode.PAPER.value,
            k1=0.30,
            k2=0.30,
            k3=3.0,
            eta3=0.50,
            theta_d_dot_source=ThetaDDotSource.DIFFERENTIATOR.value,
            heading_gain_bound=0.0,
            stopping_bound=False,
            disturbance_observer_radps=0.0,
            speed_observer_s=0.0,
            pose_age_compensation=False,
            half_step_lead=False,
            response_monitor=False,
            divergence_error_m=0.0,
            follow_error_m=0.0,
            pose_filter_s=0.0,
        )
        return dataclasses.replace(base, **changes)  # type: ignore[arg-type]

    @classmethod
    def for_mode(cls, mode: str, **changes: object) -> ControllerParams:
        """A mode's own defaults (:meth:`paper`, or full mode's) with ``changes``."""
        if mode == HeadingMode.PAPER.value:
            return cls.paper(**changes)
        return dataclasses.replace(cls(mode=mode), **changes)  # type: ignore[arg-type]


class ControlOutput(NamedTuple):
    """One controller step: the command and every internal worth logging (SI units).

    A NamedTuple rather than a dataclass: it is built every period, and that is 4× cheaper.
    """

    v: float
    omega: float
    x_e: float
    y_e: float
    theta_e: float
    theta_d: float
    theta_d_dot: float
    u1: float
    u2: float
    s3: float
    valid: bool

    @property
    def twist(self) -> Twist:
        return Twist(self.v, self.omega)


def saturation(z: float) -> float:
    """sat(z): z clipped to [−1, 1] (the boundary-layer replacement of sgn)."""
    return -1.0 if z < -1.0 else (1.0 if z > 1.0 else z)


def paper_heading(u1: float, u2: float) -> tuple[float, float]:
    """Eq. 17 and 18: (θ_d, v) with the limit u1 → 0⁺ at u1 = 0 (see the module doc)."""
    if u1 == 0.0:
        if u2 == 0.0:
            return 0.0, 0.0
        return math.copysign(_HALF_PI, u2), abs(u2)
    return math.atan(u2 / u1), math.copysign(math.hypot(u1, u2), u1)


def heading_gains(p: ControllerParams, period_s: float | None) -> tuple[float, float]:
    """(k3, η3) as the heading loop runs them: in full mode with ``heading_gain_bound`` c
    and a known control period T, both scaled by one factor so that the loop's linear gain
    inside the boundary layer, K = k3 + η3/φ, is at most c/T. A sampled loop
    θ_e ← θ_e·(1 − K·T) oscillates for K·T > 1 and diverges for K·T > 2 (more with any
    delay), so one config runs from 10 Hz to 1 kHz."""
    if p.mode != HeadingMode.FULL.value or p.heading_gain_bound <= 0.0 or not period_s:
        return p.k3, p.eta3
    k3, eta3 = bounded_heading_gains(
        p.k3, p.eta3, p.boundary_layer_rad, p.heading_gain_bound, period_s
    )
    return k3, eta3


def bounded_heading_gains(
    k3: Real, eta3: Real, phi: Real, bound: float, period_s: float, xp: Any = SCALAR
) -> tuple[Real, Real]:
    """k3 and η3 scaled by one factor so that K = k3 + η3/φ ≤ bound/T (floats, or arrays of
    gains with ``xp=numpy``); unchanged where K is within it already."""
    gain = k3 + eta3 / phi
    most = bound / period_s
    over = gain > most
    return xp.where(over, k3 * (most / gain), k3), xp.where(over, eta3 * (most / gain), eta3)


#: behind a turn-acceleration limit a the heading loop stays linear — its demand K·θ_e
#: within the stopping bound √(2a·|θ_e|) the limit can still stop — up to this heading
#: error (rad): K ≤ √(2a / this). A loop that asks more turns at the limit's pace whatever
#: it asks and overshoots: the figure-eight behind a configured 1 rad/s² ran 0.81 m RMS
#: (stopping bound alone) and tracks at 0.4 mm (Kanayama 0.9) with it
TURN_ACCEL_LINEAR_RAD = 0.4


def turn_accel_gain_scale(heading_gain: Real, max_yaw_accel_radps2: Real, xp: Any = SCALAR) -> Real:
    """The factor (≤ 1) on k3 and η3 that keeps the heading loop's linear gain K within
    √(2a / ``TURN_ACCEL_LINEAR_RAD``), a the turn-acceleration limit (inf: 1), floats or
    arrays with ``xp=numpy``."""
    most = xp.sqrt(2.0 * max_yaw_accel_radps2 / TURN_ACCEL_LINEAR_RAD)
    ratio = most / heading_gain
    return xp.where(ratio < 1.0, ratio, 1.0)


#: in the mismatch fallback the position loop's gains k1, k2 stay at most the (reduced)
#: heading gain K / this: a cascade's inner loop must be several times faster than its
#: outer one. With only the heading loop slowed to the rover, k1 = k2 = 2 swung θd faster
#: than a rover behind a 0.1 s lag, 50 ms dead time and a 3 rad/s² yaw ramp could turn,
#: and the figure-eight ran away; with it, 5 mm (Kanayama 8.5). 3 measured best over the
#: envelope (1 / (heading gain scale), i.e. the ratio of the defaults, 3.75, lost the
#: aperiodic behind a 0.3 s lag)
CASCADE_RATIO = 3.0


def cascade_position_scale(heading_gain: Real, position_gain: Real, xp: Any = SCALAR) -> Real:
    """The factor (≤ 1) on k1 and k2 that keeps the larger of them, ``position_gain``, at
    most ``heading_gain`` / ``CASCADE_RATIO`` (floats, or arrays with ``xp=numpy``)."""
    ratio = heading_gain / (CASCADE_RATIO * position_gain)
    return xp.where(ratio < 1.0, ratio, 1.0)


class DoubleLoopController:
    """Stateful wrapper of the pure laws: keeps θ_d continuous and owns the differentiator."""

    def __init__(
        self,
        params: ControllerParams | None = None,
        period_s: float | None = None,
        max_yaw_accel_radps2: float = math.inf,
    ) -> None:
        self.params = params or ControllerParams()
        p = self.params
        full = p.mode == HeadingMode.FULL.value
        self._stopping = full and p.stopping_bound
        self._two_accel = 2.0 * max_yaw_accel_radps2 if self._stopping else math.inf
        self._mode = HeadingMode(p.mode)
        self._analytic = ThetaDDotSource(p.theta_d_dot_source) is ThetaDDotSource.ANALYTIC
        self._k1, self._k2 = p.k1, p.k2
        self._k3, self._eta3 = heading_gains(p, period_s)
        self._phi = p.boundary_layer_rad
        self._project = p.project_speed_on_heading
        self._hold_radius_sq = p.hold_radius_m * p.hold_radius_m
        self._reset_after_s = p.reset_after_s
        initial = InitialState(p.differentiator.initial_state)
        if initial is InitialState.AUTO:
            paper = self._mode is HeadingMode.PAPER
            initial = InitialState.ZERO if paper else InitialState.FIRST_INPUT
        self._differentiator = LinearDifferentiator(
            p.differentiator.bandwidth_R,
            initial_state=initial,
            discretisation=Discretisation(p.differentiator.discretisation),
        )
        self.reset()

    def reset(self) -> None:
        """Forget all history: the next step starts like the first one."""
        self._differentiator.reset()
        self._theta_d: float | None = None
        self._theta: float | None = None

    def set_yaw_accel(self, max_yaw_accel_radps2: float) -> None:
        """The turn acceleration the stopping bound assumes from now on (the mismatch
        fallback lowers it to a ramp it measured); the gains stay (the fallback scales them
        itself); no effect with the bound off."""
        if self._stopping:
            self._two_accel = 2.0 * max_yaw_accel_radps2

    @property
    def heading_gain(self) -> float:
        """The heading loop's linear gain inside the boundary layer, K = k3 + η3/φ (1/s)."""
        return self._k3 + self._eta3 / self._phi

    def step(  # noqa: PLR0912, PLR0915
        self,
        pose: Pose2D,
        reference: Reference,
        dt: float,
        omega_bias_radps: float = 0.0,
        heading_gain_scale: float = 1.0,
    ) -> ControlOutput:
        """One control period: measured pose and reference at the same time, ``dt`` (s)
        since the previous step; ``omega_bias_radps`` is an estimated heading disturbance
        (θ̇ = ω + d), subtracted from ω; ``heading_gain_scale`` (≤ 1) scales k3 and η3 (the
        mismatch fallback), and with it k1 and k2 to at most the heading gain /
        ``CASCADE_RATIO`` (:func:`cascade_position_scale`).

        Runs every period, so it is written for speed (one finiteness check on a sum, the
        gains cached, the common cases of the angle wraps inline) with the same arithmetic
        as the plain formulas (and as :mod:`rover_driver.control.batch`)."""
        px, py, ptheta = pose.x, pose.y, pose.theta
        rx, ry, rvx, rvy = reference.x, reference.y, reference.vx, reference.vy
        # a NaN or ±inf anywhere makes the sum non-finite (so do sums beyond 1e308)
        if not _isfinite(px + py + ptheta + rx + ry + rvx + rvy + reference.ax + reference.ay):
            return self._invalid()
        x_e = px - rx
        y_e = py - ry
        k1, k2 = self._k1, self._k2
        if heading_gain_scale != 1.0:  # the fallback slows both loops of the cascade
            cascade = cascade_position_scale(heading_gain_scale * self.heading_gain, max(k1, k2))
            k1, k2 = k1 * cascade, k2 * cascade
        u1 = rvx - k1 * x_e
        u2 = rvy - k2 * y_e
        speed = _hypot(u1, u2)
        if not _isfinite(speed):  # u1 or u2 overflowed
            return self._invalid()

        last = self._theta
        if last is None:
            theta = ptheta
        else:
            d = ptheta - last
            theta = last + (d if -_PI < d <= _PI else wrap_to_pi(d))
        hold = False
        if self._mode is HeadingMode.PAPER:
            theta_d, v = paper_heading(u1, u2)
            theta_e = theta - theta_d
        else:
            previous = theta if self._theta_d is None else self._theta_d
            hold = (  # the reference at rest (rare: checked first), the rover close to it
                rvx * rvx + rvy * rvy < _REST_SPEED_SQ
                and x_e * x_e + y_e * y_e < self._hold_radius_sq
            )
            if speed > _MIN_SPEED_FOR_HEADING_MPS and not hold:
                d = _atan2(u2, u1) - previous
                theta_d = previous + (d if -_PI < d <= _PI else wrap_to_pi(d))
            else:
                theta_d = previous
            d = theta - theta_d
            theta_e = d if -_PI < d <= _PI else wrap_to_pi(d)
            if hold:
                v = u1 * _cos(theta) + u2 * _sin(theta)
            elif self._project:
                c = _cos(theta_e)
                v = speed * c if c > 0.0 else 0.0
            else:
                v = speed

        if self._analytic:
            theta_d_dot = (
                0.0 if hold else self._analytic_theta_d_dot(u1, u2, v, theta, reference, k1, k2)
            )
        else:
            if not (dt <= self._reset_after_s):  # a long gap, or a non-finite dt
                if _isfinite(dt):
                    self._differentiator.reset(theta_d)
                dt = 0.0
            theta_d_dot = self._differentiator.update(theta_d, dt)

        z = theta_e / self._phi
        sat = -1.0 if z < -1.0 else (1.0 if z > 1.0 else z)
        k3, eta3 = self._k3, self._eta3
        if heading_gain_scale != 1.0:
            k3, eta3 = k3 * heading_gain_scale, eta3 * heading_gain_scale
        omega = theta_d_dot - k3 * theta_e - eta3 * sat
        if self._two_accel < math.inf:  # the stopping bound (off: the arithmetic as above)
            feedback = k3 * theta_e + eta3 * sat
            if feedback * feedback > self._two_accel * abs(theta_e):
                bound = math.sqrt(self._two_accel * abs(theta_e))
                omega = theta_d_dot - math.copysign(bound, theta_e)
        omega -= omega_bias_radps  # x − 0.0 is x: exact when there is no observer
        if not _isfinite(v + omega):
            self._differentiator.reset(theta_d)
            return self._invalid()
        self._theta = theta
        self._theta_d = theta_d
        return ControlOutput(
            v, omega, x_e, y_e, theta_e, theta_d, theta_d_dot, u1, u2, theta_e, True
        )

    def _analytic_theta_d_dot(
        self,
        u1: float,
        u2: float,
        v: float,
        theta: float,
        reference: Reference,
        k1: float,
        k2: float,
    ) -> float:
        """d/dt atan2(u2, u1) = (u1·u̇2 − u2·u̇1)/(u1² + u2²), with u̇1 = ẍ_d − k1·(v cos θ − ẋ_d)
        and u̇2 = ÿ_d − k2·(v sin θ − ẏ_d) from the model (eq. 4, 5)."""
        norm_sq = u1 * u1 + u2 * u2
        if norm_sq <= _MIN_SPEED_FOR_HEADING_MPS**2:
            return 0.0
        u1_dot = reference.ax - k1 * (v * math.cos(theta) - reference.vx)
        u2_dot = reference.ay - k2 * (v * math.sin(theta) - reference.vy)
        return (u1 * u2_dot - u2 * u1_dot) / norm_sq

    def _invalid(self) -> ControlOutput:
        nan = math.nan
        theta_d = nan if self._theta_d is None else self._theta_d
        return ControlOutput(0.0, 0.0, nan, nan, nan, theta_d, nan, nan, nan, nan, valid=False)
