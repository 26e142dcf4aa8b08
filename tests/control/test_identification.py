"""The response fit of ``rover-driver identify`` (rover_driver/control/identification.py):
the model's response worked out by hand, and a fit that recovers a model it did not see."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rover_driver.control.identification import (
    GRID_DT_S,
    ChannelModel,
    Recording,
    _held_means,
    fit_channel,
    rates_from_poses,
    respond,
    score,
)


def _step_recording(step_at_s: float = 0.0, until_s: float = 2.0, rate_hz: float = 50.0):
    sample_t = np.arange(0.0, until_s, 1.0 / rate_hz) + 0.5 / rate_hz
    return Recording(np.array([step_at_s]), np.array([1.0]), sample_t, np.zeros(len(sample_t)))


def test_a_dead_time_alone_delays_a_step_and_is_continuous_between_grid_points():
    rec = _step_recording()
    # 0.05 s dead time, no lag, no limit: the step arrives at t = 0.05 s; between grid
    # points the mean of the delayed hold is taken (a 1 ms shift moves the response)
    y = respond(rec, ChannelModel(delay_s=0.05))
    t = rec.sample_t
    assert np.all(y[t < 0.045] == 0.0)
    assert np.allclose(y[t > 0.06], 1.0)
    early = respond(rec, ChannelModel(delay_s=0.049))
    assert early.sum() > y.sum()  # the step a millisecond earlier: more area


def test_a_slew_limit_ramps_a_step_at_its_rate():
    rec = _step_recording()
    y = respond(rec, ChannelModel(accel=2.0))  # 1 m/s at 2 m/s²: a 0.5 s ramp
    t = rec.sample_t
    ramp = (t > 0.05) & (t < 0.45)
    assert np.allclose(y[ramp], 2.0 * t[ramp], atol=1e-9)  # the continuous ramp
    assert np.allclose(y[t > 0.51], 1.0)


def test_a_ramp_into_a_lag_is_the_continuous_one_and_the_dead_time_shifts_it_whole():
    # 1.0 at 10 /s² into τ = 0.03 s: y(t) = 10·(t − τ·(1 − e^(−t/τ))) while ramping
    # (t = 0.05 s: 0.25666); a ramp taken whole at each 2 ms step's start would lead it by
    # 1 ms (0.008 more) and read as a millisecond less dead time
    rec = Recording(np.array([0.0]), np.array([1.0]), np.array([0.05, 0.063, 0.3]), np.zeros(3))
    y = respond(rec, ChannelModel(accel=10.0, time_constant_s=0.03))
    assert y[0] == pytest.approx(10.0 * (0.05 - 0.03 * (1.0 - math.exp(-0.05 / 0.03))), abs=2e-4)
    late = respond(rec, ChannelModel(delay_s=0.013, accel=10.0, time_constant_s=0.03))
    assert late[1] == pytest.approx(y[0], abs=1e-9)


def test_rates_differenced_from_poses_are_compared_with_the_model_differenced_alike():
    # ArduPilot's turn loop (ωn 36.8 rad/s, ζ 0.14: it rings at 5.9 Hz) seen through
    # heading differences at its 40 Hz stream's uneven 20/20/20/40 ms intervals: read as
    # an instantaneous rate, the model misses the recording by a tenth of the step (7.7 %);
    # differenced as the recording was, it is the recording
    model = ChannelModel(
        delay_s=0.001, accel=2.1, gain=1.0, natural_frequency_radps=36.8, damping=0.14
    )
    commands_t, commands = np.array([0.1, 1.1]), np.array([0.8, 0.0])
    pose_t = np.cumsum(np.tile([0.02, 0.02, 0.02, 0.04], 20))
    fine_t = np.arange(0.0, pose_t[-1] + 1e-9, 1e-4)
    fine = respond(Recording(commands_t, commands, fine_t, np.zeros(len(fine_t))), model)
    heading = np.concatenate([[0.0], np.cumsum(0.5 * 1e-4 * (fine[1:] + fine[:-1]))])
    theta = np.interp(pose_t, fine_t, heading)
    _, rate = rates_from_poses(pose_t, np.zeros(len(pose_t)), np.zeros(len(pose_t)), theta)
    as_measured = Recording(commands_t, commands, pose_t, rate, differenced=True)
    as_instant = Recording(commands_t, commands, pose_t, rate)
    alike = np.abs(respond(as_measured, model) - rate).max()
    instant = np.abs(respond(as_instant, model) - rate).max()
    assert alike < 2e-3 * 0.8
    assert instant > 0.05 * 0.8


def test_a_first_order_lag_reaches_63_percent_after_one_time_constant():
    rec = Recording(np.array([0.0]), np.array([2.0]), np.array([0.1, 0.2, 1.0]), np.zeros(3))
    y = respond(rec, ChannelModel(gain=0.5, time_constant_s=0.2))  # gain 0.5: towards 1.0
    assert y == pytest.approx(
        [1 - math.exp(-0.5), 1 - math.exp(-1.0), 1 - math.exp(-5.0)], abs=1e-2
    )


def test_a_second_order_lag_overshoots_as_its_damping_says():
    rec = _step_recording(until_s=3.0, rate_hz=500.0)
    zeta = 0.2
    y = respond(rec, ChannelModel(natural_frequency_radps=10.0, damping=zeta))
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))  # 52.7 %
    assert y.max() - 1.0 == pytest.approx(overshoot, abs=5e-3)


def _excitation(model: ChannelModel, noise: float, seed: int) -> Recording:
    """Steps forward and back, then a swept sine, answered by ``model`` with noise."""
    command_t = np.arange(0.0, 20.0, 0.02)
    command = np.where(command_t < 8.0, np.sign(np.sin(2 * np.pi * command_t / 4.0)), 0.0)
    late = command_t >= 8.0
    tau = command_t[late] - 8.0
    command[late] = 0.6 * np.sin(2 * np.pi * (0.2 * tau + 0.08 * tau**2))
    sample_t = np.arange(0.013, 20.0, 0.025)
    truth = Recording(command_t, command, sample_t, np.zeros(len(sample_t)))
    rng = np.random.default_rng(seed)
    measured = respond(truth, model) + rng.normal(0.0, noise, len(sample_t))
    return Recording(command_t, command, sample_t, measured)


def test_the_fit_recovers_a_first_order_model_it_did_not_see():
    true = ChannelModel(delay_s=0.08, accel=1.5, decel=2.5, gain=0.9, time_constant_s=0.25)
    rec = _excitation(true, noise=0.01, seed=1)
    fit_on = rec.sample_t < 12.0
    fit = fit_channel([(rec, fit_on)], second_order=False)
    m = fit.model
    assert m.delay_s == pytest.approx(0.08, abs=0.01)
    assert m.accel == pytest.approx(1.5, rel=0.05)
    assert m.decel == pytest.approx(2.5, rel=0.05)
    assert m.gain == pytest.approx(0.9, rel=0.02)
    assert m.time_constant_s == pytest.approx(0.25, rel=0.05)
    assert fit.accel_seen and fit.decel_seen
    # on the held-out chirp the model is as good as the noise allows
    assert score(rec, m, ~fit_on) < 1.5 * score(rec, true, ~fit_on)


def test_the_fit_recovers_a_second_order_model_it_did_not_see():
    true = ChannelModel(
        delay_s=0.03, accel=3.0, decel=3.0, gain=1.1, natural_frequency_radps=12.0, damping=0.4
    )
    fit = fit_channel([(_excitation(true, noise=0.005, seed=2), None)], second_order=True)
    m = fit.model
    assert m.delay_s == pytest.approx(0.03, abs=0.01)
    assert m.accel == pytest.approx(3.0, rel=0.05)
    assert m.gain == pytest.approx(1.1, rel=0.02)
    assert m.natural_frequency_radps == pytest.approx(12.0, rel=0.05)
    assert m.damping == pytest.approx(0.4, rel=0.1)


def test_a_slew_limit_the_record_never_reaches_is_reported_as_none():
    true = ChannelModel(delay_s=0.05, time_constant_s=0.3)  # a lag, no slew limit
    fit = fit_channel([(_excitation(true, noise=0.002, seed=3), None)], second_order=False)
    assert not fit.accel_seen and not fit.decel_seen
    assert math.isinf(fit.model.accel) and math.isinf(fit.model.decel)
    assert fit.model.time_constant_s == pytest.approx(0.3, rel=0.05)


def test_rates_from_poses_of_a_circle_are_its_speed_and_turn_rate():
    t = np.linspace(0.0, 4.0, 201)
    v, omega = 0.8, -0.4  # a right turn of radius 2 m
    theta = 0.3 + omega * t
    x = v / omega * (np.sin(theta) - np.sin(0.3))
    y = -v / omega * (np.cos(theta) - np.cos(0.3))
    speed, turn = rates_from_poses(t, x, y, np.angle(np.exp(1j * theta)))  # wrapped
    assert speed[1:-1] == pytest.approx(np.full(199, v), rel=1e-3)
    assert turn == pytest.approx(np.full(201, omega), rel=1e-6)


@pytest.mark.parametrize(
    ("field", "value", "why"),
    [
        ("response", np.array([0.0, np.nan, 0.0]), "non-finite"),
        ("sample_t", np.array([0.0, 0.2, 0.1]), "increase"),
    ],
)
def test_a_recording_refuses_bad_samples(field, value, why):
    good = {
        "command_t": np.array([0.0]),
        "command": np.array([1.0]),
        "sample_t": np.array([0.0, 0.1, 0.2]),
        "response": np.zeros(3),
    }
    with pytest.raises(ValueError, match=why):
        Recording(**{**good, field: value})


def test_a_command_repeated_off_the_grid_is_held_exactly() -> None:
    # a link's setpoints logged at receive times that miss the 2 ms grid (every 10 ms ±
    # 0.25 µs), the same value each time: every step after the first command holds 1.5
    # exactly, as one command at t = 0.0003 s would (not the integral's difference, whose
    # rounding would make each straddled step a slew run of its own)
    command_t = 0.0003 + 0.01 * np.arange(100) + 2.5e-7 * (-1.0) ** np.arange(100)
    rec = Recording(command_t, np.full(100, 1.5), np.linspace(0.0, 1.0, 11), np.zeros(11))
    grid_t = np.arange(0.0, 1.0, GRID_DT_S)
    means = _held_means(rec, grid_t)
    assert means[0] == pytest.approx(1.5 * (GRID_DT_S - 0.0003) / GRID_DT_S, abs=1e-3)
    assert np.all(means[1:] == 1.5)
    single = Recording(command_t[:1], np.array([1.5]), rec.sample_t, rec.response)
    assert np.array_equal(means, _held_means(single, grid_t))
