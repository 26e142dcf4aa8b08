"""The eq. 23 differentiator: exact discretisation, stability and accuracy at 10 Hz–1 kHz."""

import math

import numpy as np
import pytest
from rover_driver.control.differentiator import (
    Discretisation,
    InitialState,
    LinearDifferentiator,
    transition,
)

R = 100.0


def _expm(a: np.ndarray, t: float) -> np.ndarray:
    values, vectors = np.linalg.eig(a)
    return np.real(vectors @ np.diag(np.exp(values * t)) @ np.linalg.inv(vectors))


@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.02, 0.1, 1.0])
def test_closed_form_transition_equals_the_matrix_exponential(dt: float) -> None:
    a = np.array([[0.0, 1.0], [-2.0 * R * R, -R]])
    expected = _expm(a, dt)
    phi = transition(R, dt)
    got = np.array([[phi.phi11, phi.phi12], [phi.phi21, phi.phi22]])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


def test_one_step_is_the_exact_solution_for_a_held_input() -> None:
    # integrate eq. 23 with RK4 at 1 µs over one 20 ms step from a non-trivial state
    x1, x2, n, dt = 0.3, -2.0, 1.0, 0.02

    def f(a: float, b: float) -> tuple[float, float]:
        return b, -2.0 * R * R * (a - n) - R * b

    h = 1e-6
    a, b = x1, x2
    for _ in range(round(dt / h)):
        k1 = f(a, b)
        k2 = f(a + 0.5 * h * k1[0], b + 0.5 * h * k1[1])
        k3 = f(a + 0.5 * h * k2[0], b + 0.5 * h * k2[1])
        k4 = f(a + h * k3[0], b + h * k3[1])
        a += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        b += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    diff = LinearDifferentiator(R, discretisation=Discretisation.ZOH)
    diff.reset(x1)
    diff.x2 = x2
    diff.update(n, dt)
    assert diff.x1 == pytest.approx(a, abs=1e-9)
    assert diff.x2 == pytest.approx(b, abs=1e-7)


def _max_error_on_sine(rate_hz: float, discretisation: Discretisation) -> float:
    """Max |estimate − cos t| for n = sin t over 5 s–20 s (after the start-up transient)."""
    dt = 1.0 / rate_hz
    diff = LinearDifferentiator(R, discretisation=discretisation)
    worst = 0.0
    for k in range(round(20.0 * rate_hz)):
        t = k * dt
        estimate = diff.update(math.sin(t), dt)
        if t > 5.0:
            worst = max(worst, abs(estimate - math.cos(t)))
    return worst


@pytest.mark.parametrize(
    ("rate_hz", "tolerance"),
    # the estimate lags by the filter's group delay 1/(2R) = 5 ms, plus half a sample at
    # low rates (the input is held): 10 Hz → ≈ 0.05, 50 Hz and up → ≈ 0.005
    [(10.0, 0.06), (50.0, 0.007), (100.0, 0.007), (1000.0, 0.006)],
)
def test_interval_average_is_stable_and_accurate_on_a_sine(
    rate_hz: float, tolerance: float
) -> None:
    assert _max_error_on_sine(rate_hz, Discretisation.INTERVAL_AVERAGE) < tolerance


@pytest.mark.parametrize("rate_hz", [10.0, 50.0, 100.0, 1000.0])
def test_interval_average_reads_a_ramps_slope_exactly_at_any_rate(rate_hz: float) -> None:
    dt = 1.0 / rate_hz
    diff = LinearDifferentiator(R)
    estimates = [diff.update(0.7 * k * dt, dt) for k in range(round(2.0 * rate_hz))]
    assert estimates[-1] == pytest.approx(0.7, abs=1e-9)


def test_plain_zoh_output_lags_at_50_hz_which_is_why_it_is_not_the_default() -> None:
    # at R·dt = 2 the held-input state x2 has mostly decayed by the end of each step
    dt = 0.02
    diff = LinearDifferentiator(R, discretisation=Discretisation.ZOH)
    estimates = [diff.update(1.0 * k * dt, dt) for k in range(100)]
    assert 0.2 < estimates[-1] < 0.4


@pytest.mark.parametrize("rate_hz", [10.0, 50.0, 100.0])
def test_forward_euler_diverges_below_200_hz_where_the_exact_form_stays_bounded(
    rate_hz: float,
) -> None:
    dt = 1.0 / rate_hz
    euler = LinearDifferentiator(R, discretisation=Discretisation.FORWARD_EULER)
    exact = LinearDifferentiator(R)
    for k in range(200):
        euler_out = euler.update(math.sin(k * dt), dt)
        exact_out = exact.update(math.sin(k * dt), dt)
    assert not abs(euler_out) < 1e6  # diverged (or overflowed to inf/nan)
    assert abs(exact_out) < 2.0


def test_paper_zero_initial_state_spikes_where_first_input_does_not() -> None:
    dt = 0.001
    paper = LinearDifferentiator(R, initial_state=InitialState.ZERO)
    first = LinearDifferentiator(R, initial_state=InitialState.FIRST_INPUT)
    paper_peak = max(abs(paper.update(0.9, dt)) for _ in range(100))
    first_peak = max(abs(first.update(0.9, dt)) for _ in range(100))
    assert paper_peak > 30.0  # a step of 0.9 rad seen through a 100 rad/s filter
    assert first_peak == 0.0


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf])
def test_a_step_without_positive_finite_dt_changes_nothing(dt: float) -> None:
    diff = LinearDifferentiator(R)
    for k in range(10):
        diff.update(0.1 * k * 0.01, 0.01)
    before = (diff.x1, diff.x2, diff.derivative)
    assert diff.update(5.0, dt) == before[2]
    assert (diff.x1, diff.x2, diff.derivative) == before


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_rejects_a_bandwidth_that_is_not_positive_and_finite(bad: float) -> None:
    with pytest.raises(ValueError, match="bandwidth_R"):
        LinearDifferentiator(bad)
