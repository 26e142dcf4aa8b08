"""The vectorised simulator equals the control cycle against the exact plant, step for step."""

from dataclasses import replace

import numpy as np
import pytest
from rover_driver.app.simulation import SimulationSetup, simulate, simulate_rows
from rover_driver.control.angles import wrap_to_pi
from rover_driver.control.batch import BatchDisturbance, BatchGains, simulate_batch, wrap
from rover_driver.control.differentiator import DifferentiatorParams
from rover_driver.control.double_loop import ControllerParams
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
#: the full-mode extensions the batch has (README, "Controller extensions")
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


@pytest.mark.parametrize(
    "extension",
    [
        {"speed_observer_s": 10.0},
        {"actuator_delay_s": 0.07, "pose_age_compensation": True},
    ],
    ids=lambda e: next(iter(e)),
)
def test_the_batch_refuses_an_extension_it_does_not_have(extension) -> None:
    gains = BatchGains.uniform(ControllerParams(**extension), 3)
    with pytest.raises(ConfigError, match=next(iter(extension))):
        simulate_batch(Circle(), 1.0, 50.0, gains, LIMITED)
