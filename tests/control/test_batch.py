"""The vectorised simulator equals the control cycle against the exact plant, step for step."""

import math
from dataclasses import replace

import numpy as np
import pytest
from rover_driver.app.simulation import SimulationSetup, simulate, simulate_rows
from rover_driver.control import unicycle
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.batch import BatchDisturbance, BatchGains, simulate_batch, wrap
from rover_driver.control.cycle import ControlCycle
from rover_driver.control.differentiator import DifferentiatorParams
from rover_driver.control.double_loop import ControllerParams
from rover_driver.control.drivetrain import DrivetrainParams
from rover_driver.control.kinematics import VehicleParams
from rover_driver.control.trajectories import (
    Circle,
    EndVelocity,
    FigureEight,
    PaperAperiodic,
    PaperPeriodic,
    WaypointPath,
)
from rover_driver.errors import ConfigError
from rover_driver.types import Pose2D

LIMITED = VehicleParams(
    max_speed_mps=1.2,
    max_yaw_rate_radps=2.0,
    max_wheel_speed_radps=14.0,
    max_accel_mps2=0.8,
    max_decel_mps2=1.5,
    max_yaw_accel_radps2=4.0,
)
ZOH = DifferentiatorParams(discretisation="zoh")
IDS = [
    "paper-aperiodic",
    "full-periodic",
    "paper-limited",
    "analytic",
    "zoh",
    "hold-at-rest",
    "extensions",
    "extensions-10-hz-bound",
]
#: the full-mode extensions the batch has (docs/controller.md, "Controller extensions")
EXTENDED = ControllerParams(
    k1=1.0,
    k2=1.0,
    k3=8.0,
    theta_d_dot_source="analytic",
    heading_gain_bound=0.5,
    stopping_bound=True,
    disturbance_observer_radps=8.0,
    pose_age_compensation=True,
    half_step_lead=True,
)
#: a path that stops at 4 s: the rest of the 8 s runs exercise full mode's heading hold
STOPS = WaypointPath((0.0, 2.0, 4.0), (0.0, 1.0, 1.2), (0.0, 0.3, 0.0), EndVelocity.ZERO)
CASES = [
    (PaperAperiodic(), ControllerParams.paper(), VehicleParams.unlimited()),
    (PaperPeriodic(), ControllerParams(mode="full"), VehicleParams.unlimited()),
    (PaperPeriodic(), ControllerParams.paper(), LIMITED),
    (FigureEight(), ControllerParams(theta_d_dot_source="analytic"), LIMITED),
    (
        Circle(),
        ControllerParams(differentiator=DifferentiatorParams(discretisation="zoh")),
        LIMITED,
    ),
    (STOPS, ControllerParams(), VehicleParams.unlimited()),
    (FigureEight(), EXTENDED, LIMITED),
    (PaperPeriodic(), replace(EXTENDED, k3=60.0), VehicleParams.unlimited()),
]


@pytest.mark.parametrize(
    ("trajectory", "params", "vehicle"),
    CASES,
    ids=IDS,
)
def test_batch_equals_the_control_cycle_step_for_step(trajectory, params, vehicle) -> None:
    rows = simulate_rows(SimulationSetup(trajectory, 8.0, 100.0, params, vehicle))
    scalar = simulate(SimulationSetup(trajectory, 8.0, 100.0, params, vehicle))
    batch = simulate_batch(
        trajectory, 8.0, 100.0, BatchGains.uniform(params, 4), vehicle, keep_errors=True
    )
    errors = np.array(batch.errors)  # (steps, rovers)
    assert errors.shape == (len(rows), 4)
    v = np.array([row.v for row in rows])
    omega = np.array([row.omega for row in rows])
    batch_v = np.array([step[0] for step in batch.commands])
    batch_omega = np.array([step[1] for step in batch.commands])
    for rover in range(4):
        np.testing.assert_allclose(errors[:, rover], scalar.position_error_m, atol=1e-9, rtol=0)
        np.testing.assert_allclose(batch_v[:, rover], v, atol=1e-9, rtol=0)
        np.testing.assert_allclose(batch_omega[:, rover], omega, atol=1e-9, rtol=0)
    assert batch.max_abs_omega_radps[0] == pytest.approx(np.max(np.abs(scalar.omega)), abs=1e-9)


def test_each_rover_runs_its_own_gains() -> None:
    ks = [1.0, 3.0, 6.0]
    base = ControllerParams()
    gains = BatchGains.uniform(base, 3)
    gains.k3 = np.array(ks)
    batch = simulate_batch(PaperAperiodic(), 5.0, 50.0, gains, LIMITED)
    for i, k3 in enumerate(ks):
        params = ControllerParams(k3=k3)
        scalar = simulate(SimulationSetup(PaperAperiodic(), 5.0, 50.0, params, LIMITED))
        rms = float(np.sqrt(np.mean(scalar.position_error_m**2)))
        assert batch.rms_error_m[i] == pytest.approx(rms, abs=1e-9)


def test_disturbances_are_seeded_and_change_the_outcome() -> None:
    gains = BatchGains.uniform(ControllerParams(), 3)
    noise = BatchDisturbance(
        np.zeros(3), np.zeros(3), np.full(3, 0.2), np.full(3, 0.2), np.array([1, 1, 2])
    )
    batch = simulate_batch(FigureEight(), 10.0, 50.0, gains, LIMITED, disturbance=noise)
    assert batch.rms_error_m[0] == batch.rms_error_m[1] != batch.rms_error_m[2]
    calm = simulate_batch(FigureEight(), 10.0, 50.0, gains, LIMITED)
    assert calm.rms_error_m[0] != batch.rms_error_m[0]


def test_vector_wrap_equals_the_scalar_one() -> None:
    angles = np.array([0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi, -7.0, 1e-17, 12.5, -3.2, 1e300])
    assert list(wrap(angles)) == [wrap_to_pi(float(a)) for a in angles]


def test_the_batch_refuses_the_extension_it_does_not_have() -> None:
    gains = BatchGains.uniform(ControllerParams(actuator_delay_s=0.07), 3)
    with pytest.raises(ConfigError, match="actuator_delay_s"):
        simulate_batch(Circle(), 1.0, 50.0, gains, LIMITED)


def _late_pose_cycle(trajectory, params, vehicle, rate_hz, duration_s, latency_s):
    """One rover through the control cycle with every pose ``latency_s`` old on arrival, as
    the service feeds it with ``[service] pose_latency_s`` = the latency: (errors, ω)."""
    dt = 1.0 / rate_hz
    late = round(latency_s * rate_hz)
    cycle = ControlCycle(trajectory, params, vehicle, dt)
    x = y = theta = 0.0
    measured: list[Pose2D] = []
    errors, omegas = [], []
    for k in range(round(duration_s * rate_hz) + 1):
        t = k * dt
        ref = trajectory.sample(t)
        errors.append(math.hypot(x - ref.x, y - ref.y))
        measured.append(Pose2D(t, x, y, wrap_to_pi(theta)))
        v = omega = 0.0
        if k >= late:
            row = cycle.track(t, measured[k - late], latency_s, t - latency_s, dt)
            v, omega = row.v, row.omega
        omegas.append(omega)
        x, y, theta = unicycle.advance(x, y, theta, v, omega, dt)
    return np.array(errors), np.array(omegas)


@pytest.mark.parametrize(
    "params", [ControllerParams(), ControllerParams.paper()], ids=["default", "paper"]
)
def test_the_batch_with_pose_latency_equals_the_cycle_fed_late_poses(params) -> None:
    errors, omegas = _late_pose_cycle(FigureEight(), params, LIMITED, 50.0, 6.0, 0.06)
    batch = simulate_batch(
        FigureEight(),
        6.0,
        50.0,
        BatchGains.uniform(params, 2),
        LIMITED,
        keep_errors=True,
        pose_latency_s=0.06,
    )
    np.testing.assert_allclose(np.array(batch.errors)[:, 1], errors, atol=1e-9, rtol=0)
    np.testing.assert_allclose([c[1][1] for c in batch.commands], omegas, atol=1e-9, rtol=0)
    assert omegas[:3].tolist() == [0.0, 0.0, 0.0]  # nothing arrived for three periods


def test_a_pose_latency_that_is_not_whole_periods_is_refused() -> None:
    with pytest.raises(ConfigError, match="whole number of control periods"):
        simulate_batch(
            Circle(),
            1.0,
            50.0,
            BatchGains.uniform(ControllerParams(), 1),
            LIMITED,
            pose_latency_s=0.05,
        )


def test_scoring_after_a_time_leaves_the_start_out() -> None:
    gains = BatchGains.uniform(ControllerParams(), 1)
    whole = simulate_batch(PaperAperiodic(), 10.0, 50.0, gains, VehicleParams.unlimited())
    late = simulate_batch(
        PaperAperiodic(), 10.0, 50.0, gains, VehicleParams.unlimited(), score_after_s=5.0
    )
    assert whole.max_error_m[0] > 1.0  # the start, 1 m off the path
    assert late.max_error_m[0] < 0.01 and late.rms_error_m[0] < whole.rms_error_m[0] / 10


def test_pose_noise_is_the_same_for_the_same_seed_and_costs_accuracy() -> None:
    gains = BatchGains.uniform(ControllerParams(), 3)
    noise = BatchDisturbance.none(3)
    noise.seeds = np.array([7, 7, 8])
    noise.pose_noise_xy_m, noise.pose_noise_theta_rad = 0.01, math.radians(0.5)
    clean = simulate_batch(Circle(), 20.0, 50.0, gains, LIMITED, score_after_s=10.0)
    noisy = simulate_batch(
        Circle(), 20.0, 50.0, gains, LIMITED, disturbance=noise, score_after_s=10.0
    )
    assert noisy.rms_error_m[0] == noisy.rms_error_m[1] != noisy.rms_error_m[2]
    assert clean.rms_error_m[0] < 1e-4 < noisy.rms_error_m[0] < 0.01


def test_a_sinusoidal_heading_disturbance_is_added_to_the_plant() -> None:
    gains = BatchGains.uniform(ControllerParams.paper(mode="full"), 1)
    sine = BatchDisturbance.none(1)
    sine.omega_sine_amplitude_radps = 0.4
    pushed = simulate_batch(
        Circle(), 20.0, 50.0, gains, LIMITED, disturbance=sine, score_after_s=10.0
    )
    clean = simulate_batch(Circle(), 20.0, 50.0, gains, LIMITED, score_after_s=10.0)
    # with the paper's gains and no observer the boundary layer leaves θ_e ≈ d/K behind
    assert pushed.rms_error_m[0] > max(4 * clean.rms_error_m[0], 0.01)


#: rovers the controller is not told about: the monitor's fallback, the observers' freezes
LAGGING = [
    DrivetrainParams(time_constant_s=0.15, accel_mps2=1.0),
    DrivetrainParams(dead_time_s=0.1, yaw_accel_radps2=2.0),
    DrivetrainParams(time_constant_s=0.3, speed_gain=0.8, turn_gain=1.2),
    DrivetrainParams(yaw_accel_radps2=1.0),  # the ramp fallback: limiter, bound, observer
]


@pytest.mark.parametrize(
    "drivetrain", LAGGING, ids=["lag-ramp", "dead-yaw-limit", "lag-gains", "yaw-ramp"]
)
def test_batch_equals_the_control_cycle_behind_a_drivetrain_it_is_not_told_about(
    drivetrain,
) -> None:
    setup = SimulationSetup(
        FigureEight(), 12.0, 50.0, ControllerParams(), LIMITED, drivetrain=drivetrain
    )
    rows = simulate_rows(setup)
    scalar = simulate(setup)
    batch = simulate_batch(
        FigureEight(),
        12.0,
        50.0,
        BatchGains.uniform(ControllerParams(), 2),
        LIMITED,
        keep_errors=True,
        drivetrain=drivetrain,
    )
    for k, row in enumerate(rows):
        v, omega = batch.commands[k]
        assert v[0] == pytest.approx(row.v, abs=1e-9) and omega[1] == pytest.approx(
            row.omega, abs=1e-9
        ), k
    np.testing.assert_allclose(np.array(batch.errors)[:, 0], scalar.position_error_m, atol=1e-9)
    assert any(row.mismatch for row in rows)  # the fallback ran
    if drivetrain.yaw_accel_radps2 == 1.0:  # ... behind the ramp it measured
        assert 1.0 in {row.response_ramp_radps2 for row in rows if row.mismatch}
