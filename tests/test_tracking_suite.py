"""The tracking scenario suite (benchmarks/tracking_suite.py) as behaviour: fixed seeds, no
timing. The full grid and its table are in docs/controller.md."""

import dataclasses

import pytest
from benchmarks import tracking_suite as suite
from benchmarks.tracking_suite import CellResult, Scenario
from rover_driver.control.double_loop import ControllerParams


def _result(rms_m: float, *, diverged: bool = False, chatter: bool = False) -> CellResult:
    return CellResult(rms_m, rms_m, rms_m, 1.0, 0.01, diverged, chatter)


def test_a_cell_is_a_tie_within_a_tenth_of_a_millimetre() -> None:
    assert suite.verdict(_result(0.00105), _result(0.00100)) == "tie"
    assert suite.verdict(_result(0.00080), _result(0.00100)) == "win"
    assert suite.verdict(_result(0.00130), _result(0.00100)) == "loss"


def test_diverging_or_chattering_loses_the_cell_whatever_the_rms() -> None:
    assert suite.verdict(_result(0.001, chatter=True), _result(0.5)) == "loss"
    assert suite.verdict(_result(0.5), _result(2.0, diverged=True)) == "win"
    assert suite.verdict(_result(2.0, diverged=True), _result(3.0, diverged=True)) == "loss"


def test_the_default_beats_the_classical_law_on_the_quick_cells() -> None:
    result = suite.run_suite(suite.quick_scenarios(), (suite.default_law, suite.kanayama_law))
    assert result.verdicts("default") == ["win"] * len(suite.quick_scenarios())


def _late_pose_rms(latency_ms: int, compensated: bool) -> float:
    """RMS on the circle at 50 Hz with poses ``latency_ms`` old when they arrive; without
    compensation the service pairs the pose with the reference at its arrival (as today)."""
    scenario = Scenario("circle", 50.0, latency_ms=latency_ms)
    params = dataclasses.replace(ControllerParams(), pose_age_compensation=compensated)
    if not compensated:  # (the observer would take part of the lag for a disturbance)
        params = dataclasses.replace(params, disturbance_observer_radps=0.0)
    floor_s = scenario.latency_floor_s if compensated else 0.0
    return suite.run_cell(scenario, suite.ProjectLaw("default", params, scenario, floor_s)).rms_m


def test_pose_age_compensation_makes_a_50_ms_late_pose_track_like_a_fresh_one() -> None:
    fresh = _late_pose_rms(0, compensated=True)
    late = _late_pose_rms(50, compensated=True)
    assert fresh < 1e-5 and late < 1e-5  # both on the circle to a hundredth of a millimetre
    # without it the rover runs v·τ = 1 m/s · 50 ms behind
    assert _late_pose_rms(50, compensated=False) == pytest.approx(0.050, abs=0.003)


def test_the_heading_observer_cancels_the_matched_disturbance() -> None:
    scenario = Scenario("circle", 50.0, disturbed=True)
    without = dataclasses.replace(ControllerParams(), disturbance_observer_radps=0.0)
    runs = {
        name: suite.run_cell(scenario, suite.ProjectLaw(name, params, scenario, 0.0)).rms_m
        for name, params in (("with", ControllerParams()), ("without", without))
    }
    # without: the heading loop's own gain K = k3 + η3/φ = 7.5 leaves θ_e ≈ d/K behind
    assert runs["without"] > 0.015 and runs["with"] < 0.3 * runs["without"]


def test_the_suites_default_is_what_the_service_runs() -> None:
    assert suite.default_law(Scenario("circle"))._cycle._controller.params == ControllerParams()
