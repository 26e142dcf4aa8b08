"""Differential-drive kinematics and the command limiter: every limit holds for any input."""

import dataclasses
import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from rover_driver.control.kinematics import VehicleParams, twist_to_wheels, wheels_to_twist
from rover_driver.control.limiter import CommandLimiter
from rover_driver.types import Twist, WheelSpeeds

VEHICLE = VehicleParams(
    wheel_radius_m=0.1,
    track_width_m=0.5,
    max_speed_mps=1.5,
    max_yaw_rate_radps=3.0,
    max_wheel_speed_radps=20.0,
    max_accel_mps2=1.0,
    max_decel_mps2=2.0,
    max_yaw_accel_radps2=6.0,
)


def test_twist_to_wheels_worked_example() -> None:
    # v = 1 m/s, ω = 2 rad/s, r = 0.1 m, b = 0.5 m:
    #   left  = (1 − 2·0.25)/0.1 = 5 rad/s,  right = (1 + 2·0.25)/0.1 = 15 rad/s
    wheels = twist_to_wheels(Twist(1.0, 2.0), 0.1, 0.5)
    assert (wheels.left, wheels.right) == pytest.approx((5.0, 15.0))


@given(
    v=st.floats(-50, 50),
    omega=st.floats(-50, 50),
    r=st.floats(0.01, 2.0),
    b=st.floats(0.05, 5.0),
)
def test_twist_wheels_round_trip(v: float, omega: float, r: float, b: float) -> None:
    back = wheels_to_twist(twist_to_wheels(Twist(v, omega), r, b), r, b)
    assert back.v == pytest.approx(v, abs=1e-9)
    assert back.omega == pytest.approx(omega, abs=1e-9)


def test_wheel_round_trip_from_wheels() -> None:
    back = twist_to_wheels(wheels_to_twist(WheelSpeeds(-3.0, 7.0), 0.2, 0.6), 0.2, 0.6)
    assert (back.left, back.right) == pytest.approx((-3.0, 7.0))


def _assert_within_limits(out, params: VehicleParams) -> None:
    eps = 1e-12
    assert math.isfinite(out.twist.v) and math.isfinite(out.twist.omega)
    assert abs(out.twist.v) <= params.max_speed_mps + eps
    assert abs(out.twist.omega) <= params.max_yaw_rate_radps + eps
    assert abs(out.wheels.left) <= params.max_wheel_speed_radps
    assert abs(out.wheels.right) <= params.max_wheel_speed_radps
    implied = twist_to_wheels(out.twist, params.wheel_radius_m, params.track_width_m)
    assert abs(implied.left) <= params.max_wheel_speed_radps * (1 + 1e-12)
    assert abs(implied.right) <= params.max_wheel_speed_radps * (1 + 1e-12)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(), st.floats(), st.floats()),  # any v, ω, dt, NaN and inf included
        min_size=1,
        max_size=30,
    )
)
# found by Hypothesis: a command left a rounding error over a wheel limit, then held (dt = 0)
@example([(2.0, 0.0, 2.0), (-2.0, 2.00001, 2.0), (0.0, 0.0, 0.0)])
def test_every_output_is_within_every_limit_for_any_input_sequence(requests) -> None:
    limiter = CommandLimiter(VEHICLE)
    previous = Twist(0.0, 0.0)
    for v, omega, dt in requests:
        out = limiter.limit(Twist(v, omega), dt)
        _assert_within_limits(out, VEHICLE)
        step = dt if (math.isfinite(dt) and dt > 0) else 0.0
        eps = 1e-9
        assert abs(out.twist.v - previous.v) <= VEHICLE.max_decel_mps2 * step + eps
        assert abs(out.twist.omega - previous.omega) <= VEHICLE.max_yaw_accel_radps2 * step + eps
        previous = out.twist


def test_wheel_saturation_scales_both_wheels_and_keeps_the_curvature() -> None:
    limiter = CommandLimiter(VEHICLE)
    limiter.reset(Twist(1.2, 2.8))  # start there so the acceleration limits do not act
    # v = 1.2, ω = 2.8 → wheels (1.2 ∓ 0.7)/0.1 = 5 and 19 rad/s: inside; ask for 1.5 and 3.0
    # → wheels 7.5 and 22.5 rad/s > 20: scale by 20/22.5 to (1.3333, 2.6667)
    out = limiter.limit(Twist(1.5, 3.0), 1.0)
    assert out.twist.v == pytest.approx(1.5 * 20 / 22.5)
    assert out.twist.omega == pytest.approx(3.0 * 20 / 22.5)
    assert out.twist.omega / out.twist.v == pytest.approx(3.0 / 1.5)
    assert max(abs(out.wheels.left), abs(out.wheels.right)) == pytest.approx(20.0)
    assert out.saturated


def test_speeding_up_is_limited_by_max_accel_and_braking_by_max_decel() -> None:
    limiter = CommandLimiter(VEHICLE)
    speeds = [limiter.limit(Twist(1.0, 0.0), 0.1).twist.v for _ in range(12)]
    assert speeds[:3] == pytest.approx([0.1, 0.2, 0.3])  # 1 m/s² · 0.1 s per step
    assert speeds[-1] == pytest.approx(1.0)
    braking = [limiter.limit(Twist(0.0, 0.0), 0.1).twist.v for _ in range(6)]
    assert braking[:3] == pytest.approx([0.8, 0.6, 0.4])  # 2 m/s² · 0.1 s per step
    assert braking[-1] == 0.0


def test_a_non_finite_request_brakes_within_the_deceleration_limit() -> None:
    limiter = CommandLimiter(VEHICLE)
    limiter.reset(Twist(1.0, 1.0))
    out = limiter.limit(Twist(math.nan, math.inf), 0.1)
    assert out.twist.v == pytest.approx(0.8)
    assert out.twist.omega == pytest.approx(0.4)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan, math.inf])
def test_without_elapsed_time_the_command_does_not_change(dt: float) -> None:
    limiter = CommandLimiter(VEHICLE)
    limiter.reset(Twist(0.5, -0.5))
    assert limiter.limit(Twist(1.5, 3.0), dt).twist == Twist(0.5, -0.5)


def test_a_rate_limited_corner_is_pulled_back_inside_the_wheel_limits() -> None:
    # wheels of 0.1 m on a 0.5 m track, at most 10 rad/s (1 m/s); 0.1 m/s and 1 rad/s per step
    vehicle = dataclasses.replace(
        VEHICLE, max_wheel_speed_radps=10.0, max_decel_mps2=1.0, max_yaw_accel_radps2=10.0
    )
    limiter = CommandLimiter(vehicle)
    limiter.reset(Twist(0.9, 0.0))  # both wheels at 9 rad/s
    # asking (0.9, 2.0): the wheel stage scales it by 10/14 to (0.642857, 1.428571); the
    # per-axis steps reach (0.8, 1.0), whose right wheel (0.8 + 0.25)/0.1 = 10.5 breaks the
    # limit; pulled back 2/3 of the way from (0.9, 0): (0.833333, 0.666667), wheels 6.67, 10
    out = limiter.limit(Twist(0.9, 2.0), 0.1)
    assert out.twist.v == pytest.approx(0.9 - 0.1 * 2 / 3, abs=1e-12)
    assert out.twist.omega == pytest.approx(2 / 3, abs=1e-12)
    assert out.wheels.left == pytest.approx(20 / 3, abs=1e-9)
    assert out.wheels.right == pytest.approx(10.0, abs=1e-9)
    assert out.saturated and out.rate_limited
    _assert_within_limits(out, vehicle)


@pytest.mark.parametrize(
    ("start", "asked", "v", "omega", "left", "right"),
    [
        # yaw steps of 2 rad/s: the corner (0.8, −10/7) has its left wheel at 81/7 rad/s;
        # pulled back 7/18 of the way from (0.9, 0) to (0.9 − 0.1·7/18, −10/18)
        (Twist(0.9, 0.0), Twist(0.9, -2.0), 0.9 - 0.7 / 18, -10 / 18, 10.0, 65 / 9),
        (Twist(-0.9, 0.0), Twist(-0.9, 2.0), -0.9 + 0.7 / 18, 10 / 18, -10.0, -65 / 9),
        (Twist(-0.9, 0.0), Twist(-0.9, -2.0), -0.9 + 0.7 / 18, -10 / 18, -65 / 9, -10.0),
    ],
)
def test_the_pull_back_holds_either_wheel_in_either_direction(
    start: Twist, asked: Twist, v: float, omega: float, left: float, right: float
) -> None:
    vehicle = dataclasses.replace(
        VEHICLE, max_wheel_speed_radps=10.0, max_decel_mps2=1.0, max_yaw_accel_radps2=20.0
    )
    limiter = CommandLimiter(vehicle)
    limiter.reset(start)
    out = limiter.limit(asked, 0.1)
    assert (out.twist.v, out.twist.omega) == pytest.approx((v, omega), abs=1e-12)
    assert (out.wheels.left, out.wheels.right) == pytest.approx((left, right), abs=1e-9)


@pytest.mark.parametrize(
    ("start", "asked", "expected"),
    [
        (Twist(-1.5, 0.0), Twist(-5.0, 0.0), Twist(-1.5, 0.0)),  # reverse, clamped to -1.5
        (Twist(0.0, -3.0), Twist(0.0, -9.0), Twist(0.0, -3.0)),  # turning right, to -3
        (Twist(1.5, 0.0), Twist(5.0, 0.0), Twist(1.5, 0.0)),
        (Twist(0.0, 3.0), Twist(0.0, 9.0), Twist(0.0, 3.0)),
    ],
)
def test_the_speed_clamp_holds_both_ways(start: Twist, asked: Twist, expected: Twist) -> None:
    limiter = CommandLimiter(VEHICLE)
    limiter.reset(start)
    out = limiter.limit(asked, 1.0)
    assert out.twist == expected and out.saturated and not out.rate_limited


def test_unlimited_vehicle_passes_commands_through() -> None:
    limiter = CommandLimiter(VehicleParams.unlimited())
    assert limiter.limit(Twist(40.0, -300.0), 0.001).twist == Twist(40.0, -300.0)
