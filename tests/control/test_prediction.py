"""The commands already sent, and the pose they lead to (pose-age compensation)."""

import math

import pytest
from rover_driver.control.prediction import HISTORY_S, CommandHistory


def test_before_the_first_command_the_rover_stands_still() -> None:
    history = CommandHistory()
    history.append(1.0, 2.0, 0.0)
    # 0.5 s standing, then 0.25 s at 2 m/s: 0.5 m along +x
    assert history.propagate(0.0, 0.0, 0.0, 0.5, 1.25) == pytest.approx((0.5, 0.0, 0.0))


def test_each_command_is_held_until_the_next_one() -> None:
    history = CommandHistory()
    history.append(0.0, 1.0, 0.0)
    history.append(0.1, 0.0, 1.0)  # then turn on the spot
    history.append(0.3, 0.5, 0.0)
    segments = history.segments(0.05, 0.4)
    assert [s[1:] for s in segments] == [(1.0, 0.0), (0.0, 1.0), (0.5, 0.0)]
    assert [s[0] for s in segments] == pytest.approx([0.05, 0.2, 0.1])
    # 0.05 m east, turned 0.2 rad, then 0.05 m along the new heading
    x, y, theta = history.propagate(0.0, 0.0, 0.0, 0.05, 0.4)
    assert (x, y, theta) == pytest.approx((0.05 + 0.05 * math.cos(0.2), 0.05 * math.sin(0.2), 0.2))
    assert history.heading_change(0.05, 0.4) == pytest.approx(0.2)


def test_the_newest_command_is_assumed_held_into_the_future() -> None:
    history = CommandHistory()
    history.append(0.0, 1.0, 0.0)
    assert history.propagate(0.0, 0.0, 0.0, 0.0, 0.3) == pytest.approx((0.3, 0.0, 0.0))


def test_a_disturbance_estimate_turns_the_propagated_pose() -> None:
    history = CommandHistory()
    history.append(0.0, 1.0, 0.0)
    # 0.5 rad/s for 1 s at 1 m/s: an arc of radius 2 m, 0.5 rad of it
    x, y, theta = history.propagate(0.0, 0.0, 0.0, 0.0, 1.0, omega_bias_radps=0.5)
    assert (x, y, theta) == pytest.approx((2.0 * math.sin(0.5), 2.0 * (1 - math.cos(0.5)), 0.5))


def test_an_empty_or_backwards_span_leaves_the_pose_alone() -> None:
    history = CommandHistory()
    history.append(0.0, 1.0, 1.0)
    assert history.propagate(1.0, 2.0, 3.0, 0.5, 0.5) == (1.0, 2.0, 3.0)
    assert history.propagate(1.0, 2.0, 3.0, 0.5, 0.4) == (1.0, 2.0, 3.0)


def test_old_commands_are_forgotten_but_the_one_in_force_is_kept() -> None:
    history = CommandHistory()
    for k in range(1000):
        history.append(k * 0.01, float(k), 0.0)
    assert len(history._commands) <= HISTORY_S / 0.01 + 2
    # 1 s back is still known: the command sent at 8.99 s was 899 m/s
    [(duration, v, _)] = history.segments(8.995, 9.0)
    assert (duration, v) == pytest.approx((0.005, 899.0))


def test_a_clock_that_goes_back_starts_the_history_again() -> None:
    history = CommandHistory()
    history.append(5.0, 1.0, 0.0)
    history.append(1.0, 0.0, 0.0)
    # the command "from 5 s" is gone: standing still before 1 s, then the new one
    assert history.segments(0.0, 2.0) == [(1.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
