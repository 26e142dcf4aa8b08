"""The excitation ``rover-driver identify`` drives: steps and chirps that stay in a circle.

:func:`plan_excitation` lays out, from the ``[vehicle]`` limits and ``[identify]``:

1. **speed steps** (turn rate 0): two levels, each forward, rest, the same backward, rest —
   the backward step brings the rover back to where the forward one took it;
2. **turn-rate steps in place** (speed 0): two levels, each left, rest, right, rest;
3. a **speed chirp** (turn rate 0): ``A sin φ(τ)``, zero mean, its lowest frequency high
   enough that the excursion ``A / (π f0)`` stays within half the area;
4. a **turn-rate chirp in place**.

The steps are fitted, the chirps held out to score the fit (``role``). Speed and turn are
never excited together, so each channel is seen alone (on a wheel-limited rover the two
share the wheels' acceleration). The largest speed is the one whose step and braking
distance fit :data:`AREA_SHARE` of the area: every translation comes back, so the rover
stays near its start line.

:class:`ExcitationTrajectory` is the plan's open-loop path (the ideal unicycle driven by
it: the reference the log and the live view draw). :class:`ExcitationCycle` is the
control cycle of an identify run: it commands the plan instead of the controller's output,
within the speed, turn-rate and wheel limits (not the acceleration limits: those are what
it measures), brakes within all of them like every cycle, and stops the run when the rover
would leave the area (its distance from the start plus its braking distance). Pure: no
clock, times come in.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.cycle import ControlCycle, ControlRow, control_row
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import Anchored, Trajectory
from rover_driver.control.unicycle import advance
from rover_driver.params import param
from rover_driver.types import Pose2D, Reference

__all__ = [
    "ExcitationCycle",
    "ExcitationPlan",
    "ExcitationTrajectory",
    "IdentifyParams",
    "Segment",
    "plan_excitation",
]

#: a step's travel plus its braking distance fit this share of the area's radius
AREA_SHARE = 0.6
#: the chirps' excursion A / (π f0) fits this share of it
CHIRP_AREA_SHARE = 0.4
#: the nominal path's sample step (s)
_PATH_DT_S = 0.01
#: the rover stands still when over this window (s) ...
STILL_WINDOW_S = 0.3
#: ... it moved and turned less than this share of [vehicle]'s max speed and turn rate
STILL_SHARE = 0.01


@dataclass(frozen=True, slots=True)
class IdentifyParams:
    """``[identify]``: the excitation of ``rover-driver identify``."""

    area_m: float = param(
        3.0,
        unit="m",
        gt=0.2,
        le=1000.0,
        description="radius of the free circle around the start: the rover stops before it "
        "would leave it",
    )
    speed_mps: float = param(
        0.0,
        unit="m/s",
        ge=0.0,
        le=50.0,
        description="the largest speed step; 0: 0.6 × [vehicle] max_speed_mps; always within "
        "the area",
    )
    turn_rate_radps: float = param(
        0.0,
        unit="rad/s",
        ge=0.0,
        le=50.0,
        description="the largest turn-rate step; 0: 0.5 × [vehicle] max_yaw_rate_radps",
    )
    step_s: float = param(2.5, unit="s", gt=0.2, le=60.0, description="each step is held this long")
    rest_s: float = param(
        1.5,
        unit="s",
        ge=0.2,
        le=60.0,
        description="rest after each step; it lasts until the rover stands still, up to "
        "rest_wait_s more",
    )
    rest_wait_s: float = param(
        4.0,
        unit="s",
        ge=0.0,
        le=60.0,
        description="a rest waits at most this much longer for the rover to stand still",
    )
    chirp_s: float = param(
        12.0, unit="s", ge=0.0, le=600.0, description="each chirp's length; 0: no chirps"
    )
    chirp_max_hz: float = param(
        1.5, unit="Hz", gt=0.0, le=20.0, description="the chirps sweep up to this frequency"
    )


@dataclass(frozen=True, slots=True)
class Segment:
    """A stretch of the plan: a step (``amplitude`` held) or a chirp (``amplitude·sin φ``)
    on one channel (``speed`` or ``turn``; ``rest``: both zero). ``role``: ``fit`` (the
    fit uses it) or ``check`` (held out to score the fit)."""

    name: str
    start_s: float
    end_s: float
    channel: str
    amplitude: float = 0.0
    chirp_from_hz: float = 0.0  # a chirp: the linear sweep f0 → f1 over the segment
    chirp_to_hz: float = 0.0
    role: str = "fit"

    def value(self, t: float) -> float:
        tau = t - self.start_s
        if self.chirp_to_hz <= 0.0:
            return self.amplitude
        f0, f1, length = self.chirp_from_hz, self.chirp_to_hz, self.end_s - self.start_s
        phase = 2.0 * math.pi * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * length))
        return self.amplitude * math.sin(phase)


@dataclass(frozen=True)
class ExcitationPlan:
    segments: tuple[Segment, ...]
    area_m: float
    rest_wait_s: float = 0.0  # each rest waits at most this long for the rover to stop

    @property
    def duration_s(self) -> float:
        """Its length if no rest waits."""
        return self.segments[-1].end_s

    @property
    def longest_s(self) -> float:
        """Its length if every rest waits as long as it may."""
        rests = sum(1 for s in self.segments if s.channel == "rest")
        return self.duration_s + rests * self.rest_wait_s

    def segment_at(self, t: float) -> Segment | None:
        for segment in self.segments:
            if segment.start_s <= t < segment.end_s:
                return segment
        return None

    def command_at(self, t: float) -> tuple[float, float]:
        """(v, ω) the plan commands at plan time ``t`` (zero outside it)."""
        segment = self.segment_at(t)
        if segment is None or segment.channel == "rest":
            return 0.0, 0.0
        value = segment.value(t)
        return (value, 0.0) if segment.channel == "speed" else (0.0, value)

    def as_records(self) -> list[dict[str, float | str]]:
        """The segments as plain data (the log's record of the plan)."""
        return [dataclasses.asdict(s) for s in self.segments]

    @classmethod
    def from_records(cls, records: list[dict[str, float | str]], area_m: float) -> ExcitationPlan:
        return cls(tuple(Segment(**r) for r in records), area_m)  # type: ignore[arg-type]

    def waits_at(self, t: float) -> bool:
        """``t`` is at the end of a rest: the plan holds there until the rover stops."""
        segment = self.segment_at(t)
        return segment is not None and segment.channel == "rest" and segment.end_s - t <= 0.2


def _largest_speed(step_s: float, decel_mps2: float, reach_m: float) -> float:
    """The speed v with v·step_s + v²/(2·decel) = reach_m."""
    k = 0.5 / decel_mps2
    return (-step_s + math.sqrt(step_s * step_s + 4.0 * k * reach_m)) / (2.0 * k)


def plan_excitation(
    vehicle: VehicleParams,
    params: IdentifyParams,
    wheel_tolerance_radps: float = math.inf,
    tolerance_fraction: float = 0.0,
) -> ExcitationPlan:
    """The plan for a rover with ``vehicle``'s limits in ``params.area_m`` (see above).

    A link that takes wheel feedback further than ``wheel_tolerance_radps`` +
    ``tolerance_fraction`` × the setpoint from the setpoint for a contradiction (the CAN
    link: impersonation) bounds the excitation so that even a rover that has not moved yet
    is within it: a step from rest by at most 90 % of tolerance / (1 − fraction) of wheel
    speed, a chirp's amplitude by 90 % of half the tolerance."""
    p = params
    step_room = 0.9 * wheel_tolerance_radps / (1.0 - tolerance_fraction)
    swing_room = 0.9 * wheel_tolerance_radps / 2.0
    speed = min(
        p.speed_mps or 0.6 * vehicle.max_speed_mps,
        vehicle.max_speed_mps,
        _largest_speed(p.step_s, vehicle.max_decel_mps2, AREA_SHARE * p.area_m),
    )
    turn = min(p.turn_rate_radps or 0.5 * vehicle.max_yaw_rate_radps, vehicle.max_yaw_rate_radps)
    track = vehicle.track_width_m
    wheel_room = vehicle.max_wheel_speed_radps * vehicle.wheel_radius_m
    speed, turn = min(speed, wheel_room), min(turn, 2.0 * wheel_room / track)
    r = vehicle.wheel_radius_m
    speed, turn = min(speed, step_room * r), min(turn, 2.0 * step_room * r / track)
    swing = {"speed": swing_room * r, "turn": 2.0 * swing_room * r / track}
    segments: list[Segment] = []
    t = 0.0

    def add(name: str, length: float, channel: str, **kw: float | str) -> None:
        nonlocal t
        segments.append(Segment(name, t, t + length, channel, **kw))  # type: ignore[arg-type]
        t += length

    add("rest", 1.0, "rest")
    for channel, top in (("speed", speed), ("turn", turn)):
        for level in (0.5 * top, top):
            for sign in (1.0, -1.0):
                add(
                    f"{channel} step {sign * level:+.3g}", p.step_s, channel, amplitude=sign * level
                )
                add("rest", p.rest_s, "rest")
    if p.chirp_s > 0.0:
        amplitude = 0.5 * speed
        lowest = max(0.05, amplitude / (math.pi * CHIRP_AREA_SHARE * p.area_m))
        highest = max(p.chirp_max_hz, 2.0 * lowest)
        for channel, half in (("speed", amplitude), ("turn", 0.5 * turn)):
            a = min(half, swing[channel])
            add(
                f"{channel} chirp",
                p.chirp_s,
                channel,
                amplitude=a,
                chirp_from_hz=lowest,
                chirp_to_hz=highest,
                role="check",
            )
            add("rest", p.rest_s, "rest")
    return ExcitationPlan(tuple(segments), p.area_m, p.rest_wait_s)


class ExcitationTrajectory:
    """The plan's open-loop path from the origin heading +x (anchored at the start pose by
    the service): what an ideal unicycle driven by the plan does."""

    def __init__(self, plan: ExcitationPlan) -> None:
        self.plan = plan
        count = math.ceil(plan.duration_s / _PATH_DT_S) + 1
        self._t = _PATH_DT_S * np.arange(count)
        path = np.zeros((count, 5))  # x, y, θ, v, ω
        x = y = theta = 0.0
        for k, t in enumerate(self._t):
            v, omega = plan.command_at(float(t))
            path[k] = (x, y, theta, v, omega)
            x, y, theta = advance(x, y, theta, v, omega, _PATH_DT_S)
        self._path = path

    @property
    def end_time_s(self) -> float:
        return self.plan.duration_s

    def heading(self, t: float) -> float:
        """The open-loop path's heading at ``t`` (rad, from +x, unwrapped)."""
        return float(self._path[self._index(t), 2])

    def _index(self, t: float) -> int:
        return min(max(int(t / _PATH_DT_S), 0), len(self._t) - 1)

    def sample(self, t: float) -> Reference:
        x, y, theta, v, omega = self._path[self._index(t)]
        c, s = math.cos(theta), math.sin(theta)
        return Reference(t, x, y, v * c, v * s, -v * omega * s, v * omega * c)


def _path_of(trajectory: Trajectory) -> tuple[ExcitationTrajectory, float]:
    """The excitation inside ``trajectory`` and the heading it was anchored at."""
    if isinstance(trajectory, Anchored):
        inner, theta0 = trajectory.inner, trajectory.theta0
    else:
        inner, theta0 = trajectory, 0.0
    if not isinstance(inner, ExcitationTrajectory):
        raise TypeError("an ExcitationCycle follows an ExcitationTrajectory")
    return inner, theta0


class StillWatch:
    """Whether the rover stands still: over the last :data:`STILL_WINDOW_S` of poses it
    moved less than ``speed_mps`` and turned less than ``turn_radps`` times the window."""

    def __init__(self, speed_mps: float, turn_radps: float) -> None:
        self.speed_mps, self.turn_radps = speed_mps, turn_radps
        self._poses: deque[Pose2D] = deque()

    def reset(self) -> None:
        self._poses.clear()

    def update(self, pose: Pose2D) -> bool:
        """Take a pose; True once the window is full and the rover stood still in it."""
        poses = self._poses
        if poses and pose.t <= poses[-1].t:
            return False  # the same pose again (or an older one): no news
        poses.append(pose)
        while len(poses) > 1 and pose.t - poses[1].t >= STILL_WINDOW_S:
            poses.popleft()
        first = poses[0]
        span_s = pose.t - first.t
        if span_s < STILL_WINDOW_S:
            return False
        moved_m = math.hypot(pose.x - first.x, pose.y - first.y)
        turned_rad = abs(wrap_to_pi(pose.theta - first.theta))
        return moved_m < self.speed_mps * span_s and turned_rad < self.turn_radps * span_s


class ExcitationCycle(ControlCycle):
    """The control cycle of an identify run (see the module's docstring): the service asks
    it as it asks a :class:`ControlCycle`, and every rule of ``run`` stays the service's.

    It keeps the plan's own clock (the rows' ``trajectory_t``): it runs with the loop, but
    holds at the end of a rest while the rover still moves (at most ``rest_wait_s``), so
    every step starts from rest whatever the rover's lag; :attr:`done` at the plan's end."""

    def __init__(
        self,
        trajectory: Trajectory,
        controller: ControllerParams,
        vehicle: VehicleParams,
        period_s: float,
    ) -> None:
        super().__init__(trajectory, controller, vehicle, period_s)
        self._path, self._theta0 = _path_of(trajectory)
        self.plan = self._path.plan
        start = trajectory.sample(0.0)
        self._centre = (start.x, start.y)  # the area's (again at each restart: anchored)
        inf = math.inf
        self._stepping = dataclasses.replace(
            vehicle, max_accel_mps2=inf, max_decel_mps2=inf, max_yaw_accel_radps2=inf
        )
        self._still = StillWatch(
            STILL_SHARE * vehicle.max_speed_mps, STILL_SHARE * vehicle.max_yaw_rate_radps
        )
        self._left_area = ""
        self.plan_t = 0.0  # the plan's clock
        self._waited_s = 0.0  # at the end of this rest
        self._last_t: float | None = None

    @property
    def done(self) -> bool:
        return self.plan_t >= self.plan.duration_s

    @property
    def divergence_reason(self) -> str | None:
        return self._left_area or None

    def restart(self, trajectory: Trajectory | None = None) -> None:
        """Tracking starts or resumes: the plan goes on where it was (the anchored path,
        its heading and its start, the area's centre, are taken once here)."""
        super().restart(trajectory)
        self._path, self._theta0 = _path_of(self.trajectory)
        start = self.trajectory.sample(0.0)
        self._centre = (start.x, start.y)
        self._left_area = ""
        self._last_t = None
        self._still.reset()

    def _advance_plan(self, t: float, pose: Pose2D) -> None:
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        still = self._still.update(pose)
        plan = self.plan
        if plan.waits_at(self.plan_t) and not still and self._waited_s < plan.rest_wait_s:
            self._waited_s += dt
            return
        self.plan_t += dt
        if not plan.waits_at(self.plan_t):
            self._waited_s = 0.0

    def track(
        self,
        t: float,
        pose: Pose2D,
        pose_age_s: float | None,
        trajectory_t: float,
        loop_dt_s: float,
        state: str = "TRACKING",
    ) -> ControlRow:
        """The plan's command now, stepped within the speed, turn-rate and wheel limits;
        ``diverging`` once the rover would leave the area."""
        del trajectory_t  # the plan keeps its own clock
        self._advance_plan(t, pose)
        plan_t = self.plan_t
        v, omega = self.plan.command_at(plan_t)
        limiter = self._limiter
        limiter.params = self._stepping
        command = limiter.limit_values(v, omega, loop_dt_s)
        limiter.params = self._vehicle  # braking (hold) stays within every limit
        self._history.append(t, command.v, command.omega)
        distance_m = math.hypot(pose.x - self._centre[0], pose.y - self._centre[1])
        braking_m = command.v * command.v / (2.0 * self._vehicle.max_decel_mps2)
        if distance_m + braking_m >= self.plan.area_m and not self._left_area:
            self._left_area = (
                f"the rover is {distance_m:.2f} m from its start and needs {braking_m:.2f} m "
                f"to stop: it would leave [identify] area_m = {self.plan.area_m:g} m"
            )
        reference = self.trajectory.sample(plan_t)
        row = control_row(t, state, loop_dt_s, plan_t, pose, pose_age_s, reference, None, command)
        return row._replace(
            valid=True,
            theta_d=self._theta0 + self._path.heading(plan_t),  # the open-loop path's heading
            v_desired=v,
            omega_desired=omega,
            diverging=bool(self._left_area),
        )
