"""Anti-windup of the heading disturbance observer, the divergence watch and the
mismatch monitor (issue 24): worked values, and the closed loop on rovers the config
does not describe."""

import math

import numpy as np
import pytest
from benchmarks import envelope
from benchmarks.tracking_suite import Scenario, default_law, run_cell
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.double_loop import (
    ControllerParams,
    DoubleLoopController,
    cascade_position_scale,
)
from rover_driver.control.drivetrain import Drivetrain, DrivetrainParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.observer import HeadingDisturbanceObserver
from rover_driver.control.prediction import CommandHistory
from rover_driver.control.response_monitor import (
    DivergenceWatch,
    FollowWatch,
    Response,
    ResponseMonitor,
    critical_heading_gain,
    fallback_gain_scale,
    response_turns,
)
from rover_driver.control.trajectories import Circle
from rover_driver.types import Pose2D, Reference, Twist

# one update 0.1 s after the first pose, with ω = 1 rad/s commanded and the rover not
# turning at all: predicted θ̂⁻ = 0.1, innovation e = −0.1, p = exp(−8·0.1) = 0.449329
P = math.exp(-0.8)
THETA_HAT = 0.1 + (1.0 - P**3) * -0.1  # 0.0090718
D_UNBOUNDED = 1.5 * (1.0 - P) ** 2 * (1.0 + P) / 0.1 * -0.1  # −0.659239 rad/s
RATE = 2.0 * (1.0 - P) ** 3 / 0.01 * -0.1  # −3.339694 rad/s²


def _commanded_but_not_turning(observer: HeadingDisturbanceObserver, frozen: bool) -> float:
    history = CommandHistory()
    history.append(0.0, 1.0, 1.0)
    observer.update(0.0, 0.0, history)
    return observer.update(0.0, 0.1, history, frozen=frozen)


def test_the_observer_update_has_the_worked_values_when_free() -> None:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    assert _commanded_but_not_turning(observer, frozen=False) == pytest.approx(D_UNBOUNDED)
    assert round(D_UNBOUNDED, 6) == -0.659239
    assert observer.rate_radps2 == pytest.approx(RATE)


def test_a_frozen_observer_holds_its_estimate_and_bleeds_its_rate_but_follows_the_heading() -> None:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    assert _commanded_but_not_turning(observer, frozen=True) == 0.0
    assert observer.rate_radps2 == 0.0
    # θ̂ took the correction: the next prediction starts from 0.0090718, not from 0.1
    assert observer._theta == pytest.approx(THETA_HAT)


def test_the_estimate_is_bounded_by_the_physical_disturbance_bound() -> None:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=0.5)
    assert _commanded_but_not_turning(observer, frozen=False) == -0.5


def test_a_rover_that_ignores_every_turn_command_does_not_wind_the_default_up() -> None:
    """Before: |d̂| was bounded only by max_yaw_rate_radps (unlimited here) and ω ran to
    thousands of rad/s."""
    cycle = ControlCycle(
        Circle(center_x_m=0.0, center_y_m=3.0, radius_m=3.0, speed_mps=1.0),
        ControllerParams(),
        VehicleParams.unlimited(),
        0.02,
    )
    x = 0.0
    for k in range(500):  # 10 s; the rover drives straight on, whatever it is told
        t = 0.02 * k
        row = cycle.track(t, Pose2D(t, x, 0.0, 0.0), 0.0, t, 0.02)
        x += row.v * 0.02
        assert row.omega_disturbance is not None and abs(row.omega_disturbance) <= 0.5
    assert abs(row.omega) < 20.0


def test_the_divergence_watch_needs_the_error_above_the_bound_and_growing_for_its_window() -> None:
    watch = DivergenceWatch(2.0)
    # 2.5 m growing to 3.2 m over 3 s: 3.2 > 1.25 × 2.5 = 3.125
    assert [watch.update(0.1 * k, 2.5 + 0.7 * k / 30) for k in range(31)][-1] is True
    watch.reset()
    # the same error, shrinking (a far start coming in): never
    assert not any(watch.update(0.1 * k, 3.2 - 0.7 * k / 30) for k in range(31))
    watch.reset()
    # growing only ×1.2 over 3 s: not divergence
    assert not any(watch.update(0.1 * k, 2.5 * (1 + 0.2 * k / 30)) for k in range(31))
    off = DivergenceWatch(0.0)
    assert not any(off.update(0.1 * k, 10.0 * k) for k in range(31))


def test_the_fallback_keeps_the_heading_gain_below_two_over_the_response_time() -> None:
    # the default K = k3 + η3/φ = 5 + 0.25/0.1 = 7.5 1/s; d 0.1 s, τ 0.3 s: T = 0.4 s → K ≤
    # 2/0.4 = 5 (half its critical gain, 10.5/2, is higher): × 2/3; no dead time and
    # τ 0.2 s → K ≤ 10 > 7.5: unchanged; no response time: unchanged
    assert fallback_gain_scale(7.5, 0.1, 0.3) == pytest.approx(2.0 / 3.0)
    assert fallback_gain_scale(7.5, 0.0, 0.2) == 1.0
    assert fallback_gain_scale(7.5, 0.0, 0.0) == 1.0
    scales = fallback_gain_scale(
        np.array([7.5, 7.5, 7.5]), np.array([0.1, 0.0, 0.0]), np.array([0.3, 0.2, 0.0]), np
    )
    assert list(scales) == [pytest.approx(2.0 / 3.0), 1.0, 1.0]


def test_a_pure_dead_time_oscillates_from_its_quarter_period_gain() -> None:
    # K·e^{−sd}/s turns −180° at ω = π/(2d), where its gain is K/ω: K_c = π/(2d); a lag
    # alone never reaches −180°; with both the bisection solves ω·d + atan(ω·τ) = π/2
    assert critical_heading_gain(0.04, 0.0) == pytest.approx(math.pi / 0.08)
    assert critical_heading_gain(0.0, 0.2) == math.inf
    k_c = critical_heading_gain(0.12, 0.1)
    assert k_c == pytest.approx(9.63, abs=0.01)
    omega = 7.6488  # its crossing: 7.6488·0.12 + atan(0.76488) = 0.9179 + 0.6528 = π/2
    assert k_c == pytest.approx(omega * math.sqrt(1.0 + (omega * 0.1) ** 2), abs=0.01)
    many = critical_heading_gain(np.array([0.04, 0.0, 0.12]), np.array([0.0, 0.2, 0.1]), np)
    assert list(many) == [pytest.approx(math.pi / 0.08), math.inf, pytest.approx(k_c)]


def test_the_fallback_keeps_a_dead_time_rovers_gain_at_half_its_critical_gain() -> None:
    # d 0.12 s, τ 0.1 s: 2/T = 9.1 is at the critical gain 9.63 (the slow ArduPilot turn
    # loop of tests/integration/test_lagging_rovers.py kept a limit cycle there);
    # 9.63/2 = 4.81 → × 4.81/7.5 = 0.642; a pure 0.12 s delay: 13.09/2 = 6.54 → × 0.873
    assert fallback_gain_scale(7.5, 0.12, 0.1) == pytest.approx(9.6296 / 2 / 7.5, rel=1e-3)
    assert fallback_gain_scale(7.5, 0.12, 0.0) == pytest.approx(math.pi / 0.24 / 2 / 7.5)


def test_the_fallback_keeps_the_position_gains_a_third_of_the_heading_gain() -> None:
    # k1 = k2 = 2: a heading gain of 3 allows 3/3 = 1 (× 0.5), 7.5 allows 2.5 > 2 (× 1),
    # 1.2 allows 0.4 (× 0.2)
    assert cascade_position_scale(3.0, 2.0) == pytest.approx(0.5)
    assert cascade_position_scale(7.5, 2.0) == 1.0
    scales = cascade_position_scale(np.array([3.0, 7.5, 1.2]), np.array([2.0, 2.0, 2.0]), np)
    assert list(scales) == [pytest.approx(0.5), 1.0, pytest.approx(0.2)]


def test_the_fallback_slows_the_position_loop_with_the_heading_loop() -> None:
    # pose (1, 2), reference (0.5, 1) moving at (1, 0.5): x_e = 0.5, y_e = 1. K = 7.5:
    #   no fallback:            u1 = 1 − 2·0.5 = 0,    u2 = 0.5 − 2·1 = −1.5
    #   heading gain × 0.4 → K = 3, k1 = k2 = 3/3 = 1:  u1 = 0.5, u2 = −0.5
    #   heading gain × 0.9 → K = 6.75 allows 2.25 > 2: unchanged
    pose, ref = Pose2D(0.0, 1.0, 2.0, 0.5), Reference(0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0)
    for scale, (u1, u2) in ((1.0, (0.0, -1.5)), (0.4, (0.5, -0.5)), (0.9, (0.0, -1.5))):
        out = DoubleLoopController(ControllerParams()).step(pose, ref, 0.02, 0.0, scale)
        assert (out.u1, out.u2) == pytest.approx((u1, u2)), scale


def _square_wave(
    monitor: ResponseMonitor,
    drivetrain: DrivetrainParams,
    omega_radps: float,
    half_period_s: float,
    duration_s: float,
) -> bool:
    """Drive a rover behind ``drivetrain`` open loop with a ±``omega_radps`` turn-rate
    square wave, commands and poses at 50 Hz (the plant at 200 Hz); the monitor's last
    verdict."""
    rover = Drivetrain(drivetrain)
    history = CommandHistory()
    theta, dt = 0.0, 0.005
    mismatch, held = False, Twist(0.0, 0.0)
    for k in range(round(duration_s / dt)):
        t = k * dt
        if k % 4 == 0:
            omega = omega_radps if int(t / half_period_s) % 2 == 0 else -omega_radps
            held = Twist(0.0, omega)
            history.append(t, held.v, held.omega)
            mismatch = monitor.update(theta, t, history)
        theta += rover.step(t, held.v, held.omega, dt)[1] * dt
    return mismatch


def test_the_monitor_measures_the_lag_of_a_rover_that_lags() -> None:
    """A 0.15 s first-order lag under a turn-rate square wave: the monitor finds a lag of
    0.15 s (a grid point) and no dead time, and calls it a mismatch."""
    monitor = ResponseMonitor(configured_delay_s=0.0)
    mismatch = _square_wave(monitor, DrivetrainParams(time_constant_s=0.15), 0.5, 0.76, 6.0)
    assert mismatch
    assert monitor.measured.lag_s == pytest.approx(0.15)
    assert monitor.measured.delay_s == 0.0
    assert monitor.report().startswith(
        "the rover responds slower than configured: measured delay ≈ 0.00 s, lag ≈ 0.15 s"
    )


def test_a_rover_quicker_than_configured_is_reported_as_faster() -> None:
    """Configured 0.07 s (the ArduPilot config's), a rover that turns at once: the measured
    response (no delay, no lag) is called faster, not slower (the real SITL runs' heading
    reads like that to the monitor: their turn loop's dead time is ~1 ms, see
    ``sim_bridge/ardupilot_estimate.py``)."""
    monitor = ResponseMonitor(configured_delay_s=0.07)
    history = CommandHistory()
    theta, mismatch = 0.0, False
    for k in range(300):  # 6 s at 50 Hz, the turn rate the command says at once
        t = k * 0.02
        omega = 0.5 if int(t / 0.76) % 2 == 0 else -0.5
        history.append(t, 0.0, omega)
        mismatch = monitor.update(theta, t, history)
        theta += omega * 0.02
    assert mismatch
    assert monitor.measured.delay_s == 0.0 and monitor.measured.lag_s == 0.0
    assert monitor.report().startswith(
        "the rover responds faster than configured: measured delay ≈ 0.00 s, lag ≈ 0.00 s "
        "(configured actuator_delay_s = 0.07 s, no lag)"
    )


def test_the_monitor_sees_no_mismatch_on_a_rover_that_matches_its_config() -> None:
    monitor = ResponseMonitor(configured_delay_s=0.0)
    history = CommandHistory()
    theta = 0.0
    for k in range(300):  # 6 s at 50 Hz, turning exactly as commanded
        t = 0.02 * k
        omega_sent = 0.5 if int(t / 0.75) % 2 == 0 else -0.5
        history.append(t, 0.0, omega_sent)
        assert not monitor.update(theta, t, history)
        theta += omega_sent * 0.02
    assert monitor.measured == monitor.configured


@pytest.mark.parametrize("trajectory", envelope.TRAJECTORIES)
def test_the_default_tracks_the_issues_lagging_ramping_rover(trajectory: str) -> None:
    """Wheel rims behind 0.15 s and a 1 m/s² ramp the config does not mention. Before:
    RMS 2.4–17.7 m (the observer wound up); now within 0.2 m and no failsafe."""
    scenario = Scenario(trajectory, 50.0, drivetrain=envelope.ISSUE_CASE)
    result = run_cell(scenario, default_law(scenario))
    assert not result.diverged and not result.failsafe
    assert result.rms_m < 0.2


def test_the_envelopes_quick_subset_has_no_runaway() -> None:
    """Where the reference is beyond the rover (Kanayama diverges) the default tracks,
    recovers or ends in a failsafe; nowhere does it run away. (Worked from the full
    envelope: on these 30 cells the issue's rover, the pure delay and the yaw ramp are won
    or close, the worst drivetrain ends in failsafes.)"""
    cells, results = envelope.quick_envelope()
    tally = envelope.counts(results)
    assert tally["runaway"] == 0
    assert tally["failsafe"] >= 1  # the worst drivetrain is beyond the rover
    verdicts = {
        (c.condition.name, c.label): envelope.verdict(*r)
        for c, r in zip(cells, results, strict=True)
    }
    for label in ("aperiodic", "circle", "figure_eight"):
        assert verdicts[("lag 0.15 s + accel 1", label)] in ("win", "close")
        assert verdicts[("dead 0.1 s", label)] in ("win", "close")
    # the figure-eight behind a 1 rad/s² yaw ramp: a ±3 rad/s limit cycle (0.8–1.4 m)
    # until the fallback measured the ramp and turned within it
    for label in ("figure_eight", "figure_eight, disturbed"):
        assert verdicts[("yaw accel 1 rad/s²", label)] == "win"
    # the figure-eight ran away here while the fallback slowed only the heading loop
    combined = "lag 0.1 + dead 0.05 + accel 1 + yaw 3"
    for label in ("figure_eight", "figure_eight, disturbed"):
        assert verdicts[(combined, label)] in ("win", "close")


def _rows_of_a_cell(scenario: Scenario) -> tuple[list, object]:
    """The default's control rows over one envelope cell, and its result."""
    law = default_law(scenario)
    rows: list = []
    track = law._cycle.track  # type: ignore[attr-defined]

    def recorded(*args: object, **kwargs: object) -> object:
        row = track(*args, **kwargs)
        rows.append(row)
        return row

    law._cycle.track = recorded  # type: ignore[attr-defined]
    return rows, run_cell(scenario, law)


def test_the_monitor_does_not_walk_a_lag_up_its_grid_in_closed_loop() -> None:
    """A 0.3 s lag on the disturbed aperiodic: once the fallback cuts the gain for 0.3 s, a
    0.45 s candidate fits about as well; it used to replace the measured one (RMS 76 mm,
    Kanayama 55). A slower best now needs to beat the measured one by the evidence
    threshold: measured 0.3 s from t = 10 s on, and the default beats Kanayama (44 mm)."""
    scenario = envelope.scenario_of(
        "aperiodic", True, envelope.Condition("lag", DrivetrainParams(time_constant_s=0.3))
    )
    rows, result = _rows_of_a_cell(scenario)
    measured = {(r.response_delay_s, r.response_lag_s) for r in rows if r.t > 10.0}
    assert measured == {(0.0, 0.3)}
    assert result.rms_m < run_cell(scenario, envelope.kanayama_law(scenario)).rms_m


def test_sparse_poses_under_a_disturbance_are_no_evidence_of_a_mismatch() -> None:
    """An ideal rover seen at 5 Hz under the suite's heading disturbance: each 0.2 s sample
    turns 4× a 0.05 s one's, and so does what the models leave out of the disturbance; it
    read as a 0.45 s lag at 6.2 s (RMS 8.1 mm, with the hysteresis 75 mm). The evidence
    threshold now grows with the sample length beyond 0.1 s: never a mismatch, 3.5 mm."""
    scenario = envelope.scenario_of(
        "aperiodic", True, envelope.Condition("poses 5 Hz", pose_rate_hz=5.0)
    )
    rows, result = _rows_of_a_cell(scenario)
    assert not any(r.mismatch for r in rows)
    assert result.rms_m < 0.005


def test_a_ramp_then_lag_response_has_the_worked_values() -> None:
    """From rest towards 2 rad/s held 1 s behind a 1 rad/s² ramp: the ramp reaches 1 rad/s;
    without a lag the rover turned ∫t dt = 0.5 rad; behind a 0.5 s lag it follows
    y = t − 0.5 + 0.5·e^{−2t}: y(1) = 0.5 + 0.5·e^{−2} = 0.567668 rad/s and
    ∫y = 0.25·(1 − e^{−2}) = 0.216166 rad. No ramp (a = inf), no lag: the command at once."""
    zero = np.zeros((1, 3))
    turn, slewed, rate = response_turns(
        zero,
        zero,
        np.full((1, 1), 2.0),
        1.0,
        np.array([1.0, 1.0, math.inf]),
        np.array([0.0, 0.5, 0.0]),
    )
    np.testing.assert_allclose(turn[0], [0.5, 0.25 * (1.0 - math.exp(-2.0)), 2.0])
    np.testing.assert_allclose(slewed[0], [1.0, 1.0, 2.0])
    np.testing.assert_allclose(rate[0], [1.0, 0.5 + 0.5 * math.exp(-2.0), 2.0])


def test_the_monitor_measures_the_ramp_of_a_rover_that_ramps_its_turn() -> None:
    """A 1 rad/s² turn ramp under a ±2 rad/s square wave of 3 s halves: the rover's turn
    rate ramps the whole time (each 4 rad/s step would take 4 s), which no lag explains
    (the best, 0.45 s, misses by 0.05–0.09 rad per sample); the monitor finds the 1 rad/s²
    ramp, no dead time, no lag. (A ±1 rad/s wave reaches each step in 2 s: a 0.45 s lag
    then fits within 3.6× the evidence, and the monitor keeps to the lag.)"""
    monitor = ResponseMonitor(configured_delay_s=0.0, disturbance_bound_radps=0.5)
    mismatch = _square_wave(monitor, DrivetrainParams(yaw_accel_radps2=1.0), 2.0, 3.0, 10.0)
    assert mismatch
    assert monitor.measured == Response(0.0, 0.0, 1.0)
    assert monitor.report().startswith(
        "the rover turns slower than configured: its turn rate ramps at ≈ 1.0 rad/s² after a "
        "dead time ≈ 0.00 s (configured actuator_delay_s = 0 s, no ramp)"
    )


def test_the_ramp_fallback_turns_within_the_measured_ramp() -> None:
    """The envelope's figure-eight behind an untold 1 rad/s² yaw ramp: the fallback ramps the
    limiter's and the stopping bound's turn at 1 rad/s², the heading gain within
    √(2·1/0.4) = 2.236 (7.5 × 0.29814) and the heading observer learning (the commands,
    ramped as the rover ramps, are what it does): 0.4 mm (Kanayama 0.9; before, 1.36 m)."""
    scenario = envelope.scenario_of(
        "figure_eight", False, envelope.Condition("yaw", DrivetrainParams(yaw_accel_radps2=1.0))
    )
    law = default_law(scenario)
    result = run_cell(scenario, law)
    cycle = law._cycle  # type: ignore[attr-defined]
    assert cycle._limiter.params.max_yaw_accel_radps2 == 1.0
    assert cycle._gain_scale * cycle._controller.heading_gain == pytest.approx(math.sqrt(5.0))
    assert cycle._ramped_exactly
    assert result.rms_m < 0.001 and not result.failsafe


def test_the_follow_watch_stops_a_fallback_that_does_not_follow() -> None:
    """A whole 10 s window in the fallback at a mean error above 0.2 m and not shrinking is
    a failsafe; one that shrinks (a far start coming in), or outside the fallback, is not."""
    watch = FollowWatch(0.2)
    stalled = [watch.update(0.1 * k, 0.5, True) for k in range(101)]  # 0.5 m for 10 s
    assert not any(stalled[:100]) and stalled[100] and watch.mean_m == pytest.approx(0.5)
    coming_in = FollowWatch(0.2)
    assert not any(coming_in.update(0.1 * k, 2.0 - 0.015 * k, True) for k in range(200))
    outside = FollowWatch(0.2)
    assert not any(outside.update(0.1 * k, 0.5, k % 50 != 0) for k in range(200))
    assert not FollowWatch(0.0).update(20.0, 5.0, True)  # off


def test_a_fallback_that_cannot_follow_ends_in_the_follow_failsafe() -> None:
    """The worst drivetrain of the envelope on the circle: the fallback keeps the error
    bounded (0.35 m RMS, no growth for the divergence watch); the follow watch stops it."""
    condition = envelope.Condition(
        "worst",
        DrivetrainParams(
            time_constant_s=0.3, dead_time_s=0.1, accel_mps2=0.3, yaw_accel_radps2=1.0
        ),
    )
    scenario = envelope.scenario_of("circle", False, condition)
    law = default_law(scenario)
    result = run_cell(scenario, law)
    assert result.failsafe
    reason = law._cycle.divergence_reason  # type: ignore[attr-defined]
    assert reason is not None and "in the mismatch fallback and not shrinking" in reason
