"""The heading disturbance observer: θ̇ = ω + d, d estimated from the headings and the
commands sent."""

import math

import pytest
from rover_driver.control import unicycle
from rover_driver.control.observer import HeadingDisturbanceObserver, SpeedScaleObserver
from rover_driver.control.prediction import CommandHistory


def _observe(d_radps: float, omega_cmd: float, seconds: float, rate_hz: float = 50.0) -> float:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    history = CommandHistory()
    history.append(0.0, 0.0, omega_cmd)
    estimate = 0.0
    for k in range(round(seconds * rate_hz) + 1):
        t = k / rate_hz
        theta = (omega_cmd + d_radps) * t
        estimate = observer.update(math.remainder(theta, math.tau), t, history)
    return estimate


def test_a_constant_disturbance_is_found_within_a_second() -> None:
    # triple pole at −8 rad/s: after 1 s the error is (1 + 8t + 32t²)·e^(−8t) ≈ 1.4 % of it
    assert _observe(0.3, 0.0, 1.0) == pytest.approx(0.3, abs=0.005)


def test_the_commanded_turn_is_not_taken_for_a_disturbance() -> None:
    assert _observe(0.0, 1.5, 2.0) == pytest.approx(0.0, abs=1e-9)
    assert _observe(-0.2, 1.5, 2.0) == pytest.approx(-0.2, abs=1e-4)


def test_the_estimate_is_bounded() -> None:
    assert _observe(10.0, 0.0, 2.0) == pytest.approx(3.0)


def test_a_long_gap_starts_the_estimate_again() -> None:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    history = CommandHistory()
    for k in range(100):
        observer.update(0.3 * k / 50.0, k / 50.0, history)
    assert observer.estimate_radps > 0.25
    assert observer.update(0.0, 10.0, history) == 0.0


def test_a_pose_mapped_a_little_earlier_than_the_last_keeps_the_estimate() -> None:
    # the link found a faster delivery and mapped this pose 5 ms before the last one: the
    # observer starts again from it, with its estimate; a clock step back of 10 s resets
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    history = CommandHistory()
    for k in range(100):
        observer.update(0.3 * k / 50.0, k / 50.0, history)
    found = observer.estimate_radps
    assert observer.update(0.3 * 99 / 50.0, 99 / 50.0 - 0.005, history) == found
    assert observer.update(0.3 * 2.0, 2.0 - 0.005, history) == pytest.approx(0.3, abs=0.02)
    assert observer.update(0.0, -8.0, history) == 0.0


def test_non_finite_measurements_are_ignored() -> None:
    observer = HeadingDisturbanceObserver(8.0, reset_after_s=0.5, max_estimate_radps=3.0)
    history = CommandHistory()
    observer.update(0.0, 0.0, history)
    assert observer.update(math.nan, 0.02, history) == 0.0
    assert observer.update(0.006, 0.02, history) > 0.0


def test_the_speed_observer_finds_a_vehicle_that_runs_two_percent_fast() -> None:
    observer = SpeedScaleObserver(time_constant_s=2.0, reset_after_s=0.5)
    history = CommandHistory()
    history.append(0.0, 1.0, 0.2)  # 1 m/s on a 5 m radius arc, the vehicle does 1.02 m/s
    scale = observer.update(0.0, 0.0, 0.0, 0.0, history, 0.0)
    assert scale == 1.0  # nothing to compare yet
    for k in range(1, 251):
        t = k / 50.0
        x, y, theta = unicycle.advance(0.0, 0.0, 0.0, 1.02, 0.2, t)
        scale = observer.update(x, y, theta, t, history, 0.0)
    # exact (no noise, the same arc): 2 % is twice the deadband, so it is taken as it is
    assert scale == pytest.approx(1.02, abs=1e-9)


def _scale_after_five_seconds_on_an_arc(true_scale: float) -> float:
    """The speed observer's ĝ after 5 s of a 1 m/s command on a 5 m arc that the vehicle
    drives ``true_scale`` times as fast (no noise)."""
    observer = SpeedScaleObserver(time_constant_s=2.0, reset_after_s=0.5)
    history = CommandHistory()
    history.append(0.0, 1.0, 0.2)
    scale = 1.0
    for k in range(251):
        t = k / 50.0
        x, y, theta = unicycle.advance(0.0, 0.0, 0.0, true_scale, 0.2, t)
        scale = observer.update(x, y, theta, t, history, 0.0)
    return scale


def test_the_speed_observer_ramps_a_scale_between_one_and_two_deadbands() -> None:
    # 1.5 % fast: halfway from the deadband (1 %, taken as 1) to twice it (taken as is),
    # so half of the excess: 1 + 0.015 · 0.5 = 1.0075
    assert _scale_after_five_seconds_on_an_arc(1.015) == pytest.approx(1.0075, abs=1e-9)


def test_the_speed_observer_ignores_a_scale_within_its_deadband() -> None:
    # 0.5 % fast is what pose noise makes of a right scale: taken as 1
    assert _scale_after_five_seconds_on_an_arc(1.005) == 1.0


def test_a_frozen_speed_observer_holds_its_scale_and_restarts_its_window() -> None:
    # the rover ramps (an acceleration limit the config does not know): frozen from 2 s on,
    # the scale learnt before holds whatever the rover does, and nothing is compared until a
    # whole baseline (0.5 s) has passed since the freeze ended
    observer = SpeedScaleObserver(time_constant_s=2.0, reset_after_s=0.5)
    history = CommandHistory()
    history.append(0.0, 1.0, 0.2)
    for k in range(101):
        t = k / 50.0
        x, y, theta = unicycle.advance(0.0, 0.0, 0.0, 1.05, 0.2, t)
        learnt = observer.update(x, y, theta, t, history, 0.0)
    assert learnt == pytest.approx(1.05, abs=1e-9)
    for k in range(101, 151):  # the rover stops dead: frozen, so it does not count
        assert observer.update(x, y, theta, k / 50.0, history, 0.0, frozen=True) == learnt
    for k in range(151, 175):  # less than a baseline after the freeze: still held
        assert observer.update(x, y, theta, k / 50.0, history, 0.0) == learnt


def test_the_speed_observer_is_bounded_and_ignores_a_rover_at_rest() -> None:
    observer = SpeedScaleObserver(time_constant_s=2.0, reset_after_s=0.5)
    history = CommandHistory()
    history.append(0.0, 0.0, 0.0)
    for k in range(100):
        assert observer.update(0.001 * k, 0.0, 0.0, k / 50.0, history, 0.0) == 1.0
    moving = SpeedScaleObserver(time_constant_s=2.0, reset_after_s=0.5)
    history.append(2.0, 1.0, 0.0)
    for k in range(100, 300):
        scale = moving.update(5.0 * (k / 50.0 - 2.0), 0.0, 0.0, k / 50.0, history, 0.0)
    assert scale == 2.0  # 5× commanded: clamped
