"""The tracking scenario suite: the project's controller against the classical law, cell by
cell (``python -m benchmarks.tracking_suite [--quick]``).

Each *cell* is one trajectory under one set of real-world conditions:

* trajectories — the paper's aperiodic (5.1) and periodic (5.2) cases (the paper's
  setting: no limits, start [0 0 0], 1 m off), a circle r = 3 m at 1 m/s and the default
  figure-eight (limits 2 m/s, 3 rad/s), all from the pose [0 0 0];
* conditions — the loop rate (100/50/10 Hz); a matched heading disturbance
  d(t) = 0.4·sin t rad/s added to ω; pose latency (20/50 ms: each pose is that old when
  it arrives); pose noise (σ = 1 cm on x and y, 0.5° on θ, seeded: the same draws for every
  law); a far start (2 m off the path, the heading 2.5 rad off); and the calibrated
  ArduPilot Rover response (:mod:`sim_bridge.ardupilot_response`: 40 ms dead time, the
  speed and turn-rate lags, the acceleration limits, commands taken by a 50 Hz vehicle
  loop) with its 40 Hz pose stream (20/20/20/40 ms apart, 5–20 ms late).

The plant is the exact unicycle, integrated in 1 ms steps when the disturbance varies
inside a hold (exactly per hold otherwise), so it is finer than any control period. Every
law runs through the project's own command limiter. Metrics: RMS and max position error
for t ≥ 10 s, the final error, max |ω|, the ω jitter (step-to-step RMS of ω) for t ≥ 10 s, and
flags: *diverged* (RMS > 1 m, or a non-finite state), *chatter* (without pose noise, ω turns
back in more than a quarter of the periods, by more than 0.05 rad/s each way: a
self-excited oscillation, not the reference's own turning; under pose noise ω's jitter is
what the noise makes of it, reported against the previous default).

A cell is a *win* when the default controller's RMS is more than 0.1 mm below the
baseline's, a *tie* within 0.1 mm, a *loss* otherwise — and whenever it diverges or
chatters, even where the baseline does too.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rover_driver.control import unicycle
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.drivetrain import Drivetrain, DrivetrainParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.limiter import CommandLimiter
from rover_driver.control.trajectories import (
    Circle,
    FigureEight,
    PaperAperiodic,
    PaperPeriodic,
    Trajectory,
    start_off_path,
)
from rover_driver.types import Pose2D, Twist
from sim_bridge.ardupilot_response import GuidedResponse, Limits

from benchmarks.common import Row, report
from benchmarks.kanayama import KanayamaGains, kanayama

SCORE_AFTER_S = 10.0
DIVERGED_RMS_M = 1.0
CHATTER_STEP_RADPS = 0.05
CHATTER_SHARE = 0.25
TIE_M = 1e-4
NOISE_XY_M = 0.01
NOISE_THETA_RAD = math.radians(0.5)
DISTURBANCE_RADPS = 0.4
FAR_START = (2.0, 2.5)  # m off the path, rad off its heading
VEHICLE_LOOP_MS = 20
ACTUATOR_LOOP_MS = 5  # the envelope's drivetrain is stepped this often
AUTOPILOT_STREAM_MS = (20, 20, 20, 40)  # 40 Hz granted by a 50 Hz loop
AUTOPILOT_LATE_MS = (5, 20)
AUTOPILOT_LIMITS = Limits(3.0, math.radians(120.0), 1.0, 0.0, math.radians(120.0), 0.0)

#: the circle's and the figure-eight's limits: 2 m/s and 3 rad/s, the rest out of the way
SHAPE_LIMITS = VehicleParams(
    max_speed_mps=2.0,
    max_yaw_rate_radps=3.0,
    max_wheel_speed_radps=1000.0,
    max_accel_mps2=1e6,
    max_decel_mps2=1e6,
    max_yaw_accel_radps2=1e6,
)

TRAJECTORIES: dict[str, tuple[Trajectory, float, VehicleParams]] = {
    "aperiodic": (PaperAperiodic(), 30.0, VehicleParams.unlimited()),
    "periodic": (PaperPeriodic(), 20.0, VehicleParams.unlimited()),
    "circle": (
        Circle(center_x_m=0.0, center_y_m=3.0, radius_m=3.0, speed_mps=1.0),
        30.0,
        SHAPE_LIMITS,
    ),
    "figure_eight": (
        FigureEight(),
        30.0,
        SHAPE_LIMITS,
    ),
}


@dataclass(frozen=True)
class Scenario:
    trajectory: str
    rate_hz: float = 50.0
    disturbed: bool = False
    latency_ms: int = 0
    noisy: bool = False
    far_start: bool = False
    autopilot: bool = False
    #: a drivetrain the driver is not told about (the envelope, ``benchmarks.envelope``)
    drivetrain: DrivetrainParams | None = None
    #: poses at this rate instead of one a control period
    pose_rate_hz: float | None = None

    @property
    def label(self) -> str:
        parts = [self.trajectory, f"{self.rate_hz:g} Hz"]
        if self.pose_rate_hz is not None:
            parts.append(f"poses {self.pose_rate_hz:g} Hz")
        if self.autopilot:
            parts.append("ArduPilot response")
        if self.drivetrain is not None:
            parts.append(drivetrain_label(self.drivetrain))
        if self.latency_ms:
            parts.append(f"{self.latency_ms} ms late")
        if self.noisy:
            parts.append("noisy")
        if self.far_start:
            parts.append("far start")
        if self.disturbed:
            parts.append("disturbed")
        return ", ".join(parts)

    @property
    def latency_floor_s(self) -> float:
        """What a user would configure as the link's known pose latency."""
        return AUTOPILOT_LATE_MS[0] / 1000.0 if self.autopilot else self.latency_ms / 1000.0


def drivetrain_label(a: DrivetrainParams) -> str:
    """The drivetrain's departures from ideal, e.g. "lag 0.15 s, accel 1 m/s²"."""
    parts = []
    if a.time_constant_s:
        parts.append(f"lag {a.time_constant_s:g} s")
    if a.dead_time_s:
        parts.append(f"dead {a.dead_time_s:g} s")
    if math.isfinite(a.accel_mps2):
        parts.append(f"accel {a.accel_mps2:g} m/s²")
    if math.isfinite(a.yaw_accel_radps2):
        parts.append(f"yaw accel {a.yaw_accel_radps2:g} rad/s²")
    if a.speed_gain != 1.0:
        parts.append(f"speed ×{a.speed_gain:g}")
    if a.turn_gain != 1.0:
        parts.append(f"turn ×{a.turn_gain:g}")
    return ", ".join(parts) or "ideal drivetrain"


def scenarios() -> list[Scenario]:
    """The full grid: 16 condition sets per trajectory, the autopilot where it can follow."""
    cells = []
    for name in TRAJECTORIES:
        for disturbed in (False, True):
            for rate in (100.0, 50.0, 10.0):
                cells.append(Scenario(name, rate, disturbed))
            for latency in (20, 50):
                cells.append(Scenario(name, 50.0, disturbed, latency_ms=latency))
            cells.append(Scenario(name, 50.0, disturbed, noisy=True))
            cells.append(Scenario(name, 50.0, disturbed, far_start=True))
        cells.append(Scenario(name, 50.0, noisy=True, latency_ms=50))
        cells.append(Scenario(name, 10.0, latency_ms=50))
        if name != "periodic":  # 40 m/s is beyond any autopilot's limits
            cells.append(Scenario(name, 50.0, autopilot=True))
    return cells


def quick_scenarios() -> list[Scenario]:
    """A subset that runs in seconds: one cell per mechanism."""
    return [
        Scenario("aperiodic", 50.0),
        Scenario("circle", 50.0, disturbed=True),
        Scenario("periodic", 50.0),
        Scenario("figure_eight", 50.0, latency_ms=50),
        Scenario("figure_eight", 50.0, far_start=True),
        Scenario("aperiodic", 50.0, autopilot=True),
    ]


# --- laws --------------------------------------------------------------------------------


class Law:
    """A controller under test: a command from the latest pose (measured ``pose.t``, arrived
    ``arrival_s``) at time ``now_s``, within the vehicle's limits."""

    name = "law"
    #: set by a law whose run ended in a failsafe (the service would stop the vehicle)
    failsafe = False

    def command(self, now_s: float, pose: Pose2D, arrival_s: float, loop_dt_s: float) -> Twist:
        raise NotImplementedError


class ProjectLaw(Law):
    """The driver's control cycle, fed as the service feeds it."""

    def __init__(
        self, name: str, params: ControllerParams, scenario: Scenario, latency_floor_s: float
    ) -> None:
        trajectory = TRAJECTORIES[scenario.trajectory][0]
        self.name = name
        self._cycle = ControlCycle(trajectory, params, vehicle_of(scenario), 1.0 / scenario.rate_hz)
        self._floor_s = latency_floor_s

    def command(self, now_s: float, pose: Pose2D, arrival_s: float, loop_dt_s: float) -> Twist:
        # the service: trajectory time of the measurement, its age on the local clock
        measured_s = arrival_s - self._floor_s
        row = self._cycle.track(now_s, pose, now_s - measured_s, measured_s, loop_dt_s)
        if row.diverging:  # the service's failsafe: it stops the vehicle and the run
            self.failsafe = True
        return Twist(row.v, row.omega)


class KanayamaLaw(Law):
    name = "kanayama"

    def __init__(self, scenario: Scenario, gains: KanayamaGains | None = None) -> None:
        self._trajectory = TRAJECTORIES[scenario.trajectory][0]
        self._limiter = CommandLimiter(vehicle_of(scenario))
        self._gains = gains or KanayamaGains()

    def command(self, now_s: float, pose: Pose2D, arrival_s: float, loop_dt_s: float) -> Twist:
        v, omega = kanayama(pose, self._trajectory.sample(arrival_s), self._gains)
        limited = self._limiter.limit_values(v, omega, loop_dt_s)
        return Twist(limited.v, limited.omega)


LawFactory = Callable[[Scenario], Law]

#: the driver's limits against the autopilot: those of configs/sim-mavlink.toml, within
#: its ATC_ACCEL_MAX 1 m/s² and ATC_STR_RAT_MAX / ATC_STR_ACC_MAX 120 °/s(²)
AUTOPILOT_VEHICLE = VehicleParams(
    max_speed_mps=2.0,
    max_yaw_rate_radps=2.0,
    max_wheel_speed_radps=1000.0,
    max_accel_mps2=0.9,
    max_decel_mps2=0.9,
    max_yaw_accel_radps2=2.0,
)


def vehicle_of(scenario: Scenario) -> VehicleParams:
    """The limits the driver is configured with in this cell."""
    return AUTOPILOT_VEHICLE if scenario.autopilot else TRAJECTORIES[scenario.trajectory][2]


def paper_law(scenario: Scenario) -> Law:
    return ProjectLaw("paper", ControllerParams.paper(), scenario, 0.0)


def previous_law(scenario: Scenario) -> Law:
    """The default before the extensions (full mode with the paper's gains and the eq. 23
    differentiator), fed as the service fed it then (the pose's arrival time)."""
    return ProjectLaw("previous", ControllerParams.paper(mode="full"), scenario, 0.0)


AUTOPILOT_DELAY_S = 0.07  # 40 ms dead time + the 50 Hz loop's wait + the turn lag's 2ζ/ωn
AUTOPILOT_SPEED_OBSERVER_S = 10.0  # its speed loop settles 2 % high (speed gain 1.02)


def default_params(scenario: Scenario) -> ControllerParams:
    """The default controller, configured for the vehicle of the cell: against the autopilot
    as configs/sim-mavlink.toml configures it for ArduPilot Rover."""
    params = ControllerParams()
    if scenario.autopilot:
        params = dataclasses.replace(
            params, actuator_delay_s=AUTOPILOT_DELAY_S, speed_observer_s=AUTOPILOT_SPEED_OBSERVER_S
        )
    return params


def default_law(scenario: Scenario) -> Law:
    """The default, fed as the service feeds it ([service] pose_latency_s: the known floor)."""
    return ProjectLaw("default", default_params(scenario), scenario, scenario.latency_floor_s)


def kanayama_law(scenario: Scenario) -> Law:
    return KanayamaLaw(scenario)


# --- the simulation ------------------------------------------------------------------------


#: a cell's tail: its last this long (s)
TAIL_S = 5.0


@dataclass
class CellResult:
    rms_m: float
    max_m: float
    final_m: float
    max_abs_omega_radps: float
    omega_jitter_radps: float
    diverged: bool
    chatter: bool
    #: the law stopped the run (the driver's divergence failsafe) at this time (s)
    failsafe_s: float | None = None
    #: the largest error over the last ``TAIL_S`` of the run (m): where it ended up
    tail_max_m: float = math.inf

    @property
    def failsafe(self) -> bool:
        return self.failsafe_s is not None

    @property
    def failed(self) -> bool:
        return self.diverged or self.chatter or self.failsafe


def start_pose(scenario: Scenario) -> tuple[float, float, float]:
    if not scenario.far_start:
        return 0.0, 0.0, 0.0
    # to the left of the path, the heading turned away from it
    return start_off_path(TRAJECTORIES[scenario.trajectory][0], *FAR_START)


@dataclass
class _Clock:
    """Integer-millisecond event times of one cell."""

    control: list[int]
    measure: list[int]
    vehicle: list[int] = field(default_factory=list)


def _schedule(
    scenario: Scenario, duration_ms: int, rng: np.random.Generator
) -> tuple[_Clock, dict[int, int]]:
    period_ms = round(1000.0 / scenario.rate_hz)
    if scenario.autopilot:
        measure, t, i = [], 0, 0
        while t <= duration_ms:
            measure.append(t)
            t += AUTOPILOT_STREAM_MS[i % len(AUTOPILOT_STREAM_MS)]
            i += 1
        low, high = AUTOPILOT_LATE_MS
        late = {m: int(rng.integers(low, high + 1)) for m in measure}
        control = list(range(7, duration_ms + 1, period_ms))  # not in phase with the vehicle
        vehicle = list(range(0, duration_ms + 1, VEHICLE_LOOP_MS))
        return _Clock(control, measure, vehicle), late
    pose_ms = period_ms if scenario.pose_rate_hz is None else round(1000.0 / scenario.pose_rate_hz)
    measure = list(range(0, duration_ms + 1, pose_ms))
    late = dict.fromkeys(measure, scenario.latency_ms)
    control = list(range(0, duration_ms + 1, period_ms))
    vehicle = (
        [] if scenario.drivetrain is None else list(range(0, duration_ms + 1, ACTUATOR_LOOP_MS))
    )
    return _Clock(control, measure, vehicle), late


def _response(scenario: Scenario) -> Callable[[float, Twist], Twist] | None:
    """The vehicle's own loop: one step from ``t_s`` with the latest command held, the
    motion over it; None: the command is the motion."""
    if scenario.autopilot:
        guided = GuidedResponse()
        return lambda _, command: guided.step(command, AUTOPILOT_LIMITS, VEHICLE_LOOP_MS / 1000.0)
    if scenario.drivetrain is not None:
        drivetrain = Drivetrain(scenario.drivetrain)
        dt = ACTUATOR_LOOP_MS / 1000.0
        return lambda t_s, command: Twist(*drivetrain.step(t_s, command.v, command.omega, dt))
    return None


def run_cell(scenario: Scenario, law: Law, seed: int = 0) -> CellResult:  # noqa: PLR0912, PLR0915
    trajectory, duration_s, _ = TRAJECTORIES[scenario.trajectory]
    duration_ms = round(duration_s * 1000)
    rng = np.random.default_rng(seed)
    clock, late = _schedule(scenario, duration_ms, rng)
    noise = rng.normal(size=(len(clock.measure), 3))
    x, y, theta = start_pose(scenario)
    response = _response(scenario)
    applied = Twist(0.0, 0.0)  # what the wheels do now
    latest_command = Twist(0.0, 0.0)
    in_flight: deque[tuple[int, Pose2D]] = deque()  # (arrival ms, pose), in arrival order
    current: tuple[int, Pose2D] | None = None
    measure_index = {t: i for i, t in enumerate(clock.measure)}
    control_set = set(clock.control)
    vehicle_set = set(clock.vehicle)
    events = sorted(control_set | set(clock.measure) | vehicle_set)
    t_prev_ms = 0
    errors: list[float] = []
    omegas: list[float] = []
    error = 0.0
    last_control_ms: int | None = None
    failsafe_s: float | None = None
    for t_ms in events:
        # --- the plant up to this event --------------------------------------------------
        span_ms = t_ms - t_prev_ms
        if span_ms > 0:
            if scenario.disturbed:
                for j in range(span_ms):
                    mid_s = (t_prev_ms + j + 0.5) / 1000.0
                    d = DISTURBANCE_RADPS * math.sin(mid_s)
                    x, y, theta = unicycle.advance(x, y, theta, applied.v, applied.omega + d, 1e-3)
            else:
                x, y, theta = unicycle.advance(
                    x, y, theta, applied.v, applied.omega, span_ms / 1000.0
                )
            t_prev_ms = t_ms
        if not all(math.isfinite(q) for q in (x, y, theta)) or abs(x) + abs(y) > 1e6:
            return CellResult(math.inf, math.inf, math.inf, math.inf, math.inf, True, False)
        t_s = t_ms / 1000.0
        # --- a pose is measured ------------------------------------------------------------
        i = measure_index.get(t_ms)
        if i is not None:
            nx, ny, nt = noise[i] if scenario.noisy else (0.0, 0.0, 0.0)
            pose = Pose2D(
                t_s,
                x + NOISE_XY_M * nx,
                y + NOISE_XY_M * ny,
                wrap_to_pi(theta + NOISE_THETA_RAD * nt),
            )
            in_flight.append((t_ms + late[t_ms], pose))
        # --- the vehicle's own loop takes the latest command ---------------------------
        if response is not None and t_ms in vehicle_set:
            applied = response(t_s, latest_command)
        # --- the driver's control period ------------------------------------------------
        if t_ms in control_set:
            while in_flight and in_flight[0][0] <= t_ms:
                arrived = in_flight.popleft()
                if current is None or arrived[1].t > current[1].t:
                    current = arrived
            ref = trajectory.sample(t_s)
            error = math.hypot(x - ref.x, y - ref.y)
            loop_dt_s = (
                1.0 / scenario.rate_hz
                if last_control_ms is None
                else (t_ms - last_control_ms) / 1000.0
            )
            last_control_ms = t_ms
            if current is None:
                command = Twist(0.0, 0.0)
            else:
                command = law.command(t_s, current[1], current[0] / 1000.0, loop_dt_s)
            if law.failsafe and failsafe_s is None:
                failsafe_s = t_s
            if failsafe_s is not None:
                command = Twist(0.0, 0.0)  # stopped: what a real run does after a failsafe
            latest_command = command
            if response is None:
                applied = command
            if t_s >= SCORE_AFTER_S:
                errors.append(error)
                omegas.append(command.omega)
    e = np.asarray(errors)
    w = np.asarray(omegas)
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(w))):
        return CellResult(math.inf, math.inf, math.inf, math.inf, math.inf, True, False)
    rms = float(np.sqrt(np.mean(e**2)))
    jitter = float(np.sqrt(np.mean(np.diff(w) ** 2))) if len(w) > 1 else 0.0
    # chatter: ω turning back and forth from one period to the next (both steps > 0.05 rad/s)
    step = np.diff(w)
    big = np.abs(step) > CHATTER_STEP_RADPS
    reversals = (step[1:] * step[:-1] < 0.0) & big[1:] & big[:-1]
    reversal_share = float(np.mean(reversals)) if len(reversals) else 0.0
    return CellResult(
        rms_m=rms,
        max_m=float(np.max(e)),
        final_m=error,
        max_abs_omega_radps=float(np.max(np.abs(w))),
        omega_jitter_radps=jitter,
        diverged=rms > DIVERGED_RMS_M,
        chatter=reversal_share > CHATTER_SHARE and not scenario.noisy,
        failsafe_s=failsafe_s,
        tail_max_m=float(np.max(e[-max(1, round(TAIL_S * scenario.rate_hz)) :])),
    )


# --- the comparison -----------------------------------------------------------------------


def verdict(ours: CellResult, baseline: CellResult) -> str:
    if ours.failed:  # even where the baseline fails too: neither may diverge or chatter
        return "loss"
    if baseline.failed and not ours.failed:
        return "win"
    if abs(ours.rms_m - baseline.rms_m) <= TIE_M:
        return "tie"
    return "win" if ours.rms_m < baseline.rms_m else "loss"


@dataclass
class SuiteResult:
    scenarios: list[Scenario]
    results: dict[str, list[CellResult]]  # law name → one result per scenario

    def verdicts(self, ours: str = "default", baseline: str = "kanayama") -> list[str]:
        return [
            verdict(a, b) for a, b in zip(self.results[ours], self.results[baseline], strict=True)
        ]

    def count(self, ours: str = "default", baseline: str = "kanayama") -> dict[str, int]:
        v = self.verdicts(ours, baseline)
        return {k: v.count(k) for k in ("win", "tie", "loss")}


DEFAULT_LAWS: tuple[LawFactory, ...] = (paper_law, previous_law, default_law, kanayama_law)


def run_suite(cells: Sequence[Scenario], laws: Iterable[LawFactory] = DEFAULT_LAWS) -> SuiteResult:
    results: dict[str, list[CellResult]] = {}
    for index, scenario in enumerate(cells):
        for factory in laws:
            name, result = cell_task(scenario, factory, index)
            results.setdefault(name, []).append(result)
    return SuiteResult(list(cells), results)


def cell_task(scenario: Scenario, factory: LawFactory, seed: int) -> tuple[str, CellResult]:
    """One cell under one law: a task of the suite as a campaign (its law's name too)."""
    law = factory(scenario)
    return law.name, run_cell(scenario, law, seed=seed)


def run_suite_on(
    client: Any, cells: Sequence[Scenario], laws: Sequence[LawFactory] = DEFAULT_LAWS
) -> SuiteResult:
    """:func:`run_suite` as a campaign: every (cell, law) a task on the Dask ``client``'s
    workers (retried twice if it fails), gathered in the same order: the same table."""
    futures = [
        client.submit(cell_task, scenario, factory, index, retries=2, pure=False)
        for index, scenario in enumerate(cells)
        for factory in laws
    ]
    results: dict[str, list[CellResult]] = {}
    for name, result in client.gather(futures):
        results.setdefault(name, []).append(result)
    return SuiteResult(list(cells), results)


def _fmt(result: CellResult) -> str:
    if result.diverged:
        return "diverged"
    mark = " chatter" if result.chatter else ""
    return f"{result.rms_m * 1000:.2f}{mark}"


def table(suite: SuiteResult) -> str:
    """The side-by-side table (RMS in mm for t ≥ 10 s), Markdown."""
    names = list(suite.results)
    lines = [
        "| cell | " + " | ".join(f"{n} RMS (mm)" for n in names) + " | verdict |",
        "|---|" + "---:|" * len(names) + "---|",
    ]
    verdicts = {law: suite.verdicts(law) for law in ("previous", "default") if law in names}
    lines[0] = lines[0].replace("| verdict |", "| " + " | ".join(verdicts) + " |")
    lines[1] = "|---|" + "---:|" * len(names) + "---|" * len(verdicts)
    for i, scenario in enumerate(suite.scenarios):
        cells = " | ".join(_fmt(suite.results[n][i]) for n in names)
        marks = " | ".join(v[i] for v in verdicts.values())
        lines.append(f"| {scenario.label} | {cells} | {marks} |")
    return "\n".join(lines)


def rows(suite: SuiteResult) -> list[Row]:
    out = []
    for law in ("paper", "previous", "default"):
        if law in suite.results:
            for name, outcome in suite.count(law).items():
                out.append(Row("tracking_suite", f"{law} vs kanayama: {name}", outcome, "cells"))
    if "default" in suite.results and "paper" in suite.results:
        pairs = [
            (c, p)
            for c, p in zip(suite.results["default"], suite.results["paper"], strict=True)
            if not p.diverged
        ]
        halved = sum(1 for c, p in pairs if c.rms_m <= 0.5 * p.rms_m)
        label = "default ≤ 0.5× paper RMS, of the cells paper does not diverge in"
        out.append(Row("tracking_suite", f"{label} ({len(pairs)})", halved, "cells"))
    for law, results in suite.results.items():
        noisy = [
            r.omega_jitter_radps
            for s, r in zip(suite.scenarios, results, strict=True)
            if s.noisy and not r.diverged
        ]
        if noisy:
            out.append(
                Row(
                    "tracking_suite",
                    f"{law}: ω jitter, noisy cells it does not diverge in (mean)",
                    float(np.mean(noisy)),
                    "rad/s",
                )
            )
    return out


def run() -> list[Row]:
    """The quick variant, for ``python -m benchmarks``."""
    return rows(run_suite(quick_scenarios()))


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one cell per mechanism")
    parser.add_argument(
        "--campaign", action="store_true", help="every (cell, law) a task on Dask workers"
    )
    parser.add_argument("--workers", type=int, help="--campaign: embedded workers (default cores)")
    parser.add_argument("--scheduler", help="--campaign: a running scheduler (tcp://HOST:8786)")
    args = parser.parse_args(argv)
    cells = quick_scenarios() if args.quick else scenarios()
    started = time.perf_counter()
    if args.campaign:
        from rover_driver.app.campaign import open_client  # noqa: PLC0415 - loads Dask

        # the module by its name (run as __main__, its functions would not be importable
        # by the workers)
        named = importlib.import_module("benchmarks.tracking_suite")
        with open_client(args.scheduler, args.workers) as client:
            suite = named.run_suite_on(client, cells)
    else:
        suite = run_suite(cells)
    wall_s = time.perf_counter() - started
    print(table(suite))
    print()
    how = "as a campaign on Dask" if args.campaign else "in this process"
    extra = [Row("tracking_suite", f"wall time of the table, {how}", wall_s, "s")]
    report([*rows(suite), *extra], "tracking_suite")


if __name__ == "__main__":
    main()
