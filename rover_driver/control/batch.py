"""A vectorised twin of the controller, limiter and plant: N rovers at once in numpy.

Same equations, modes, differentiator and limits as one :class:`~rover_driver.control.cycle.
ControlCycle` against the exact plant, written on float64 arrays of shape (N,) so that
thousands of gain sets (and disturbance seeds) run in one pass: the engine of
``rover-driver sweep``. Each rover has its own gains; all follow one trajectory. The angle
wrap, the differentiator's transition matrix, the wheel formula and the plant are the scalar
code's own functions evaluated with ``xp=numpy`` (:mod:`rover_driver.control.xp`); the
controller and limiter branches are vectorised here. The results equal the cycle's to
rounding (tests check 1e-9 step for step).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rover_driver.control import unicycle
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.differentiator import (
    Discretisation,
    InitialState,
    Transition,
    transition,
)
from rover_driver.control.double_loop import (
    REST_SPEED_MPS,
    ControllerParams,
    HeadingMode,
    ThetaDDotSource,
    bounded_heading_gains,
    cascade_position_scale,
    turn_accel_gain_scale,
)
from rover_driver.control.drivetrain import Drivetrain, DrivetrainParams
from rover_driver.control.kinematics import VehicleParams, wheel_speeds
from rover_driver.control.limiter import WHEEL_LIMIT_ROUNDING
from rover_driver.control.observer import (
    SPEED_BASELINE_S,
    STEADY_MPS,
    STEADY_RADPS,
    heading_observer_step,
    speed_change,
    speed_scale_step,
    turn_change,
)
from rover_driver.control.prediction import HISTORY_S, CommandHistory
from rover_driver.control.response_monitor import ResponseMonitor, fallback_gain_scale
from rover_driver.control.trajectories import Trajectory
from rover_driver.errors import ConfigError

Array = npt.NDArray[np.float64]
_PI = math.pi


def wrap(a: Array) -> Array:
    """:func:`~rover_driver.control.angles.wrap_to_pi` on arrays."""
    wrapped: Array = wrap_to_pi(a, np)
    return wrapped


@dataclass
class BatchGains:
    """Per-rover controller parameters (arrays of length N); the rest as ``base``."""

    base: ControllerParams
    k1: Array
    k2: Array
    k3: Array
    eta3: Array
    boundary_layer_rad: Array
    bandwidth_R: Array  # noqa: N815 - R is the paper's name

    @classmethod
    def uniform(cls, base: ControllerParams, n: int) -> BatchGains:
        def full(value: float) -> Array:
            return np.full(n, float(value))

        return cls(
            base,
            full(base.k1),
            full(base.k2),
            full(base.k3),
            full(base.eta3),
            full(base.boundary_layer_rad),
            full(base.differentiator.bandwidth_R),
        )

    def __len__(self) -> int:
        return len(self.k1)


@dataclass
class BatchDisturbance:
    """Per-rover additive disturbances on v and ω (constant bias, white noise), a heading
    disturbance and pose noise; rovers with the same seed draw the same pose noise."""

    v_bias_mps: Array
    omega_bias_radps: Array
    v_noise_std_mps: Array
    omega_noise_std_radps: Array
    seeds: npt.NDArray[np.int64]
    #: a matched heading disturbance A·sin(f·t) on ω (the plant's, at each step's middle)
    omega_sine_amplitude_radps: float = 0.0
    omega_sine_frequency_radps: float = 1.0
    #: white noise on the measured pose (what the controller sees; the errors are the truth)
    pose_noise_xy_m: float = 0.0
    pose_noise_theta_rad: float = 0.0

    @classmethod
    def none(cls, n: int) -> BatchDisturbance:
        zeros = np.zeros(n)
        return cls(zeros, zeros.copy(), zeros.copy(), zeros.copy(), np.arange(n, dtype=np.int64))


@dataclass
class BatchResult:
    rms_error_m: Array
    max_error_m: Array
    final_error_m: Array
    max_abs_omega_radps: Array
    saturated_s: Array  # time a speed, wheel or acceleration limit was holding the command
    steps: int = 0
    errors: list[Array] = field(default_factory=list)  # per step, when kept
    commands: list[tuple[Array, Array]] = field(default_factory=list)  # (v, ω) per step, kept


def _within_speed_and_wheels(v: Array, omega: Array, vehicle: VehicleParams) -> tuple[Array, Array]:
    """(v, ω) clamped to the speed and yaw-rate limits, then both scaled so the faster wheel
    keeps its limit: the limiter's first stages (``limit_speed``, ``limit_wheels``)."""
    tv = np.clip(v, -vehicle.max_speed_mps, vehicle.max_speed_mps)
    tw = np.clip(omega, -vehicle.max_yaw_rate_radps, vehicle.max_yaw_rate_radps)
    w_max = vehicle.max_wheel_speed_radps
    half_track = 0.5 * vehicle.track_width_m
    fastest = (np.abs(tv) + np.abs(tw * half_track)) / vehicle.wheel_radius_m
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(fastest > w_max, w_max / fastest, 1.0)
    return tv * scale, tw * scale


def _step_towards(current: Array, target: Array, max_step: Array) -> Array:
    up = target > current + max_step
    down = target < current - max_step
    result: Array = np.where(up, current + max_step, np.where(down, current - max_step, target))
    return result


#: ``full``-mode extensions the batch simulator does not have yet (docs/controller.md, "Controller
#: extensions"): a sweep with one of them on would not be the controller the service runs
UNBATCHED_EXTENSIONS = ("actuator_delay_s",)


def unbatched_extensions(params: ControllerParams) -> list[str]:
    """The extensions switched on in ``params`` that :func:`simulate_batch` cannot run."""
    if params.mode != HeadingMode.FULL.value:
        return []
    return [name for name in UNBATCHED_EXTENSIONS if getattr(params, name)]


def simulate_batch(  # noqa: PLR0912, PLR0915 - one pass mirrors the cycle line by line
    trajectory: Trajectory,
    duration_s: float,
    rate_hz: float,
    gains: BatchGains,
    vehicle: VehicleParams,
    *,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    disturbance: BatchDisturbance | None = None,
    keep_errors: bool = False,
    score_after_s: float = 0.0,
    pose_latency_s: float = 0.0,
    drivetrain: DrivetrainParams | None = None,
) -> BatchResult:
    """Run N rovers in lock-step as :func:`rover_driver.app.simulation.simulate` runs one.

    ``pose_latency_s`` (a whole number of periods, ≤ 1 s): each pose reaches the controller
    that much after it was measured, as the service sees it with ``[service]
    pose_latency_s`` configured to it (no command until the first one arrives).
    ``score_after_s``: the RMS and max errors count from then on. ``drivetrain``: every
    rover's commands reach its wheels through it (:mod:`rover_driver.control.drivetrain`,
    what the controller is not told); None: at once."""
    missing = unbatched_extensions(gains.base)
    if missing:
        raise ConfigError(
            "the batch simulator does not have these [controller] extensions yet: "
            + ", ".join(missing)
            + " (switch them off to sweep, or simulate one rover with rover-driver simulate)"
        )
    n = len(gains)
    dt = 1.0 / rate_hz
    steps = round(duration_s * rate_hz)
    m = round(pose_latency_s / dt)
    if not (0.0 <= pose_latency_s <= 1.0 and abs(m * dt - pose_latency_s) < 1e-9):
        raise ConfigError(
            f"pose latency {pose_latency_s!r} s: a whole number of control periods "
            f"({dt:g} s) from 0 to 1 s"
        )
    base = gains.base
    mode = HeadingMode(base.mode)
    analytic = ThetaDDotSource(base.theta_d_dot_source) is ThetaDDotSource.ANALYTIC
    discretisation = Discretisation(base.differentiator.discretisation)
    initial = InitialState(base.differentiator.initial_state)
    if initial is InitialState.AUTO:
        initial = InitialState.ZERO if mode is HeadingMode.PAPER else InitialState.FIRST_INPUT
    # the controller steps with the elapsed pose time, k·dt − (k−1)·dt, as the cycle does
    phis: dict[float, Transition] = {}
    dist = disturbance or BatchDisturbance.none(n)
    rngs = [np.random.default_rng(int(seed)) for seed in dist.seeds]
    noisy = bool(np.any(dist.v_noise_std_mps > 0) or np.any(dist.omega_noise_std_radps > 0))

    full = mode is HeadingMode.FULL
    k3, eta3 = gains.k3, gains.eta3
    if full and base.heading_gain_bound > 0.0:
        k3, eta3 = bounded_heading_gains(
            k3, eta3, gains.boundary_layer_rad, base.heading_gain_bound, dt, np
        )
    compensate = full and base.pose_age_compensation
    half = 0.5 * dt if compensate and base.half_step_lead else 0.0
    observe = full and base.disturbance_observer_radps > 0.0
    d_bound = min(vehicle.max_yaw_rate_radps, base.disturbance_bound_radps)
    limited_before = np.zeros(n, dtype=bool)  # the last command was cut by a limit
    # the mismatch monitor and its fallback (the cycle's)
    monitor = (
        ResponseMonitor(0.0, n, disturbance_bound_radps=d_bound)
        if full and base.response_monitor
        else None
    )
    stopping = full and base.stopping_bound
    yaw_accel = np.full(n, vehicle.max_yaw_accel_radps2)  # the limiter's: a measured ramp's
    ramped_exactly = np.zeros(n, dtype=bool)  # ... at the configured delay: d̂ learns
    gain_scale = np.ones(n)
    heading_gain = k3 + eta3 / gains.boundary_layer_rad
    # the pose filter: the estimate (x̂, ŷ, θ̂) and its time
    pose_filter = full and base.pose_filter_s > 0.0
    filtered: tuple[Array, Array, Array] | None = None
    filtered_s = 0.0
    speed_observer = _BatchSpeedObserver(base, n) if full and base.speed_observer_s > 0.0 else None
    d_hat = np.zeros(n)  # the heading observer's d̂, ḋ̂ and θ̂ (HeadingDisturbanceObserver)
    d_rate = np.zeros(n)
    theta_hat = np.zeros(n)
    x = np.full(n, start[0])
    y = np.full(n, start[1])
    theta_plant = np.full(n, start[2])
    theta_prev = np.zeros(n)
    theta_d_prev = np.zeros(n)
    x1 = np.zeros(n)
    x2 = np.zeros(n)
    last_v = np.zeros(n)
    last_omega = np.zeros(n)
    sum_sq = np.zeros(n)
    max_err = np.zeros(n)
    max_omega = np.zeros(n)
    saturated = np.zeros(n)
    errors: list[Array] = []
    commands: list[tuple[Array, Array]] = []
    r, track, w_max = vehicle.wheel_radius_m, vehicle.track_width_m, vehicle.max_wheel_speed_radps
    err = np.zeros(n)
    scored = 0
    # the commands sent, as the cycle keeps them (as far back as the oldest pose needs)
    history = CommandHistory(history_s=max(HISTORY_S, (m + 1.5) * dt), xp=np)
    poses: deque[tuple[Array, Array, Array]] = deque(maxlen=m + 1)  # measured, in flight
    # one pose-noise stream per distinct seed: rovers with the same seed draw the same noise
    noise_seeds, noise_stream = np.unique(dist.seeds, return_inverse=True)
    pose_rngs = [np.random.default_rng([int(seed), 1]) for seed in noise_seeds]
    pose_noisy = dist.pose_noise_xy_m > 0.0 or dist.pose_noise_theta_rad > 0.0
    measured_prev_s = 0.0
    zeros = np.zeros(n)
    motor = None if drivetrain is None or drivetrain.ideal else Drivetrain(drivetrain, np)
    for k in range(steps + 1):
        t = k * dt
        ref = trajectory.sample(t)
        err = np.hypot(x - ref.x, y - ref.y)
        if t >= score_after_s:
            sum_sq += err * err
            np.maximum(max_err, err, out=max_err)
            scored += 1
        if keep_errors:
            errors.append(err.copy())
        # --- the pose measured now, and the one that reaches the controller now -------
        if pose_noisy:
            noise = np.array([g.normal(size=3) for g in pose_rngs])[noise_stream]
            poses.append(
                (
                    x + dist.pose_noise_xy_m * noise[:, 0],
                    y + dist.pose_noise_xy_m * noise[:, 1],
                    wrap(theta_plant + dist.pose_noise_theta_rad * noise[:, 2]),
                )
            )
        else:
            poses.append((x, y, wrap(theta_plant)))
        j = k - m  # the step the arriving pose was measured at
        if j < 0:  # nothing has arrived: the rover is sent nothing (at rest)
            if keep_errors:
                commands.append((zeros, zeros))
            if k == steps:
                break
            rest_v, rest_w = (zeros, zeros) if motor is None else motor.step(t, zeros, zeros, dt)
            x, y, theta_plant = _plant_step(
                x, y, theta_plant, rest_v, rest_w, t, dt, dist, rngs, noisy
            )
            continue
        mx, my, meas = poses[0]
        measured_s = t - pose_latency_s  # the pose's time on the local clock (age L)
        first = j == 0
        # --- the monitor and its fallback, the pose filter, the observers (the cycle's) --
        if monitor is not None:
            was = monitor.mismatches
            monitor.update(meas, measured_s, history)
            mismatch = monitor.mismatches
            if observe:  # entering the fallback: the wound-up estimate dropped
                entering = mismatch & (gain_scale == 1.0)
                d_hat = np.where(entering, 0.0, d_hat)
                d_rate = np.where(entering, 0.0, d_rate)
            # a measured ramp: the limiter's and the stopping bound's turn acceleration
            configured = vehicle.max_yaw_accel_radps2
            accel = np.where(
                mismatch, np.minimum(configured, monitor.measured_ramps_radps2()), configured
            )
            ramped = accel < configured
            measured_delay_s, measured_lag_s = monitor.measured_response_s()
            ramped_exactly = ramped & (measured_delay_s == 0.0) & (measured_lag_s == 0.0)
            reset = (accel != yaw_accel) & ramped  # from the turn rate the rover has
            if np.any(reset):
                rv, rw = _within_speed_and_wheels(last_v, monitor.measured_rates_radps(), vehicle)
                last_v = np.where(reset, rv, last_v)
                last_omega = np.where(reset, rw, last_omega)
            yaw_accel = accel
            fallback = np.minimum(
                np.minimum(
                    fallback_gain_scale(heading_gain, measured_delay_s, measured_lag_s, np),
                    turn_accel_gain_scale(heading_gain, accel, np),
                ),
                1.0 - 1e-12,
            )
            gain_scale = np.where(mismatch, fallback, np.where(was, 1.0, gain_scale))
        ux, uy, utheta = mx, my, meas  # the pose the controller uses
        if pose_filter:
            if filtered is None:
                filtered = (mx.copy(), my.copy(), meas.copy())
            else:
                fx, fy, ftheta = history.propagate(
                    *filtered,
                    filtered_s,
                    measured_s,
                    d_hat if observe else 0.0,
                    speed_observer.scale if speed_observer is not None else 1.0,
                )
                gap_s = measured_s - filtered_s
                a = 1.0 - math.exp(-gap_s / base.pose_filter_s)
                b = 1.0 - math.exp(-gap_s / base.heading_filter_s)
                filtered = (
                    fx + a * (mx - fx),
                    fy + a * (my - fy),
                    wrap(ftheta + b * wrap(meas - ftheta)),
                )
            filtered_s = measured_s
            ux, uy, utheta = filtered
        bias: Array | float = 0.0
        if observe:
            if first:
                theta_hat = utheta.copy()
            else:
                frozen = limited_before | (np.abs(turn_change(history, measured_s)) > STEADY_RADPS)
                if monitor is not None:
                    frozen = frozen | (monitor.mismatches & ~ramped_exactly)
                theta_hat, d_new, rate_new = heading_observer_step(
                    theta_hat,
                    d_hat,
                    d_rate,
                    history.heading_change(measured_prev_s, measured_s),
                    utheta,
                    measured_s - measured_prev_s,
                    base.disturbance_observer_radps,
                    np,
                )
                d_hat = np.where(frozen, d_hat, np.clip(d_new, -d_bound, d_bound))
                d_rate = np.where(frozen, 0.0, rate_new)
            bias = d_hat
        scale: Array | float = 1.0
        if speed_observer is not None:
            frozen_v = limited_before | (np.abs(speed_change(history, measured_s)) > STEADY_MPS)
            scale = speed_observer.update(ux, uy, utheta, measured_s, history, bias, frozen_v)
        measured_prev_s = measured_s
        px, py, ptheta = ux, uy, utheta
        trajectory_t = t - pose_latency_s
        cref = ref if m == 0 else trajectory.sample(trajectory_t)
        if compensate:
            lead = pose_latency_s + 0.0 + half
            if observe:
                bias = np.clip(
                    d_hat + d_rate * ((measured_s - 0.0 + lead) - (measured_s - 0.0)),
                    -d_bound,
                    d_bound,
                )
            px, py, ptheta = history.propagate(
                ux, uy, utheta, measured_s - 0.0, t + half, bias, scale
            )
            cref = trajectory.sample(trajectory_t + lead)
        # --- controller --------------------------------------------------------------
        x_e = px - cref.x
        y_e = py - cref.y
        k1, k2 = gains.k1, gains.k2
        if monitor is not None:  # the fallback slows both loops of the cascade
            fallen = gain_scale != 1.0
            cascade = cascade_position_scale(gain_scale * heading_gain, np.maximum(k1, k2), np)
            k1, k2 = np.where(fallen, k1 * cascade, k1), np.where(fallen, k2 * cascade, k2)
        u1 = cref.vx - k1 * x_e
        u2 = cref.vy - k2 * y_e
        theta = ptheta if first else theta_prev + wrap(ptheta - theta_prev)
        hold = np.zeros(n, dtype=bool)
        if mode is HeadingMode.PAPER:
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio_theta = np.arctan(u2 / u1)
            theta_d = np.where(
                u1 != 0.0, ratio_theta, np.where(u2 != 0.0, np.copysign(0.5 * _PI, u2), 0.0)
            )
            speed = np.hypot(u1, u2)
            v = np.where(u1 != 0.0, np.copysign(speed, u1), np.abs(u2))
            theta_e = theta - theta_d
        else:
            speed = np.hypot(u1, u2)
            previous = theta if first else theta_d_prev
            at_rest = cref.vx * cref.vx + cref.vy * cref.vy < REST_SPEED_MPS * REST_SPEED_MPS
            hold = at_rest & (x_e * x_e + y_e * y_e < base.hold_radius_m * base.hold_radius_m)
            turn = (speed > 1e-9) & ~hold
            theta_d = np.where(turn, previous + wrap(np.arctan2(u2, u1) - previous), previous)
            theta_e = wrap(theta - theta_d)
            v = speed * np.maximum(np.cos(theta_e), 0.0) if base.project_speed_on_heading else speed
            v = np.where(hold, u1 * np.cos(theta) + u2 * np.sin(theta), v)
        if analytic:
            norm_sq = u1 * u1 + u2 * u2
            u1_dot = cref.ax - k1 * (v * np.cos(theta) - cref.vx)
            u2_dot = cref.ay - k2 * (v * np.sin(theta) - cref.vy)
            with np.errstate(divide="ignore", invalid="ignore"):
                theta_d_dot = np.where(
                    (norm_sq <= 1e-18) | hold, 0.0, (u1 * u2_dot - u2 * u1_dot) / norm_sq
                )
        else:
            if first and initial is InitialState.FIRST_INPUT:
                x1 = theta_d.copy()
            pose_dt = dt if first else j * dt - (j - 1) * dt
            phi = phis.get(pose_dt)
            if phi is None:
                phi = phis[pose_dt] = transition(gains.bandwidth_R, pose_dt, np)
            x1_new, x2 = phi.step(x1, x2, theta_d)
            zoh = discretisation is Discretisation.ZOH
            theta_d_dot = x2 if zoh else (x1_new - x1) / pose_dt
            x1 = x1_new
        s3 = theta_e
        sat = np.clip(s3 / gains.boundary_layer_rad, -1.0, 1.0)
        k3_now = np.where(gain_scale != 1.0, k3 * gain_scale, k3)  # the fallback's gain
        eta3_now = np.where(gain_scale != 1.0, eta3 * gain_scale, eta3)
        omega = theta_d_dot - k3_now * s3 - eta3_now * sat
        if stopping:  # the stopping bound, with the turn acceleration the limiter has
            two_accel = 2.0 * yaw_accel
            feedback = k3_now * s3 + eta3_now * sat
            with np.errstate(invalid="ignore"):  # inf·0: no bound (the comparison is False)
                reach = two_accel * np.abs(s3)
                bound = np.sqrt(reach)
                omega = np.where(
                    np.isfinite(two_accel) & (feedback * feedback > reach),
                    theta_d_dot - np.copysign(bound, s3),
                    omega,
                )
        omega = omega - bias
        theta_prev, theta_d_prev = theta, theta_d
        if speed_observer is not None:  # v/ĝ is sent (the cycle's)
            v = np.where(scale == 1.0, v, v / scale)
        # --- limiter -----------------------------------------------------------------
        tv, tw = _within_speed_and_wheels(v, omega, vehicle)
        v_step = (
            np.where(np.abs(tv) < np.abs(last_v), vehicle.max_decel_mps2, vehicle.max_accel_mps2)
            * dt
        )
        new_v = _step_towards(last_v, tv, v_step)
        new_w = _step_towards(last_omega, tw, yaw_accel * dt)
        left, right = wheel_speeds(new_v, new_w, r, track)
        within = w_max * (1.0 + WHEEL_LIMIT_ROUNDING)
        broken = (np.abs(left) > within) | (np.abs(right) > within)
        if np.any(broken):
            last_left, last_right = wheel_speeds(last_v, last_omega, r, track)
            fraction = np.minimum(
                _fraction_within(last_left, left, w_max), _fraction_within(last_right, right, w_max)
            )
            new_v = np.where(broken, last_v + fraction * (new_v - last_v), new_v)
            new_w = np.where(broken, last_omega + fraction * (new_w - last_omega), new_w)
        limited = (tv != v) | (tw != omega) | (new_v != tv) | (new_w != tw)
        limited_before = limited
        saturated += np.where(limited, dt, 0.0)
        last_v, last_omega = new_v, new_w
        history.append(t, new_v, new_w)
        if keep_errors:
            commands.append((new_v, new_w))
        np.maximum(max_omega, np.abs(new_w), out=max_omega)
        if k == steps:
            break
        move_v, move_w = new_v, new_w
        if motor is not None:
            move_v, move_w = motor.step(t, new_v, new_w, dt)
        x, y, theta_plant = _plant_step(x, y, theta_plant, move_v, move_w, t, dt, dist, rngs, noisy)
    samples = steps + 1
    scored = max(scored, 1)
    return BatchResult(
        rms_error_m=np.sqrt(sum_sq / scored),
        max_error_m=max_err,
        final_error_m=err,
        max_abs_omega_radps=max_omega,
        saturated_s=saturated,
        steps=samples,
        errors=errors,
        commands=commands,
    )


class _BatchSpeedObserver:
    """:class:`~rover_driver.control.observer.SpeedScaleObserver` for N rovers measured at
    the same times: the poses of the window in a shared ring, each rover's window starting
    at its own index (a frozen rover starts again at the current pose, as the scalar
    observer clears its deque); a window that is a baseline long starts, for every rover
    ready, at the same pose: the newest a baseline old."""

    def __init__(self, base: ControllerParams, n: int) -> None:
        self.time_constant_s = base.speed_observer_s
        self.bounds = (0.5, 2.0)  # SpeedScaleObserver's min_scale, max_scale
        self._ring: deque[tuple[float, Array, Array, Array]] = deque()  # (t, x, y, θ)
        self._offset = 0  # the index of the ring's first pose
        self._start = np.zeros(n, dtype=np.intp)  # each rover's window: its first pose
        self._s_mp = np.zeros(n)
        self._s_pp = np.zeros(n)
        self.scale = np.ones(n)

    def update(
        self,
        x: Array,
        y: Array,
        theta: Array,
        t_s: float,
        history: CommandHistory,
        bias: Array | float,
        frozen: npt.NDArray[np.bool_],
    ) -> Array:
        ring = self._ring
        ring.append((t_s, x, y, theta))
        current = self._offset + len(ring) - 1
        start = np.where(frozen, current, self._start)
        times = [pose[0] for pose in ring]
        first_t = np.asarray(times)[start - self._offset]
        ready = ~frozen & (t_s - first_t >= SPEED_BASELINE_S)
        # the scalar pops while two poses are left and the next is a baseline old
        latest = len(ring) - 1  # the newest ring index a baseline before now
        while latest > 0 and t_s - times[latest] < SPEED_BASELINE_S:
            latest -= 1
        # the window of every ready rover starts there (it was at or before it already)
        index = min(latest + self._offset, current - 1)
        if ready.any():
            t0, x0, y0, theta0 = ring[index - self._offset]
            zeros = np.zeros_like(x)
            px, py, _ = history.propagate(zeros, zeros, theta0, t0, t_s, bias)
            forget = math.exp(-(t_s - t0) / self.time_constant_s)
            s_mp, s_pp, scale = speed_scale_step(
                self._s_mp,
                self._s_pp,
                self.scale,
                (x - x0, y - y0),
                (px, py),
                forget,
                self.bounds,
                np,
            )
            self._s_mp = np.where(ready, s_mp, self._s_mp)
            self._s_pp = np.where(ready, s_pp, self._s_pp)
            self.scale = np.where(ready, scale, self.scale)
            start = np.where(ready, index + 1, start)
        self._start = start
        while self._offset < int(start.min()):  # poses no window needs any more
            ring.popleft()
            self._offset += 1
        return self.scale


def _plant_step(
    x: Array,
    y: Array,
    theta: Array,
    v: Array,
    omega: Array,
    t: float,
    dt: float,
    dist: BatchDisturbance,
    rngs: list[np.random.Generator],
    noisy: bool,
) -> tuple[Array, Array, Array]:
    """The exact plant over one step with (v, ω) held and the disturbances added."""
    dv, dw = dist.v_bias_mps, dist.omega_bias_radps
    if noisy:
        dv = dv + np.array(
            [
                g.normal(0.0, s) if s > 0 else 0.0
                for g, s in zip(rngs, dist.v_noise_std_mps, strict=True)
            ]
        )
        dw = dw + np.array(
            [
                g.normal(0.0, s) if s > 0 else 0.0
                for g, s in zip(rngs, dist.omega_noise_std_radps, strict=True)
            ]
        )
    if dist.omega_sine_amplitude_radps != 0.0:
        mid_s = t + 0.5 * dt
        dw = dw + dist.omega_sine_amplitude_radps * math.sin(
            dist.omega_sine_frequency_radps * mid_s
        )
    new: tuple[Array, Array, Array] = unicycle.advance(x, y, theta, v + dv, omega + dw, dt, np)
    return new


def _fraction_within(start: Array, end: Array, limit: float) -> Array:
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.copysign(limit, end)
        fraction = np.maximum(0.0, (bound - start) / (end - start))
    within = np.abs(end) <= limit * (1.0 + WHEEL_LIMIT_ROUNDING)
    result: Array = np.where(within | (end == start), 1.0, fraction)
    return result
