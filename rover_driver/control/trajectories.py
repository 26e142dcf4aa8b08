"""Reference trajectories: the desired position, velocity and acceleration at time t.

Every trajectory is a frozen dataclass whose fields are its parameters (with schema, see
:mod:`rover_driver.params`) and whose :meth:`sample` is pure. ``t`` is trajectory time in
seconds from the start of tracking. ``end_time_s`` is where a trajectory ends by itself
(``math.inf`` for endless shapes); after it the reference holds still.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar, Protocol

from rover_driver.params import coordinate, param
from rover_driver.types import Reference


class Trajectory(Protocol):
    @property
    def end_time_s(self) -> float: ...

    def sample(self, t: float) -> Reference: ...


@dataclass(frozen=True, slots=True)
class PaperAperiodic:
    """The paper's section 5.1: x_d = t, y_d = sin(0.5·x_d) + 0.5·x_d + 1."""

    end_time_s: ClassVar[float] = math.inf

    def sample(self, t: float) -> Reference:
        # y = sin(t/2) + t/2 + 1 ⇒ ẏ = cos(t/2)/2 + 1/2, ÿ = −sin(t/2)/4
        half = 0.5 * t
        return Reference(
            t=t,
            x=t,
            y=math.sin(half) + half + 1.0,
            vx=1.0,
            vy=0.5 * math.cos(half) + 0.5,
            ax=0.0,
            ay=-0.25 * math.sin(half),
        )


@dataclass(frozen=True, slots=True)
class PaperPeriodic:
    """The paper's section 5.2: x_d = 2t·sin t, y_d = 6 − 5·cos t.

    Its heading leaves (−π/2, π/2) where ẋ_d = 2 sin t + 2t cos t changes sign (first at
    t ≈ 2.03 s), which the paper's ``arctan`` heading law cannot follow.
    """

    end_time_s: ClassVar[float] = math.inf

    def sample(self, t: float) -> Reference:
        s, c = math.sin(t), math.cos(t)
        return Reference(
            t=t,
            x=2.0 * t * s,
            y=6.0 - 5.0 * c,
            vx=2.0 * s + 2.0 * t * c,
            vy=5.0 * s,
            ax=4.0 * c - 2.0 * t * s,
            ay=5.0 * c,
        )


@dataclass(frozen=True, slots=True)
class Line:
    """A straight line at constant speed from a start point along a fixed heading."""

    start_x_m: float = coordinate(0.0, description="start point, world x")
    start_y_m: float = coordinate(0.0, description="start point, world y")
    heading_rad: float = param(
        0.0, unit="rad", ge=-math.pi, le=math.pi, description="direction of travel"
    )
    speed_mps: float = param(0.5, unit="m/s", gt=0.0, le=100.0, description="speed along it")
    end_time_s: ClassVar[float] = math.inf

    def sample(self, t: float) -> Reference:
        vx = self.speed_mps * math.cos(self.heading_rad)
        vy = self.speed_mps * math.sin(self.heading_rad)
        return Reference(
            t=t, x=self.start_x_m + vx * t, y=self.start_y_m + vy * t, vx=vx, vy=vy, ax=0.0, ay=0.0
        )


@dataclass(frozen=True, slots=True)
class Circle:
    """A circle at constant speed. The defaults start at the origin heading +x and turn from
    +x towards +y (counter-clockwise as x–y is usually plotted; on a NED vehicle, where
    x = north and y = east, that is a right turn)."""

    center_x_m: float = coordinate(0.0, description="centre, world x")
    center_y_m: float = coordinate(2.0, description="centre, world y")
    radius_m: float = param(2.0, unit="m", gt=0.0, le=10_000.0, description="radius")
    speed_mps: float = param(0.5, unit="m/s", gt=0.0, le=100.0, description="tangential speed")
    start_angle_rad: float = param(
        -0.5 * math.pi,
        unit="rad",
        ge=-math.pi,
        le=math.pi,
        description="polar angle of the start point about the centre",
    )
    clockwise: bool = param(False, description="turn from +y towards +x instead")
    end_time_s: ClassVar[float] = math.inf

    def sample(self, t: float) -> Reference:
        rate = self.speed_mps / self.radius_m * (-1.0 if self.clockwise else 1.0)
        phase = self.start_angle_rad + rate * t
        c, s = math.cos(phase), math.sin(phase)
        r = self.radius_m
        return Reference(
            t=t,
            x=self.center_x_m + r * c,
            y=self.center_y_m + r * s,
            vx=-r * rate * s,
            vy=r * rate * c,
            ax=-r * rate * rate * c,
            ay=-r * rate * rate * s,
        )


@dataclass(frozen=True, slots=True)
class FigureEight:
    """A lemniscate of Gerono, x = a·sin(Ωt), y = b·sin(2Ωt), rotated by ``heading_rad``.

    It starts at its centre and its speed never drops to zero (cos Ωt and cos 2Ωt never
    vanish together), so the heading is always defined.
    """

    center_x_m: float = coordinate(0.0, description="centre (the crossing), world x")
    center_y_m: float = coordinate(0.0, description="centre (the crossing), world y")
    half_length_m: float = param(3.0, unit="m", gt=0.0, le=10_000.0, description="a: half length")
    half_width_m: float = param(
        1.5, unit="m", gt=0.0, le=10_000.0, description="b: half width of each lobe"
    )
    period_s: float = param(40.0, unit="s", gt=0.0, le=1e6, description="time for one full eight")
    heading_rad: float = param(
        0.0, unit="rad", ge=-math.pi, le=math.pi, description="rotation of the long axis from +x"
    )
    end_time_s: ClassVar[float] = math.inf

    def sample(self, t: float) -> Reference:
        w = 2.0 * math.pi / self.period_s
        a, b = self.half_length_m, self.half_width_m
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2.0 * w * t), math.cos(2.0 * w * t)
        # local frame: along the long axis (p) and across it (q)
        p, dp, ddp = a * s1, a * w * c1, -a * w * w * s1
        q, dq, ddq = b * s2, 2.0 * b * w * c2, -4.0 * b * w * w * s2
        ch, sh = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return Reference(
            t=t,
            x=self.center_x_m + ch * p - sh * q,
            y=self.center_y_m + sh * p + ch * q,
            vx=ch * dp - sh * dq,
            vy=sh * dp + ch * dq,
            ax=ch * ddp - sh * ddq,
            ay=sh * ddp + ch * ddq,
        )


class EndVelocity(StrEnum):
    ZERO = "zero"  # clamped spline: starts and ends at rest
    NATURAL = "natural"  # natural spline: zero curvature at the ends


@dataclass(frozen=True, slots=True)
class _CubicSegments:
    """Per-segment coefficients of y(τ) = a + b·τ + c·τ² + d·τ³, τ = t − t_i."""

    a: tuple[float, ...]
    b: tuple[float, ...]
    c: tuple[float, ...]
    d: tuple[float, ...]


def _cubic_spline(
    times: Sequence[float], values: Sequence[float], end_velocity: EndVelocity
) -> _CubicSegments:
    """C² cubic spline through the points; tridiagonal system in the second derivatives M,
    solved with the Thomas algorithm (O(n))."""
    n = len(times) - 1
    h = [times[i + 1] - times[i] for i in range(n)]
    slope = [(values[i + 1] - values[i]) / h[i] for i in range(n)]
    lower = [0.0] * (n + 1)
    diag = [1.0] * (n + 1)
    upper = [0.0] * (n + 1)
    rhs = [0.0] * (n + 1)
    if end_velocity is EndVelocity.ZERO:
        diag[0], upper[0], rhs[0] = 2.0 * h[0], h[0], 6.0 * slope[0]
        lower[n], diag[n], rhs[n] = h[n - 1], 2.0 * h[n - 1], -6.0 * slope[n - 1]
    for i in range(1, n):
        lower[i] = h[i - 1]
        diag[i] = 2.0 * (h[i - 1] + h[i])
        upper[i] = h[i]
        rhs[i] = 6.0 * (slope[i] - slope[i - 1])
    for i in range(1, n + 1):  # forward elimination
        factor = lower[i] / diag[i - 1]
        diag[i] -= factor * upper[i - 1]
        rhs[i] -= factor * rhs[i - 1]
    second = [0.0] * (n + 1)
    second[n] = rhs[n] / diag[n]
    for i in range(n - 1, -1, -1):
        second[i] = (rhs[i] - upper[i] * second[i + 1]) / diag[i]
    return _CubicSegments(
        a=tuple(values[:n]),
        b=tuple(slope[i] - h[i] * (2.0 * second[i] + second[i + 1]) / 6.0 for i in range(n)),
        c=tuple(0.5 * second[i] for i in range(n)),
        d=tuple((second[i + 1] - second[i]) / (6.0 * h[i]) for i in range(n)),
    )


@dataclass(frozen=True, slots=True)
class WaypointPath:
    """Time-stamped waypoints joined by C² cubic splines in x(t) and y(t).

    Before the first time stamp the reference waits at the first point; after the last it
    holds the last point at rest. Position, velocity and acceleration are continuous through
    every waypoint. ``end_velocity = zero`` starts and ends at rest, so the velocity is
    continuous everywhere (the acceleration steps at the first and last waypoint, as it
    must for a cubic); ``natural`` leaves the end speeds free (zero acceleration at the
    ends, but the velocity jumps when the path starts and ends).
    """

    times_s: tuple[float, ...]
    xs_m: tuple[float, ...]
    ys_m: tuple[float, ...]
    end_velocity: EndVelocity = EndVelocity.ZERO
    _x: _CubicSegments = field(init=False, repr=False, compare=False)
    _y: _CubicSegments = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("times_s", "xs_m", "ys_m"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        if not len(self.times_s) == len(self.xs_m) == len(self.ys_m):
            raise ValueError("times, xs and ys must have the same length")
        if len(self.times_s) < 2:
            raise ValueError("a waypoint path needs at least two waypoints")
        values = (*self.times_s, *self.xs_m, *self.ys_m)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("waypoints must be finite numbers")
        for earlier, later in zip(self.times_s, self.times_s[1:], strict=False):
            if not later > earlier:
                raise ValueError(f"waypoint times must increase strictly ({earlier} then {later})")
        object.__setattr__(self, "_x", _cubic_spline(self.times_s, self.xs_m, self.end_velocity))
        object.__setattr__(self, "_y", _cubic_spline(self.times_s, self.ys_m, self.end_velocity))

    @property
    def end_time_s(self) -> float:
        return self.times_s[-1]

    def sample(self, t: float) -> Reference:
        times = self.times_s
        if not t > times[0]:  # also catches NaN: wait at the start
            return Reference(t, self.xs_m[0], self.ys_m[0], 0.0, 0.0, 0.0, 0.0)
        if t >= times[-1]:
            return Reference(t, self.xs_m[-1], self.ys_m[-1], 0.0, 0.0, 0.0, 0.0)
        i = bisect.bisect_right(times, t) - 1
        tau = t - times[i]
        x, vx, ax = _eval(self._x, i, tau)
        y, vy, ay = _eval(self._y, i, tau)
        return Reference(t, x, y, vx, vy, ax, ay)


def _eval(seg: _CubicSegments, i: int, tau: float) -> tuple[float, float, float]:
    a, b, c, d = seg.a[i], seg.b[i], seg.c[i], seg.d[i]
    return (
        a + tau * (b + tau * (c + tau * d)),
        b + tau * (2.0 * c + 3.0 * d * tau),
        2.0 * c + 6.0 * d * tau,
    )


def start_off_path(
    trajectory: Trajectory, offset_m: float, turn_rad: float
) -> tuple[float, float, float]:
    """(x, y, θ) ``offset_m`` to the left of the trajectory's start (right when negative),
    the heading ``turn_rad`` off its start heading (+x where it starts at rest)."""
    ref = trajectory.sample(0.0)
    heading = math.atan2(ref.vy, ref.vx) if math.hypot(ref.vx, ref.vy) > 1e-9 else 0.0
    return (
        ref.x - offset_m * math.sin(heading),
        ref.y + offset_m * math.cos(heading),
        heading + turn_rad,
    )


@dataclass(frozen=True, slots=True)
class Anchored:
    """A trajectory moved onto a start pose: its origin at (x0, y0), its +x along θ0.

    ``anchor = "start_pose"`` wraps the configured trajectory in this when tracking starts,
    so a shape defined from the origin heading +x runs from wherever the rover stands.
    """

    inner: Trajectory
    x0: float
    y0: float
    theta0: float

    @property
    def end_time_s(self) -> float:
        return self.inner.end_time_s

    def sample(self, t: float) -> Reference:
        r = self.inner.sample(t)
        c, s = math.cos(self.theta0), math.sin(self.theta0)
        return Reference(
            t=r.t,
            x=self.x0 + c * r.x - s * r.y,
            y=self.y0 + s * r.x + c * r.y,
            vx=c * r.vx - s * r.vy,
            vy=s * r.vx + c * r.vy,
            ax=c * r.ax - s * r.ay,
            ay=s * r.ax + c * r.ay,
        )
