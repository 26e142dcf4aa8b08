"""The simulated rover: motor limits and lag, disturbances, pose noise, command delay."""

import math

import numpy as np
import pytest
from rover_driver.control.drivetrain import lag_step
from rover_driver.types import Pose2D, WheelSpeeds
from sim_bridge.plant import DisturbanceParams, PlantParams, SimulatedRover


def _drive(rover: SimulatedRover, seconds: float, dt: float = 0.001) -> None:
    for _ in range(round(seconds / dt)):
        rover.advance(dt)


def test_instant_wheels_drive_the_unicycle_exactly() -> None:
    rover = SimulatedRover(PlantParams())
    rover.command(WheelSpeeds(10.0, 10.0))  # r = 0.1: 1 m/s straight
    _drive(rover, 2.0, dt=0.01)
    assert (rover.state.x, rover.state.y, rover.state.theta) == pytest.approx((2.0, 0.0, 0.0))


def test_wheel_commands_are_clamped_to_the_motor_limit() -> None:
    rover = SimulatedRover(PlantParams(max_wheel_speed_radps=20.0))
    rover.command(WheelSpeeds(50.0, -50.0))
    rover.advance(0.01)
    assert rover.wheels == WheelSpeeds(20.0, -20.0)
    assert rover.wheels_saturated


def test_first_order_wheels_reach_63_percent_after_one_time_constant() -> None:
    rover = SimulatedRover(PlantParams(wheel_time_constant_s=0.2))
    rover.command(WheelSpeeds(10.0, 10.0))
    _drive(rover, 0.2)
    assert rover.wheels.left == pytest.approx(10.0 * (1 - math.exp(-1)), rel=1e-9)


def test_wheel_response_mean_is_the_integral_of_the_exact_curve() -> None:
    # from 0 towards 1 over dt = τ: mean = 1 − (1 − e^{−1}) = e^{−1}
    end, mean = lag_step(0.0, 1.0, 0.5, 0.5)
    assert end == pytest.approx(1 - math.exp(-1))
    assert mean == pytest.approx(math.exp(-1))


def test_a_ramping_wheel_is_the_continuous_ramp_into_its_lag_at_any_plant_step() -> None:
    # 10 rad/s at 10 rad/s² into τ = 0.03 s, 0.05 s in (still ramping): the wheel is at
    # a·(t − τ(1 − e^(−t/τ))) = 0.256663 rad/s and has turned a·(t²/2 − τt + τ²(1 − e^(−t/τ)))
    # = 4.8001e-4 rad, so the rover (r = 0.1 m) is 4.8001e-5 m on; taking each step's
    # whole ramp at its start would lead by half a step (a 10 ms plant: 0.0405 rad/s more)
    a, tau, t = 10.0, 0.03, 0.05
    decay = math.exp(-t / tau)
    for dt in (0.01, 0.001):
        rover = SimulatedRover(PlantParams(max_wheel_accel_radps2=a, wheel_time_constant_s=tau))
        rover.command(WheelSpeeds(10.0, 10.0))
        _drive(rover, t, dt=dt)
        assert rover.wheels.left == pytest.approx(a * (t - tau * (1 - decay)), abs=1e-12)
        turned = a * (t * t / 2 - tau * t + tau * tau * (1 - decay))
        assert rover.wheel_angles_rad[0] == pytest.approx(turned, abs=1e-12)
        assert rover.state.x == pytest.approx(0.1 * turned, abs=1e-12)


def test_a_command_delay_holds_the_setpoint_back() -> None:
    rover = SimulatedRover(PlantParams(command_delay_s=0.05))
    rover.command(WheelSpeeds(10.0, 10.0))
    _drive(rover, 0.05, dt=0.01)
    assert rover.state.x == pytest.approx(0.0)  # not applied yet
    _drive(rover, 0.1, dt=0.01)
    assert rover.state.x == pytest.approx(0.1)  # 0.1 s at 1 m/s


def test_stop_zeroes_the_wheels_at_once_even_with_a_delay_pending() -> None:
    rover = SimulatedRover(PlantParams(command_delay_s=0.05))
    rover.command(WheelSpeeds(10.0, 10.0))
    rover.stop()
    _drive(rover, 0.2, dt=0.01)
    assert rover.state.x == 0.0


def test_constant_and_sinusoidal_disturbances_add_to_v_and_omega() -> None:
    disturbance = DisturbanceParams(
        v_constant_mps=0.2, omega_amplitude_radps=0.5, omega_frequency_hz=1.0
    )
    rover = SimulatedRover(PlantParams(disturbance=disturbance))
    _drive(rover, 1.0)
    # no command: 0.2 m/s of bias for 1 s; ω = 0.5 sin(2πt) integrates to 0 over a period
    # (θ swings up to 0.16 rad meanwhile, so the 0.2 m path ends a little short of 0.2 m)
    assert rover.state.theta == pytest.approx(0.0, abs=1e-3)
    assert 0.198 < math.hypot(rover.state.x, rover.state.y) < 0.2


def test_random_disturbances_and_noise_repeat_with_the_seed() -> None:
    def run(seed: int) -> tuple[float, float]:
        params = PlantParams(
            seed=seed, pose_noise_xy_m=0.01, disturbance=DisturbanceParams(v_noise_std_mps=0.3)
        )
        rover = SimulatedRover(params)
        _drive(rover, 0.5)
        return rover.state.x, rover.measure().x

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_pose_noise_has_the_configured_spread() -> None:
    rover = SimulatedRover(
        PlantParams(pose_noise_xy_m=0.02, pose_noise_theta_rad=0.01), Pose2D(0.0, 1.0, 2.0, 0.5)
    )
    samples = np.array([(p.x, p.y, p.theta) for p in (rover.measure() for _ in range(4000))])
    assert samples.mean(axis=0) == pytest.approx((1.0, 2.0, 0.5), abs=2e-3)
    assert samples.std(axis=0) == pytest.approx((0.02, 0.02, 0.01), rel=0.06)
