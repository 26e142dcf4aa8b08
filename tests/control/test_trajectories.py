"""Trajectories: positions, and velocities/accelerations that really are their derivatives."""

import math

import pytest
from rover_driver.control.trajectories import (
    Circle,
    EndVelocity,
    FigureEight,
    Line,
    PaperAperiodic,
    PaperPeriodic,
    Trajectory,
    WaypointPath,
)

WAYPOINTS = WaypointPath(
    (0.0, 2.0, 5.0, 6.0, 9.0), (0.0, 1.0, 3.0, 3.0, 0.0), (0.0, 0.5, 0.5, 2.0, 2.0)
)

ALL = [
    PaperAperiodic(),
    PaperPeriodic(),
    Line(start_x_m=1.0, start_y_m=-2.0, heading_rad=0.7, speed_mps=1.3),
    Circle(center_x_m=1.0, center_y_m=-1.0, radius_m=3.0, speed_mps=0.8, clockwise=True),
    FigureEight(heading_rad=0.4, period_s=17.0),
    WAYPOINTS,
    WaypointPath(WAYPOINTS.times_s, WAYPOINTS.xs_m, WAYPOINTS.ys_m, EndVelocity.NATURAL),
]


@pytest.mark.parametrize("trajectory", ALL, ids=lambda tr: type(tr).__name__)
@pytest.mark.parametrize("t", [0.3, 1.7, 4.1, 7.9])
def test_velocity_and_acceleration_are_the_derivatives_of_position(
    trajectory: Trajectory, t: float
) -> None:
    h = 1e-5
    before, now, after = trajectory.sample(t - h), trajectory.sample(t), trajectory.sample(t + h)
    assert now.vx == pytest.approx((after.x - before.x) / (2 * h), abs=1e-5)
    assert now.vy == pytest.approx((after.y - before.y) / (2 * h), abs=1e-5)
    assert now.ax == pytest.approx((after.vx - before.vx) / (2 * h), abs=1e-5)
    assert now.ay == pytest.approx((after.vy - before.vy) / (2 * h), abs=1e-5)


def test_paper_aperiodic_is_the_published_formula() -> None:
    ref = PaperAperiodic().sample(3.0)
    assert (ref.x, ref.y) == pytest.approx((3.0, math.sin(1.5) + 1.5 + 1.0))


def test_paper_periodic_is_the_published_formula() -> None:
    ref = PaperPeriodic().sample(3.0)
    assert (ref.x, ref.y) == pytest.approx((6.0 * math.sin(3.0), 6.0 - 5.0 * math.cos(3.0)))


def test_default_circle_starts_at_the_origin_heading_along_x() -> None:
    ref = Circle().sample(0.0)
    assert (ref.x, ref.y) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert math.atan2(ref.vy, ref.vx) == pytest.approx(0.0, abs=1e-12)


def test_circle_keeps_its_radius_and_speed() -> None:
    circle = Circle(center_x_m=2.0, center_y_m=3.0, radius_m=4.0, speed_mps=1.5)
    for t in (0.0, 3.3, 17.0):
        ref = circle.sample(t)
        assert math.hypot(ref.x - 2.0, ref.y - 3.0) == pytest.approx(4.0)
        assert math.hypot(ref.vx, ref.vy) == pytest.approx(1.5)
        assert math.hypot(ref.ax, ref.ay) == pytest.approx(1.5**2 / 4.0)


def test_figure_eight_returns_through_its_centre_and_never_stops() -> None:
    eight = FigureEight(center_x_m=1.0, center_y_m=2.0, period_s=20.0)
    for t in (0.0, 10.0, 20.0):
        ref = eight.sample(t)
        assert (ref.x, ref.y) == pytest.approx((1.0, 2.0), abs=1e-9)
    slowest = min(math.hypot(s.vx, s.vy) for s in (eight.sample(0.01 * k) for k in range(2001)))
    assert slowest > 0.1


def test_waypoint_path_passes_through_every_waypoint() -> None:
    for t, x, y in zip(WAYPOINTS.times_s, WAYPOINTS.xs_m, WAYPOINTS.ys_m, strict=True):
        ref = WAYPOINTS.sample(t)
        assert (ref.x, ref.y) == pytest.approx((x, y), abs=1e-12)


@pytest.mark.parametrize("knot", [2.0, 5.0, 6.0])
def test_waypoint_velocity_and_acceleration_are_continuous_through_interior_waypoints(
    knot: float,
) -> None:
    left, right = WAYPOINTS.sample(knot - 1e-9), WAYPOINTS.sample(knot + 1e-9)
    assert (left.vx, left.vy) == pytest.approx((right.vx, right.vy), abs=1e-6)
    assert (left.ax, left.ay) == pytest.approx((right.ax, right.ay), abs=1e-6)


def test_zero_end_velocity_starts_and_stops_at_rest_then_holds_the_last_point() -> None:
    start, end = WAYPOINTS.sample(1e-9), WAYPOINTS.sample(9.0 - 1e-9)
    assert math.hypot(start.vx, start.vy) < 1e-6
    assert math.hypot(end.vx, end.vy) < 1e-6
    after = WAYPOINTS.sample(100.0)
    assert (after.x, after.y, after.vx, after.vy) == (0.0, 2.0, 0.0, 0.0)
    assert WAYPOINTS.end_time_s == 9.0


def test_natural_end_velocity_has_zero_acceleration_at_the_ends() -> None:
    natural = WaypointPath(WAYPOINTS.times_s, WAYPOINTS.xs_m, WAYPOINTS.ys_m, EndVelocity.NATURAL)
    start = natural.sample(1e-12)
    assert (start.ax, start.ay) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_waypoint_path_waits_at_its_first_point_before_it_starts() -> None:
    late = WaypointPath((5.0, 6.0), (1.0, 2.0), (3.0, 3.0))
    ref = late.sample(0.0)
    assert (ref.x, ref.y, ref.vx, ref.vy) == (1.0, 3.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("times", "xs", "ys", "message"),
    [
        ((0.0,), (0.0,), (0.0,), "at least two"),
        ((0.0, 1.0, 1.0), (0.0, 1.0, 2.0), (0.0, 0.0, 0.0), "increase strictly"),
        ((0.0, 1.0), (0.0, math.nan), (0.0, 0.0), "finite"),
        ((0.0, 1.0), (0.0,), (0.0, 0.0), "same length"),
    ],
)
def test_waypoint_path_rejects_bad_waypoints(times, xs, ys, message) -> None:
    with pytest.raises(ValueError, match=message):
        WaypointPath(times, xs, ys)
