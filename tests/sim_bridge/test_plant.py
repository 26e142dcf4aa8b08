"""The exact unicycle plant."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rover_driver.types import Twist
from sim_bridge.plant import PlantState, measure, step


def test_a_full_turn_at_constant_rate_returns_to_the_start_in_one_step() -> None:
    # v = 1 m/s, ω = 0.5 rad/s: a circle of radius 2 m, closed after 4π s
    end = step(PlantState(0.0, 1.0, 2.0, 0.3), Twist(1.0, 0.5), 4 * math.pi)
    assert (end.x, end.y) == pytest.approx((1.0, 2.0), abs=1e-12)
    assert end.theta == pytest.approx(0.3 + 2 * math.pi)


def test_half_a_turn_ends_a_diameter_away() -> None:
    # from the origin heading +x, turning left on radius 2 m: after half a lap at (0, 4)
    end = step(PlantState(0.0, 0.0, 0.0, 0.0), Twist(1.0, 0.5), 2 * math.pi)
    assert (end.x, end.y) == pytest.approx((0.0, 4.0), abs=1e-12)


def test_straight_driving_with_zero_yaw_rate() -> None:
    end = step(PlantState(0.0, 0.0, 0.0, math.pi / 6), Twist(2.0, 0.0), 3.0)
    assert (end.x, end.y) == pytest.approx((6 * math.cos(math.pi / 6), 3.0))
    assert end.t == 3.0


@given(
    v=st.floats(-5, 5),
    omega=st.floats(-5, 5),
    dt=st.floats(1e-3, 2.0),
    n=st.integers(2, 50),
)
def test_one_long_step_equals_many_short_ones(v, omega, dt, n) -> None:
    start = PlantState(0.0, 0.5, -0.5, 1.0)
    one = step(start, Twist(v, omega), dt)
    many = start
    for _ in range(n):
        many = step(many, Twist(v, omega), dt / n)
    assert (many.x, many.y, many.theta) == pytest.approx((one.x, one.y, one.theta), abs=1e-9)


def test_tiny_yaw_rate_is_as_smooth_as_zero() -> None:
    straight = step(PlantState(0, 0, 0, 0), Twist(1.0, 0.0), 1.0)
    almost = step(PlantState(0, 0, 0, 0), Twist(1.0, 1e-9), 1.0)
    assert (almost.x, almost.y) == pytest.approx((straight.x, straight.y), abs=1e-9)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan])
def test_no_positive_dt_no_motion(dt: float) -> None:
    start = PlantState(1.0, 2.0, 3.0, 4.0)
    assert step(start, Twist(1.0, 1.0), dt) is start


def test_measurement_wraps_the_heading_like_a_vehicle_reports_it() -> None:
    pose = measure(PlantState(2.5, 1.0, 2.0, 3 * math.pi + 0.25))
    assert pose.theta == pytest.approx(-math.pi + 0.25)
    assert (pose.t, pose.x, pose.y) == (2.5, 1.0, 2.0)
